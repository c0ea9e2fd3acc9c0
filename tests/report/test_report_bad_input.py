"""Bad input gives one clear line naming what, where and what to do, and a non-zero exit code."""

from __future__ import annotations

import json
import shutil

import pytest
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.errors import InputError
from uamtool.metrics import NoMatchingStampsError, associate
from uamtool.io.rundir.reader import RunDirError, load_run
from uamtool.io.trajectory import read_euroc, read_kitti, read_tum

GOOD = "1.0 0 0 0 0 0 0 1\n1.1 0.1 0 0 0 0 0 1\n1.2 0.2 0 0 0 0 0 1\n"


def _cli(*args: str):
    res = CliRunner().invoke(app, list(args))
    return res.exit_code, res.stdout, res.stderr


def _one_error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("uamtool: error: ")
    return lines[0]


@pytest.fixture
def copy_run(plug_run, tmp_path):
    def make(name: str = "run"):
        dst = tmp_path / name
        shutil.copytree(plug_run, dst)
        return dst
    return make


def _set_manifest(run, **changes):
    doc = json.loads((run / "manifest.json").read_text())
    doc.pop("status")
    doc.update(changes)
    (run / "manifest.json").write_text(json.dumps(doc))


def test_failed_run_is_refused_with_its_reason(copy_run):
    run = copy_run()
    _set_manifest(run, reason="SimulationError: vehicle left the arena at t=3.2 s", status="failed")
    code, _, err = _cli("report", str(run))
    line = _one_error_line(err)
    assert code == 2
    assert "the run failed" in line and "left the arena at t=3.2 s" in line and str(run) in line


def test_incomplete_run_is_refused(copy_run):
    run = copy_run()
    _set_manifest(run, status="running")
    with pytest.raises(RunDirError, match="incomplete .*'running'"):
        load_run(run)


def test_run_without_timeseries_or_manifest_is_refused(copy_run, tmp_path):
    run = copy_run()
    (run / "timeseries.parquet").unlink()
    with pytest.raises(RunDirError, match="timeseries.parquet is missing"):
        load_run(run)
    (tmp_path / "empty").mkdir()
    code, _, err = _cli("report", str(tmp_path / "empty"))
    assert code == 2 and "no manifest.json" in _one_error_line(err)


def test_truncated_manifest_names_the_line(copy_run):
    run = copy_run()
    (run / "manifest.json").write_text('{\n  "name": "x",\n  "status": ')
    with pytest.raises(RunDirError, match=r"manifest.json:3: not valid JSON"):
        load_run(run)


def test_a_multi_run_folder_with_a_failed_stack_is_refused(stack_all, tmp_path):
    top = tmp_path / "grasp"
    shutil.copytree(stack_all, top)
    _set_manifest(top / "stack-3", reason="controller diverged", status="failed")
    code, _, err = _cli("report", str(top), "--out", str(tmp_path / "out"))
    assert code == 2 and "stack-3" in _one_error_line(err) and "controller diverged" in err


@pytest.mark.parametrize("text, lineno, what", [
    (GOOD + "1.3 0.3 0 0 0 0 1\n", 4, "expected 8 numbers"),
    ("# header\n" + GOOD.replace("1.1 0.1", "1.1 abc"), 3, "'abc' is not a number"),
    (GOOD + "1.3 0.3 0 nan 0 0 0 1\n", 4, "NaN"),
])
def test_malformed_trajectory_line_is_named(tmp_path, text, lineno, what):
    f = tmp_path / "est.txt"
    f.write_text(text)
    with pytest.raises(InputError, match=rf"est.txt:{lineno}: .*{what}"):
        read_tum(f)
    g = tmp_path / "gt.txt"
    g.write_text(GOOD)
    code, _, err = _cli("metrics", "ape", str(g), str(f))
    assert code == 2
    assert f"est.txt:{lineno}:" in _one_error_line(err)


def test_malformed_kitti_and_euroc_lines_are_named(tmp_path):
    k = tmp_path / "poses.txt"
    k.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(InputError, match=r"poses.txt:2: expected 12 numbers"):
        read_kitti(k)
    e = tmp_path / "data.csv"
    e.write_text("#timestamp,p_x,p_y,p_z,q_w,q_x,q_y,q_z\n1403715524907143168,0.5,1.9,0.9,1,0,0\n")
    with pytest.raises(InputError, match=r"data.csv:2: expected at least 8 numbers"):
        read_euroc(e)


def test_no_overlapping_stamps_gives_both_time_ranges_and_a_hint(tmp_path):
    g = tmp_path / "gt.txt"
    e = tmp_path / "est.txt"
    g.write_text(GOOD)
    e.write_text(GOOD.replace("1.0 ", "101.0 ").replace("1.1 0.1", "101.1 0.1").replace("1.2 0.2", "101.2 0.2"))
    with pytest.raises(NoMatchingStampsError) as info:
        associate(read_tum(g), read_tum(e))
    msg = str(info.value)
    assert "found no matching timestamps" in msg
    assert "[1.000000, 1.200000] s" in msg and "[101.000000, 101.200000] s" in msg
    assert "--t-offset" in msg and "time source" in msg
    code, _, err = _cli("metrics", "rpe", str(g), str(e))
    assert code == 2 and "found no matching timestamps" in _one_error_line(err)
    # and the hint works: shifting the estimate by -100 s associates all three poses
    code, out, err = _cli("metrics", "ape", str(g), str(e), "--t-offset", "-100", "--json")
    assert code == 0, err
    assert json.loads(out)["info"]["n_matched"] == 3


def test_missing_trajectory_file_and_bag_without_topic(tmp_path):
    code, _, err = _cli("metrics", "ape", str(tmp_path / "nope.txt"), str(tmp_path / "nope2.txt"))
    assert code == 2 and "no such trajectory file" in _one_error_line(err)
    code, _, err = _cli("metrics", "ape", "--format", "bag", str(tmp_path), str(tmp_path))
    assert code == 2 and "--topic" in _one_error_line(err)
