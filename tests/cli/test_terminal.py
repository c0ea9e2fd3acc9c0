"""A terminal that behaves: progress on stderr (a line every few seconds when it is not a terminal), results
alone on stdout, no third-party INFO logging without -v, readable --help, and full marker poses from detect."""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import typer.main
from typer.testing import CliRunner

from uamtool.cli import app
from uamtool.cli._common import PROGRESS_INTERVAL_S, ProgressReporter
from uamtool.geometry import make_transform, matrix_to_rpy, rpy_to_matrix

UAMTOOL = Path(sys.executable).with_name("uamtool")
#: What a progress bar or a redraw leaves in a stream: carriage returns, ANSI escapes, rich's bar glyphs.
BAR_CHARS = re.compile(r"\r|\x1b\[|[\u2500-\u257f\u2580-\u259f]")
#: What typer shows without metavars: <str>, <path>, <int range>, <list[Path]>, <a|b>, and {name} in a usage line.
PY_TYPES = re.compile(r"<(?:str|int|float|path|bool|text|int range|float range|list\[[^\]]*\]|\w+(?:\|\w+)+)>"
                      r"|\{\w+\}|list\[\w+\]")


def _run_watching_stderr(args: list[str], cwd: Path, timeout: float = 240) -> tuple[int, str, str, list[float]]:
    """Run ``uamtool ARGS`` with stdout and stderr redirected to files; the wall time (from the start)
    at which each stderr line appeared, polled every 0.1 s, and the exit time last."""
    out_f, err_f = cwd / "stdout.txt", cwd / "stderr.txt"
    env = {k: v for k, v in os.environ.items() if k not in ("FORCE_COLOR", "COLUMNS")}
    with open(out_f, "wb") as out, open(err_f, "wb") as err:
        t0 = time.monotonic()
        proc = subprocess.Popen([str(UAMTOOL), *args], stdout=out, stderr=err, cwd=cwd, env=env,
                                start_new_session=True)
        arrivals: list[float] = []
        seen = 0
        while proc.poll() is None:
            n = err_f.read_bytes().count(b"\n")
            arrivals += [time.monotonic() - t0] * (n - seen)
            seen = n
            if time.monotonic() - t0 > timeout:
                proc.kill()
                proc.wait()
                pytest.fail(f"uamtool {' '.join(args)} ran past {timeout} s")
            time.sleep(0.1)
        t_end = time.monotonic() - t0
    text = err_f.read_text(encoding="utf-8", errors="replace")
    arrivals += [t_end] * (text.count("\n") - seen)
    return proc.returncode, out_f.read_text(encoding="utf-8"), text, [*arrivals, t_end]


@pytest.mark.slow
def test_simulate_with_redirected_output_keeps_progress_on_stderr_and_logs_quiet(tmp_path):
    """Rendered vision, four stacks of 20 s of flight one after the other (long enough to show the cadence on a
    fast machine; it imports PyOpenGL, which logs an INFO line at import)."""
    rc, out, err, arrivals = _run_watching_stderr(
        ["simulate", "--stack", "all", "--workers", "1", "--duration", "20", "--no-record", "-o", str(tmp_path / "run")],
        tmp_path)
    assert rc == 0, err[-2000:]
    # stdout: the result line alone, no bar, no progress line
    assert not BAR_CHARS.search(out) and "stack 1: t =" not in out and "simulate:" not in out
    assert str(tmp_path / "run") in out.strip().splitlines()[-1] and "frames" in out
    # stderr: progress lines with sim time, frames, real-time factor; never silent for 10 s of wall time
    progress = [ln for ln in err.splitlines() if re.match(r"simulate: stack \d: t = ", ln)]
    assert len(progress) >= 2, err
    assert all(re.search(r"t = +[\d.]+ / \d+ s, \d+ frames, [\d.]+x real time", ln) for ln in progress), progress
    assert not BAR_CHARS.search(err)
    wall = arrivals[-1]
    assert wall > 2 * PROGRESS_INTERVAL_S, f"the run took {wall:.1f} s: too short to show the cadence"
    gaps = np.diff([0.0, *arrivals])
    assert gaps.max() <= 10.0, (gaps.round(1).tolist(), err)
    # no INFO line of another library (PyOpenGL, numba, MuJoCo, matplotlib, numexpr)
    assert not [ln for ln in err.splitlines() if re.match(r"(INFO|DEBUG) (?!uamtool)", ln)], err


@pytest.mark.slow
def test_third_party_info_logging_appears_with_verbose(tmp_path):
    """The oracle of the test above: the PyOpenGL INFO line is there to be silenced."""
    res = subprocess.run([str(UAMTOOL), "-v", "simulate", "--stack", "1", "--duration", "0.3", "--no-record",
                          "-o", str(tmp_path / "run")], capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert re.search(r"^INFO OpenGL", res.stderr, re.M), res.stderr[-2000:]


def test_progress_without_a_terminal_prints_a_line_every_interval_even_while_busy():
    stream = io.StringIO()  # not a terminal
    with ProgressReporter("simulate", enabled=True, interval=0.2, stream=stream) as bar:
        bar.update("setup", "preparing")
        time.sleep(0.5)  # one long call: the heartbeat repeats the line
        bar.remove("setup")
        for k in range(3):
            bar.update("1", f"stack 1: t = {k}.0 / 2 s")
            time.sleep(0.25)
        bar.update("1", "stack 1: t = 2.0 / 2 s, done")
    lines = stream.getvalue().splitlines()
    assert lines.count("simulate: preparing") >= 2
    assert lines[-1] == "simulate: stack 1: t = 2.0 / 2 s, done"
    assert all(ln.startswith("simulate: ") for ln in lines) and not BAR_CHARS.search(stream.getvalue())


def test_progress_on_a_terminal_draws_on_stderr_not_stdout(capsys):
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    with ProgressReporter("replay", enabled=True, stream=tty) as bar:
        bar.update("log", "log.mcap: 10 frames", completed=10, total=20)
        bar.message("failed job x: reason")
    assert "log.mcap: 10 frames" in tty.getvalue() and "failed job x" in tty.getvalue()
    assert capsys.readouterr().out == ""
    quiet = io.StringIO()
    with ProgressReporter("replay", enabled=False, stream=quiet) as bar:
        bar.update("log", "nothing")
    assert quiet.getvalue() == ""


def _commands(group, path=()):
    for name, cmd in group.commands.items():
        if hasattr(cmd, "commands"):
            yield from _commands(cmd, (*path, name))
        else:
            yield (*path, name)


def test_help_shows_readable_metavars_and_no_python_types_or_braces():
    runner = CliRunner()
    seen = {}
    for path in _commands(typer.main.get_command(app)):
        res = runner.invoke(app, [*path, "--help"])
        assert res.exit_code == 0, (path, res.output)
        text = res.output
        assert not PY_TYPES.search(text), (path, PY_TYPES.search(text).group(0))
        seen[" ".join(path)] = text
    assert "Usage: uamtool detect [OPTIONS] IMAGES..." in seen["detect"]
    assert "Usage: uamtool replay [OPTIONS] LOG" in seen["replay"]
    assert re.search(r"--every N\b", seen["calib intrinsics"])
    assert re.search(r"--size X\b", seen["detect"]) and re.search(r"--camera PATH\b", seen["detect"])
    assert re.search(r"-f, --format tum\|kitti\|euroc\|bag", seen["metrics ape"])
    assert "Usage: uamtool metrics ape [OPTIONS] GT EST" in seen["metrics ape"]


def test_detect_prints_each_markers_full_pose_in_text_and_json(tmp_path):
    from uamtool.vision import ObjectModel
    from uamtool.vision.synthetic import render_markers

    from vision.helpers import CAMERA

    model = ObjectModel.single_marker(7, 0.1)
    rpy = np.array([np.pi + 0.3, 0.2, 0.4])
    T = make_transform(rpy_to_matrix(rpy), [0.05, -0.03, 0.6])
    img = tmp_path / "m.png"
    cv2.imwrite(str(img), render_markers(CAMERA, model, T))
    cam = tmp_path / "cam.yaml"
    cam.write_text(CAMERA.to_yaml())
    res = CliRunner().invoke(app, ["detect", str(img), "--camera", str(cam), "--size", "0.1", "--json"])
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)["images"][0]["markers"][0]
    assert np.allclose(m["translation_m"], T[:3, 3], atol=0.005)
    R = cv2.Rodrigues(np.array(m["rotation_vector_rad"], dtype=float))[0]  # OpenCV's own inverse as the oracle
    assert np.degrees(np.arccos(np.clip((np.trace(R.T @ T[:3, :3]) - 1) / 2, -1, 1))) < 1.0
    truth = np.degrees(matrix_to_rpy(T[:3, :3]))
    assert np.allclose(m["rpy_deg"], truth, atol=1.0), (m["rpy_deg"], truth)
    text = CliRunner().invoke(app, ["detect", str(img), "--camera", str(cam), "--size", "0.1"])
    assert text.exit_code == 0, text.output
    line = next(ln for ln in text.stdout.splitlines() if "t_cam_marker" in ln)
    nums = [float(v) for v in re.findall(r"-?\d+\.\d+", line)]
    assert len(nums) == 9 and "rvec" in line and "rpy" in line and line.rstrip().endswith("deg")
    assert np.allclose(nums[:3], m["translation_m"], atol=1e-4) and np.allclose(nums[6:], m["rpy_deg"], atol=0.01)
