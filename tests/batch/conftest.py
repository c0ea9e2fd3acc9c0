"""Shared inputs of the batch tests: a short rendered recording (made here with ``simulate``, once for all
xdist workers), copies of it as a folder of flights with one corrupt log among them, and the same layout
with empty files for the tests that only glob it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from .helpers import N_FLIGHTS


def _record(folder: Path) -> None:
    # local: the simulator (MuJoCo, EGL) is imported only by a test session that needs the recording
    from uamtool.sim.run import simulate
    from uamtool.sim.scenario import load_scenario

    simulate(load_scenario("grasp").with_overrides({"duration": 2.0}), ["4"], folder / "run", vision="rendered",
             seed=0, record=True)


@pytest.fixture(scope="session")
def recording(build_once) -> Path:
    """A 2 s grasp flight with the rendered camera (replay detects the markers in its images): recording.mcap +
    topics.toml."""
    return build_once("batch-recording", _record) / "run"


def _layout(root: Path, recording: Path | None) -> Path:
    """``logs/flight-01..08/`` and ``logs/corrupt/`` (the recording cut short), each with recording.mcap and
    topics.toml: copies of ``recording``, or empty files without one."""
    for i in range(1, N_FLIGHTS + 1):
        d = root / "logs" / f"flight-{i:02d}"
        d.mkdir(parents=True)
        for name in ("recording.mcap", "topics.toml"):
            if recording is None:
                (d / name).touch()
            else:
                shutil.copy(recording / name, d / name)
    bad = root / "logs" / "corrupt"
    bad.mkdir()
    if recording is None:
        (bad / "recording.mcap").touch()
        (bad / "topics.toml").touch()
        return root
    data = (recording / "recording.mcap").read_bytes()
    (bad / "recording.mcap").write_bytes(data[: len(data) // 3])
    shutil.copy(recording / "topics.toml", bad / "topics.toml")
    return root


@pytest.fixture(scope="session")
def flights(recording, tmp_path_factory) -> Path:
    """``logs/flight-01..08/`` (copies of the recording) and ``logs/corrupt/`` (the recording cut short)."""
    return _layout(tmp_path_factory.mktemp("flights"), recording)


@pytest.fixture(scope="session")
def flight_folders(tmp_path_factory) -> Path:
    """The layout of :func:`flights` with empty files: for what only matches names (log globs)."""
    return _layout(tmp_path_factory.mktemp("flight-folders"), None)
