"""``uamtool report BATCH_FOLDER`` compares the jobs: box/violin across seeds per configuration and each
metric against the swept gain, next to the usual per-run sections."""

from __future__ import annotations

import re

import pandas as pd
import pytest
from typer.testing import CliRunner

from uamtool.batch import load_batch, run_batch
from uamtool.cli import app

from .helpers import write

pytestmark = pytest.mark.slow  # a batch of four simulations, then its report

SWEEP = """name = "gains"
[[simulate]]
name = "g"
scenario = "grasp"
vision = "ideal"
record = false
[simulate.set]
duration = 1.0
[simulate.sweep]
gains.position = [0.5, 2.0]
seed = "range(2)"
"""


def test_report_of_a_sweep_compares_the_jobs_across_seeds_and_against_the_gain(tmp_path):
    res = run_batch(load_batch(write(tmp_path / "gains.toml", SWEEP)), tmp_path / "gains", workers=2)
    assert res.count("complete") == 4
    cli = CliRunner().invoke(app, ["report", str(res.out)])
    assert cli.exit_code == 0, cli.output
    assert "(4 run(s)" in cli.stdout, "the batch's complete runs are reported as runs"
    page = (res.out / "report.html").read_text()
    batch_at, tasks_at = page.index("Batch comparison: gains"), page.index("<h2 id='tasks'>")
    assert batch_at < tasks_at, "the comparison comes first"
    for stem in ("batch_gains_distributions", "batch_gains_vs_controller.gain_position"):
        assert (res.out / "figures" / f"{stem}.png").is_file() and (res.out / "figures" / f"{stem}.svg").is_file()
        assert f'data-name="{stem}"' in page
    # the jobs table holds one row per job with the swept values
    table = page[batch_at:tasks_at]
    rows = re.findall(r"<tr><td>(g-gain_position=[^<]+)</td>", table)
    assert rows == [f"g-gain_position={g}-seed={s}" for g in ("0.5", "2.0") for s in (0, 1)]
    df = pd.read_parquet(res.out / "summary.parquet")
    assert sorted(df["param.controller.gain_position"].unique()) == [0.5, 2.0]
