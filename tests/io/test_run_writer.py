"""RunWriter: the run directory of docs/design.md, status written last, nothing half-written on failure."""

from __future__ import annotations

import hashlib
import json
import os
import stat
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from uamtool.geometry import make_transform, matrix_to_quat, rpy_to_matrix
from uamtool.io.rundir import REQUIRED_COLUMNS, RunWriter, write_group_manifest


def _row(t: float, dof: int = 2) -> dict:
    row = {c: 0.5 for c in REQUIRED_COLUMNS}
    row.update(t=t, stack="4", phase="approach", active_tasks="position,orientation", vision_ok=True, n_markers=2)
    row.update({f"cmd_dq{i + 1}": 0.0 for i in range(dof)} | {f"q{i + 1}": 0.1 * i for i in range(dof)})
    return row


def test_complete_run_writes_every_file_and_status_last(tmp_path: Path) -> None:
    inp = tmp_path / "input.bin"
    inp.write_bytes(b"abc" * 1000)
    run_dir = tmp_path / "run"
    T = make_transform(rpy_to_matrix([0.1, -0.2, 0.3]), [1.0, 2.0, 3.0])
    with RunWriter(run_dir, kind="replay", config={"gain": np.array([1.0, 2.0])}, seed=7, inputs=[inp], dof=2) as run:
        assert json.loads((run_dir / "manifest.json").read_text())["status"] == "running"
        for k in range(5):
            run.add_row(_row(0.04 * k))
            run.add_timing({"t": 0.04 * k, "detect_s": 1e-3})
            run.add_estimate(0.04 * k, T)
            run.add_groundtruth(0.04 * k, T)
        assert not (run_dir / "timeseries.parquet").exists()
    text = (run_dir / "manifest.json").read_text()
    m = json.loads(text)
    assert list(m)[-1] == "status" and m["status"] == "complete"
    assert m["seed"] == 7 and m["config"]["gain"] == [1.0, 2.0] and m["rows"] == 5
    assert m["inputs"][0]["sha256"] == hashlib.sha256(inp.read_bytes()).hexdigest()
    assert m["start"] <= m["end"] and "rosbags" in m["versions"]
    ts = pd.read_parquet(run_dir / "timeseries.parquet")
    assert set(REQUIRED_COLUMNS) <= set(ts.columns) and len(ts) == 5
    assert pd.read_parquet(run_dir / "timing.parquet")["detect_s"].tolist() == [1e-3] * 5
    tum = np.loadtxt(run_dir / "poses" / "estimate.tum", comments="#")
    assert tum.shape == (5, 8)
    np.testing.assert_allclose(tum[0, 1:4], [1.0, 2.0, 3.0])
    q = matrix_to_quat(T[:3, :3])  # wxyz; TUM is x y z w
    np.testing.assert_allclose(tum[0, 4:8], [q[1], q[2], q[3], q[0]], atol=1e-9)
    assert not list(run_dir.rglob("*.part"))


def test_exception_marks_the_run_failed_with_the_reason_and_keeps_every_frame(tmp_path: Path) -> None:
    """Nothing computed is thrown away: the tables up to the last frame, the recording closed properly."""
    run_dir = tmp_path / "run"
    with pytest.raises(RuntimeError), RunWriter(run_dir, kind="simulate", dof=2) as run:
        rec = run.recorder()
        rec.imu(0, [0.0, 0.0, 0.0])
        run.add_row(_row(0.0))
        run.add_row(_row(0.04))
        raise RuntimeError("thrust saturated at t=3.2 s")
    m = json.loads((run_dir / "manifest.json").read_text())
    assert list(m)[-2:] == ["reason", "status"] and m["status"] == "failed"
    assert "RuntimeError: thrust saturated at t=3.2 s" in m["reason"] and "t = 0.040 s" in m["reason"]
    assert m["t_last"] == 0.04 and m["rows"] == 2
    assert pd.read_parquet(run_dir / "timeseries.parquet")["t"].tolist() == [0.0, 0.04]
    from mcap.reader import make_reader

    with open(run_dir / "recording.mcap", "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 1  # summary written
    assert not [p for p in run_dir.rglob("*") if p.name.startswith(".")]


def test_keyboard_interrupt_marks_the_run_interrupted(tmp_path: Path) -> None:
    from uamtool.errors import Interrupted

    with pytest.raises(KeyboardInterrupt), RunWriter(tmp_path / "run", kind="replay", dof=2) as run:
        run.add_row(_row(1.5))
        raise Interrupted(15, "at log time 1.500 s")
    m = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert m["status"] == "interrupted" and m["reason"].startswith("interrupted by SIGTERM at log time 1.500 s")


def test_missing_required_columns_fail_the_run_and_say_which(tmp_path: Path) -> None:
    run = RunWriter(tmp_path / "run", kind="replay", dof=2)
    row = _row(0.0)
    del row["e_g_norm"], row["q2"]
    run.add_row(row)
    with pytest.raises(ValueError, match="e_g_norm, q2"):
        run.close()
    assert json.loads((tmp_path / "run" / "manifest.json").read_text())["status"] == "failed"


def test_keep_partial_writes_what_was_collected_but_still_says_failed(tmp_path: Path) -> None:
    run = RunWriter(tmp_path / "run", kind="simulate", dof=2)
    run.add_row(_row(0.0))
    run.fail("lost the marker", keep_partial=True)
    m = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert m["status"] == "failed" and "timeseries.parquet" in m["outputs"]
    assert len(pd.read_parquet(tmp_path / "run" / "timeseries.parquet")) == 1


def test_group_manifest_lists_each_stack_with_its_status(tmp_path: Path) -> None:
    for i in (1, 2):
        with RunWriter(tmp_path / f"stack-{i}", kind="simulate", dof=2) as run:
            run.add_row(_row(0.0))
    write_group_manifest(tmp_path, ["stack-1", "stack-2"], kind="simulate", seed=3)
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["runs"] == [{"path": "stack-1", "status": "complete"}, {"path": "stack-2", "status": "complete"}]
    assert list(m)[-1] == "status"


def test_outputs_get_the_umask_mode_not_mkstemps_0600(tmp_path: Path) -> None:
    with RunWriter(tmp_path / "run", kind="replay") as run:
        run.recorder().imu(0, [0.0, 0.0, 0.0])
    mask = os.umask(0)
    os.umask(mask)
    for name in ("manifest.json", "timeseries.parquet", "recording.mcap", "poses/estimate.tum"):
        assert stat.S_IMODE((tmp_path / "run" / name).stat().st_mode) == 0o666 & ~mask, name


def test_manifest_is_strict_json_nan_becomes_null(tmp_path: Path) -> None:
    with RunWriter(tmp_path / "run", kind="replay", config={"x": float("nan"), "v": np.array([1.0, np.inf])}):
        pass
    text = (tmp_path / "run" / "manifest.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    m = json.loads(text)
    assert m["config"] == {"x": None, "v": [1.0, None]}
