"""Shared inputs of the batch tests: a short rendered recording (made here with ``simulate``), copies of
it as a folder of flights with one corrupt log among them, and batch files."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

from .helpers import N_FLIGHTS

if str(Path(__file__).resolve().parents[1]) not in sys.path:  # tests/, for vision.bagdata (calibration logs)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


@pytest.fixture(scope="session")
def recording(tmp_path_factory) -> Path:
    """A 2 s grasp flight with the rendered camera: recording.mcap + topics.toml (what replay needs)."""
    from uamtool.sim.run import simulate
    from uamtool.sim.scenario import load_scenario

    out = tmp_path_factory.mktemp("recording") / "run"
    simulate(load_scenario("grasp").with_overrides({"duration": 2.0}), ["4"], out, vision="rendered", seed=0,
             record=True)
    return out


@pytest.fixture(scope="session")
def flights(recording, tmp_path_factory) -> Path:
    """``logs/flight-01..08/`` (copies of the recording) and ``logs/corrupt/`` (the recording cut short)."""
    root = tmp_path_factory.mktemp("flights")
    for i in range(1, N_FLIGHTS + 1):
        d = root / "logs" / f"flight-{i:02d}"
        d.mkdir(parents=True)
        for name in ("recording.mcap", "topics.toml"):
            shutil.copy(recording / name, d / name)
    bad = root / "logs" / "corrupt"
    bad.mkdir()
    data = (recording / "recording.mcap").read_bytes()
    (bad / "recording.mcap").write_bytes(data[: len(data) // 3])
    shutil.copy(recording / "topics.toml", bad / "topics.toml")
    return root
