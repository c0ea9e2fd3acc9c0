"""Fixtures for the log tests: one small synthetic recording shared by the module that asks for it."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from synth import Written, write_synthetic  # noqa: E402


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Written]:
    """A 2 s recording (160x120 mono8 at 25 Hz, IMU 200 Hz, mocap 100 Hz, joints 50 Hz) and what went in."""
    path = tmp_path_factory.mktemp("rec") / "recording.mcap"
    return path, write_synthetic(path, 2.0, width=160, height=120)
