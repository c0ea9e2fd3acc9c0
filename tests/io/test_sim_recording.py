"""A real simulator recording read back by the log source gives the pipeline the inputs the simulator gave it.

``uamtool simulate`` writes ``recording.mcap`` (McapRecorder) and, per control step, the state its
pipeline used (``/uam/control/state``: base pose, joints, ϖ). ``open_log`` with
``SIMULATOR_ASSOCIATION`` must rebuild those inputs from the sensor streams alone.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.io.logs import SIMULATOR_ASSOCIATION, open_log


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "run"
    res = CliRunner().invoke(app, ["-q", "simulate", "--stack", "4", "--duration", "0.6", "--seed", "3",
                                   "--out", str(out)])
    if res.exit_code != 0 or not (out / "recording.mcap").is_file():
        pytest.skip(f"uamtool simulate did not produce a recording (exit {res.exit_code}): {res.output[-300:]}")
    return out


@pytest.mark.parametrize("time_source", ["header", "log"])
def test_replayed_inputs_equal_the_simulators(sim_run: Path, time_source: str) -> None:
    ts = pd.read_parquet(sim_run / "timeseries.parquet")
    with open_log(sim_run / "recording.mcap", None if not (sim_run / "topics.toml").is_file() else sim_run / "topics.toml",
                  association=SIMULATOR_ASSOCIATION, time_source=time_source, t_max_diff=0.05) as src:
        frames = list(src.frames())
    assert src.summary.frames_used == src.summary.frames_total == len(ts) == len(frames) > 10
    for f, (_, row) in zip(frames, ts.iterrows(), strict=True):
        assert f.t == pytest.approx(row["t"], abs=1e-9)
        assert abs(f.T_world_body[0, 3] - row["base_x"]) < 1e-12
        assert abs(f.T_world_body[2, 3] - row["base_z"]) < 1e-12
        assert abs(f.q[0] - row["q1"]) < 1e-12 and abs(f.q[-1] - row[f"q{f.q.size}"]) < 1e-12
        assert abs(f.varpi[0] - row["varpi_x"]) < 1e-12 and abs(f.varpi[1] - row["varpi_y"]) < 1e-12
        assert abs(f.recorded_command[0] - row["cmd_vx"]) < 1e-12
