"""The shipped sample recordings replay on a fresh clone (issue 6, item 7)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

DATASETS = Path(__file__).resolve().parents[2] / "datasets"


@pytest.mark.parametrize(("name", "log"), [("grasp-stack4", "recording.mcap"), ("plug-stack4", "recording.bag")])
def test_shipped_dataset_replays_and_recomputes_the_recorded_commands(name, log, tmp_path):
    folder = DATASETS / name
    assert (folder / log).is_file() and (folder / "topics.toml").is_file()
    res = subprocess.run([sys.executable, "-m", "uamtool", "-q", "replay", str(folder), "--out", str(tmp_path / "run")],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    ts = pd.read_parquet(tmp_path / "run" / "timeseries.parquet")
    assert len(ts) > 150 and ts.vision_ok.mean() > 0.9
    # Same code, same inputs: the recorded commands come back exactly (regenerate the files with
    # datasets/regenerate.sh after changing the control law, the vision or the simulator).
    assert ts.cmd_diff_norm.max() < 1e-9
    assert ts.done.any()  # the recorded mission completed, and so does the replayed controller


def test_datasets_stay_small():
    total = sum(p.stat().st_size for p in DATASETS.rglob("*") if p.is_file())
    assert total < 20 * 2**20
