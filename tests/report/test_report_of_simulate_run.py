"""End to end: ``uamtool simulate --stack all --rerun`` then ``uamtool report``, opened in headless Chromium.

The simulator is driven through its command line (ideal vision, 2 s), so this checks the
report against the run directories simulate really writes, not only against the contract.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from .chromium import ARTIFACTS, Chromium, find_chromium

pytestmark = pytest.mark.slow  # simulates four stacks, reports, opens Chromium

RERUN = Path(sys.executable).with_name("rerun")


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "grasp"
    cmd = [sys.executable, "-m", "uamtool", "-q", "simulate", "--scenario", "grasp", "--stack", "all",
           "--vision", "ideal", "--duration", "2", "--no-record", "--rerun", "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    return out


def test_report_of_a_four_stack_simulate_run_renders_in_chromium(simulated):
    res = subprocess.run([sys.executable, "-m", "uamtool", "report", str(simulated), "--json"],
                         capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    doc = json.loads(res.stdout)
    assert sorted(doc["runs"]) == [f"stack-{k}" for k in range(1, 5)]
    for k in range(1, 5):
        task = doc["runs"][f"stack-{k}"]["task"]
        assert task["n_steps"] >= 40  # 2 s at the 25 Hz camera
    # stack 1 is the main task alone; stack 2 adds the FoV subtask (Section VI)
    assert "fov" not in doc["runs"]["stack-1"]["task"]["activations"]
    assert "fov" in doc["runs"]["stack-2"]["task"]["activations"]
    html = Path(doc["html"])
    assert html == simulated / "report.html"
    binary = find_chromium()
    if binary is None:
        pytest.skip("chromium not found on PATH (apt-get install -y chromium, see dev.sh setup_os)")
    with Chromium(binary) as browser:
        browser.open(html.resolve().as_uri())
        images = browser.evaluate("Array.from(document.images).map(i => [i.dataset.name, i.naturalWidth])")
        browser.screenshot(ARTIFACTS / "report_simulate_stack_all.png")
        assert browser.errors() == []
    names = {n for n, _ in images}
    assert {"section6_task_errors", "object_pose_error", "stage_latency", "sampling_regularity"} <= names
    assert all(w > 0 for _, w in images)


def test_simulate_rerun_recordings_verify_and_show_the_camera_corners(simulated):
    """simulate --rerun logs through SceneLogger.log_frame: corners and poses are in the file."""
    rrd = simulated / "stack-2" / "scene.rrd"
    res = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]
    out = subprocess.run([str(RERUN), "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=60).stdout
    for path in ("/world/vehicle/camera/image/corners", "/world/object/estimate", "/world/object/groundtruth",
                 "/world/vehicle/arm", "/plots/errors/e_s_norm", "/plots/timing/detect", "/status/stack"):
        assert f" - {path} - " in out, path


def test_report_rerun_keeps_the_simulators_own_recording(simulated, tmp_path):
    """simulate --rerun logged camera corners; report --rerun must not replace it by a poorer rebuild."""
    import shutil

    run = tmp_path / "stack-3"
    shutil.copytree(simulated / "stack-3", run)
    before = (run / "scene.rrd").read_bytes()
    res = subprocess.run([sys.executable, "-m", "uamtool", "report", str(run), "--rerun"], capture_output=True,
                         text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    assert (run / "scene.rrd").read_bytes() == before
    assert "the run's own recording, kept" in (run / "report.html").read_text(encoding="utf-8")
