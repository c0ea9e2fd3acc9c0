"""The optional compiled hot paths (uamtool/_native.c); everything else is in pyproject.toml.

``optional=True``: without a C compiler the package installs and runs on its Python references
(uamtool/native.py says which one is in use).
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("uamtool._native", ["uamtool/_native.c"], optional=True,
                             extra_compile_args=["-O2", "-ffp-contract=off", "-fno-math-errno"])])
