"""The summary table's types survive parquet, CSV and markdown whatever the swept values are."""

from __future__ import annotations

import pandas as pd

from uamtool.batch.spec import Job
from uamtool.batch.summary import comparable, failure_row, table, to_markdown, write_table


def test_mixed_sweep_values_and_failures_write_to_parquet_csv_and_markdown(tmp_path):
    rows = []
    for i, (v, order) in enumerate(((0.2, ["main", "fov"]), (False, ["fov", "main"]), ("auto", None))):
        job = Job(f"j{i}", "simulate", {"stack": "4", "seed": i}, {"controller.cog_on": v, "order": order}, i)
        rows.append(failure_row(job, "bad | value\nsecond line", 0.5))
    df = table(rows)
    paths = write_table(df, tmp_path)
    back = pd.read_parquet(paths[0])
    assert back["param.controller.cog_on"].tolist() == ["0.2", "False", "auto"]
    assert back["param.order"].tolist()[:2] == ["main+fov", "fov+main"] and pd.isna(back["param.order"].iloc[2])
    assert back["seed"].tolist() == [0, 1, 2] and str(back["seed"].dtype) == "Int64"
    md = to_markdown(back)
    assert "bad \\| value second line" in md and md.count("\n") == 2 + 3
    assert list(pd.read_csv(paths[1])["job"]) == ["j0", "j1", "j2"]
    assert "wall_s" in df.columns and "wall_s" not in comparable(df).columns
    assert not [c for c in comparable(df).columns if c.startswith("timing_") or c == "this_run"]
