"""The example CI workflow of docs/ci parses and does what docs/batch.md says."""

from __future__ import annotations

import shutil
from pathlib import Path

from uamtool.batch import load_batch, load_thresholds

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_example_thresholds_and_batch_file_are_valid(tmp_path):
    th = load_thresholds(DOCS / "ci" / "thresholds.toml")
    assert {(t.kind, t.column) for t in th} >= {("calib_check", "calib_rot_deg"), ("calib_check", "calib_trans_mm"),
                                                ("simulate", "final_e_p_norm"), ("simulate", "done")}
    # laid out as the workflow expects: ci/ next to logs/calib/ and calibration/
    shutil.copytree(DOCS / "ci", tmp_path / "ci")
    for f in ("logs/calib/2026-12-01.mcap", "logs/calib/2026-12-08.mcap", "logs/calib/topics.toml",
              "calibration/extrinsics.yaml", "calibration/plate.toml"):
        (tmp_path / f).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / f).write_text("")
    spec = load_batch(tmp_path / "ci" / "calibration.toml")
    assert [j.id for j in spec.jobs] == ["cam-2026-12-01", "cam-2026-12-08"]
    assert all(j.kind == "calib_check" and j.params["tolerance"]["trans_mm"] == 10.0 for j in spec.jobs)
    workflow = (DOCS / "ci" / "calibration-check.yml").read_text()
    assert "uamtool -q batch ci/calibration.toml" in workflow and "--check ci/thresholds.toml" in workflow
