"""Test set-up: headless rendering and plotting, no writes to the home folder, external data."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("MPLBACKEND", "Agg")
_home = Path(tempfile.mkdtemp(prefix="uamtool-test-home-"))
for _var in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "MPLCONFIGDIR"):
    os.environ.setdefault(_var, str(_home / _var.lower()))

import pytest  # noqa: E402

#: Third-party data with published reference results (never copied into the repository).
EXTERNAL = Path(os.environ.get("UAMTOOL_EXTERNAL_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "datasets" / "external"))


@pytest.fixture
def external() -> Path:
    """The folder ../shared/datasets/external, or skip when it is absent (e.g. a user's clone)."""
    if not EXTERNAL.is_dir():
        pytest.skip(f"third-party data folder {EXTERNAL} is absent (set UAMTOOL_EXTERNAL_DATA to use another)")
    return EXTERNAL
