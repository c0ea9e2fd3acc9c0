"""Which implementation of the hot paths runs: the compiled ``uamtool._native`` or the Python references.

``uamtool/_native.c`` holds C transcriptions of four hot paths (the task kernel's evaluate and
assemble, the robust law's Gram/Cholesky solve, and the simulator's 1 kHz plant step). The
Python code they transcribe stays in the package as the reference; the tests check that both
give the same numbers. The extension is built by ``pip install`` when a C compiler is present
(``setup.py``, ``optional=True``); without it, or with ``UAMTOOL_NATIVE=0`` in the environment,
everything runs on the Python references (slower, same results to rounding).
"""

from __future__ import annotations

import os
from types import ModuleType

__all__ = ["lib", "mujoco_functions", "summary"]


def _load() -> ModuleType | None:
    if os.environ.get("UAMTOOL_NATIVE", "1") == "0":
        return None
    try:
        from uamtool import _native
    except ImportError:
        return None
    return _native


lib: ModuleType | None = _load()

_mj_functions: tuple[int, int] | None = None


def mujoco_functions() -> tuple[int, int] | None:
    """Addresses of ``mj_step1`` and ``mj_step2`` in the loaded MuJoCo library, or None."""
    global _mj_functions
    if _mj_functions is None:
        import ctypes
        from pathlib import Path

        import mujoco

        here = Path(mujoco.__file__).parent
        paths = [*here.glob("libmujoco.so*"), *here.glob("libmujoco*.dylib"), *here.glob("mujoco.dll")]
        if not paths:
            return None
        so = ctypes.CDLL(str(paths[0]))
        _mj_functions = tuple(ctypes.cast(getattr(so, n), ctypes.c_void_p).value or 0  # type: ignore[assignment]
                              for n in ("mj_step1", "mj_step2"))
    return _mj_functions


def summary() -> str:
    """One line for ``uamtool info``."""
    if lib is not None:
        return "compiled (uamtool._native)"
    why = "UAMTOOL_NATIVE=0" if os.environ.get("UAMTOOL_NATIVE", "1") == "0" else "extension not built"
    return f"Python references ({why})"
