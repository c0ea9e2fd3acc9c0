"""uamtool.sim: the UAM in MuJoCo, generated from the vehicle description, in closed loop.

MuJoCo renders offscreen without a display: EGL (Mesa's surfaceless llvmpipe on a CPU) unless
``MUJOCO_GL`` says otherwise (``osmesa``). It must be chosen before ``mujoco`` is imported,
hence here.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
