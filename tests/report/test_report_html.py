"""``uamtool report``: one self-contained report.html with every figure, for one or several runs."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.report.html import build_report

from .chromium import ARTIFACTS, Chromium, find_chromium

#: The factory's object is static: no trajectory coloured by error (issue 16).
STACK_ALL_FIGURES = {"section6_task_errors", "object_pose_error", "pose_error_over_time",
                     "pose_error_distributions", "stage_latency", "sampling_regularity"}


RERUN = Path(sys.executable).with_name("rerun")
#: Building a report (figures in PNG and SVG, Rerun recordings) takes seconds: the slow lane.
SLOW = pytest.mark.slow


@pytest.fixture(scope="module")
def stack_all_report(stack_all, tmp_path_factory):
    return build_report([stack_all], tmp_path_factory.mktemp("report"), rerun=True)


@SLOW
def test_report_of_stack_all_folder_shows_the_four_stacks_and_every_figure(stack_all_report):
    rep = stack_all_report
    page = rep.html.read_text(encoding="utf-8")
    assert [r.label for r in rep.runs] == ["stack-1", "stack-2", "stack-3", "stack-4"]
    names = {p.stem for p in rep.figures}
    assert names == STACK_ALL_FIGURES
    for stem in names:  # PNG and SVG of each, non-empty
        for ext in ("png", "svg"):
            f = rep.html.parent / "figures" / f"{stem}.{ext}"
            assert f.stat().st_size > 5000, f
    inlined = re.findall(r'<img class="figure" data-name="([^"]+)"[^>]*src="data:image/png;base64,', page)
    assert set(inlined) == names
    for table in ("tasks", "activations", "pose", "timing", "sampling", "latency"):
        assert f'<table class="{table}">' in page, table
    assert page.count("<h3>stack-") == 4  # one manifest block per stack
    assert "fov" in page and "joint_limits" in page  # activation intervals of the subtasks


@SLOW
def test_report_rerun_writes_one_verified_recording_per_stack(stack_all_report):
    out = stack_all_report.html.parent
    assert [p.relative_to(out).as_posix() for p in stack_all_report.rerun] == [
        f"stack-{k}/scene.rrd" for k in range(1, 5)]
    res = subprocess.run([str(RERUN), "rrd", "verify", *map(str, stack_all_report.rerun)], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "stack-1/scene.rrd" in stack_all_report.html.read_text(encoding="utf-8")


@SLOW
def test_report_is_self_contained(stack_all_report):
    """No external resources: every src/href is inline data or an in-page anchor."""
    page = stack_all_report.html.read_text(encoding="utf-8")
    for attr in re.findall(r'(?:src|href)="([^"]*)"', page):
        assert attr.startswith(("data:", "#")), attr[:60]


@SLOW
def test_task_outcomes_in_the_summary_follow_the_run_files(stack_all_report):
    s = stack_all_report.summary["runs"]
    assert s["stack-4"]["task"]["min_joint_limit_distance"] > s["stack-1"]["task"]["min_joint_limit_distance"] - 1e-9
    assert "joint_limits" in s["stack-4"]["task"]["activations"]
    assert "joint_limits" not in s["stack-1"]["task"]["activations"]
    ape = s["stack-1"]["object_pose_error"]["translation_m"]
    assert 0.001 < ape["stats"]["rmse"] < 0.05  # the factory's estimate noise is mm to cm
    assert s["stack-1"]["timing"]["stages"][1]["stage"] == "detect"
    assert s["stack-1"]["timing"]["stages"][1]["deadline_misses"] == 6  # every 50th of 300 steps at 60 ms


@SLOW
def test_several_runs_side_by_side_include_the_plugging_panel(stack_all, plug_run, tmp_path):
    rep = build_report([stack_all, plug_run], tmp_path / "both")
    names = {p.stem for p in rep.figures}
    assert {"section6_task_errors", "section7_task_errors"} <= names
    labels = [r.label for r in rep.runs]
    assert labels == ["grasp/stack-1", "grasp/stack-2", "grasp/stack-3", "grasp/stack-4", "plug"]
    plug = rep.summary["runs"]["plug"]["timing"]["step_sampling"]
    assert plug["dropouts"] == 2 and plug["missing_samples"] == 4


@SLOW
def test_report_renders_in_headless_chromium_with_every_figure(stack_all_report):
    """The page loads without console errors, every <img> decodes, and a screenshot is kept."""
    binary = find_chromium()
    if binary is None:
        pytest.skip("chromium not found on PATH (apt-get install -y chromium, see dev.sh setup_os)")
    with Chromium(binary) as browser:
        browser.open(stack_all_report.html.resolve().as_uri())
        images = browser.evaluate(
            "Array.from(document.images).map(i => ({name: i.dataset.name, ok: i.complete && i.naturalWidth > 0,"
            " w: i.getBoundingClientRect().width}))")
        shot = browser.screenshot(ARTIFACTS / "report_stack_all.png")
        errors = browser.errors()
    assert errors == []
    assert {i["name"] for i in images} == STACK_ALL_FIGURES
    assert all(i["ok"] and i["w"] > 100 for i in images), images
    import matplotlib.image as mpimg

    px = mpimg.imread(shot)
    assert px.shape[0] > 2000 and px.shape[1] >= 500  # the whole page, not just the viewport
    assert px.std() > 0.05  # not a blank page


@SLOW
def test_figures_come_from_the_run_files_alone(stack_all, tmp_path):
    """A copied (old) run folder reports without the simulator or MuJoCo being imported."""
    old = tmp_path / "archive" / "grasp"
    shutil.copytree(stack_all, old)
    script = textwrap.dedent(f"""
        import sys
        from uamtool.report.html import build_report
        rep = build_report([{str(old)!r}], {str(tmp_path / 'out')!r})
        loaded = [m for m in sys.modules if m == "mujoco" or m.startswith("uamtool.sim")]
        assert not loaded, loaded
        print(len(rep.figures))
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert int(out.stdout.split()[-1]) == 2 * len(STACK_ALL_FIGURES)


@SLOW
def test_report_command_writes_into_the_run_folder_by_default(plug_run, tmp_path):
    run = tmp_path / "plug"
    shutil.copytree(plug_run, run)
    res = CliRunner().invoke(app, ["report", str(run)])
    assert res.exit_code == 0, res.output
    assert (run / "report.html").is_file()
    assert (run / "figures" / "section7_task_errors.svg").is_file()
    assert "wrote" in res.output


def test_activation_bands_and_camera_period_come_from_the_manifest(plug_run, tmp_path):
    """fov_on/fov_off and cog_on/cog_off of the scenario's controller section set the drawn bands;
    the camera period falls back to the vehicle description (arcas-octorotor: 14 Hz)."""
    import json

    from uamtool.report.figures import _task_band
    from uamtool.io.rundir.reader import load_run

    manifest = {"config": {"scenario": {"vehicle": "arcas-octorotor",
                                        "controller": {"fov_on": 0.22, "fov_off": 0.18, "cog_on": 0.17,
                                                       "cog_off": 0.13}}}}
    assert _task_band(manifest, "cog", (0, 0)) == (0.13, 0.17)
    assert _task_band(manifest, "fov", (0, 0)) == (0.18, 0.22)
    assert _task_band({"config": {}}, "cog", (0.1, 0.2)) == (0.1, 0.2)
    run = tmp_path / "plug"
    shutil.copytree(plug_run, run)
    doc = json.loads((run / "manifest.json").read_text())
    doc["config"] = manifest["config"]  # no camera_rate_hz: the vehicle's camera rate is the budget
    doc["status"] = doc.pop("status")  # keep "status" last
    (run / "manifest.json").write_text(json.dumps(doc))
    assert load_run(run).camera_period == pytest.approx(1 / 14)


@SLOW
def test_a_bare_run_without_poses_or_timing_still_reports(tmp_path):
    """A replay of a log without ground truth: only timeseries.parquet with the contract's columns."""
    from . import runs_factory

    run = runs_factory.make_run(tmp_path / "replay", stack="3", duration=4.0)
    (run / "timing.parquet").unlink()
    for f in (run / "poses").iterdir():
        f.unlink()
    rep = build_report([run], tmp_path / "out")
    page = rep.html.read_text(encoding="utf-8")
    assert "No run has both poses/estimate.tum and poses/groundtruth.tum" in page
    assert {p.stem for p in rep.figures} == {"section6_task_errors", "sampling_regularity"}


@SLOW
def test_runs_with_the_same_folder_name_keep_separate_columns(tmp_path):
    from . import runs_factory

    a = runs_factory.make_run(tmp_path / "day1" / "run", duration=2.0)
    b = runs_factory.make_run(tmp_path / "day2" / "run", duration=2.0)
    rep = build_report([a, b], tmp_path / "out")
    assert sorted(rep.summary["runs"]) == ["day1/run", "day2/run"]
