"""docs/errors.md "Errors and exit codes" is true: each row's command, run as typed in a folder holding the
inputs the page lists, exits with the row's code and prints the row's message (one line, no traceback)."""

from __future__ import annotations

import fcntl
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "errors.md"
GRASP = (ROOT / "uamtool/sim/scenarios/grasp.toml").read_text()
VEHICLE = (ROOT / "uamtool/model/vehicles/section6_quadrotor.toml").read_text()
RECORDING = ROOT / "datasets/grasp-stack4/recording.mcap"
TUM = "".join(f"{0.1 * i:.1f} {i} 0 0 0 0 0 1\n" for i in range(4))
ARM_URDF = (ROOT / "tests/model/data/uam5.urdf").read_text()
SITE = '<site name="camera_optical" pos="0.5 0 0" xyaxes="0 -1 0 -0.8660254037844386 0 0.5"/>'
MJCF = (ROOT / "tests/model/data/section6.xml").read_text()
MJCF_TOML = (ROOT / "tests/model/data/section6_mjcf.toml").read_text()
ARM_TOML = (ROOT / "tests/model/data/uam5.toml").read_text().replace('urdf = "uam5.urdf"', 'urdf = "arm.urdf"')
SIDE_JOINT = ('<joint name="side" type="revolute"><parent link="upper_arm"/><child link="side_link"/>'
              '<axis xyz="1 0 0"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint><link name="side_link">'
              '<inertial><mass value="0.1"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/>'
              '</inertial></link></robot>')


def _hold_lock(path: Path) -> IO[str]:
    """Hold the lock a writer of the folder takes (as a second uamtool process would) until closed."""
    f = open(path, "a+", encoding="utf-8")  # noqa: SIM115 - closed by the test after the command
    fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    f.write(f"{os.getpid()}\n")
    f.flush()
    return f


def _edit(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


#: How each input of the page's list is made (the page says the same in words).
INPUTS: dict[str, Callable[[Path], Any]] = {
    "recording.mcap": lambda p: p.symlink_to(RECORDING),
    "truncated.mcap": lambda p: p.write_bytes(RECORDING.read_bytes()[:3_400_000]),
    "typo-scenario.toml": lambda p: p.write_text(_edit(GRASP, "noise = 0.003, bias", "noize = 0.003, bias")),
    "nan-rate.toml": lambda p: p.write_text(_edit(GRASP, "imu = { rate_hz = 250.0", "imu = { rate_hz = nan")),
    "offsets.toml": lambda p: p.write_text(_edit(GRASP, "[stacks]", "[faults]\njoint_offsets_deg = [0.5, 0.5]\n[stacks]")),
    "early-stamps.toml": lambda p: p.write_text(_edit(GRASP, "[stacks]", "[faults]\ncamera_time_offset = -0.05\n[stacks]")),
    "typo-vehicle.toml": lambda p: p.write_text(_edit(VEHICLE, "time_constant =", "time_constnt =")),
    "text-mass.toml": lambda p: p.write_text(_edit(VEHICLE, "mass = 3.85", 'mass = "heavy"')),
    "zero-mass.toml": lambda p: p.write_text(_edit(VEHICLE, "mass = 3.85", "mass = 0")),
    "no-mass.toml": lambda p: p.write_text(_edit(VEHICLE, "mass = 3.85", "")),
    "yawless-rotors.toml": lambda p: p.write_text(_edit(_edit(
        VEHICLE, 'layout = "quad-x"', "positions = [[0.2, 0.2, 0], [-0.2, 0.2, 0], [-0.2, -0.2, 0], [0.2, -0.2, 0]]\n"
        "spin = [1, 1, 1, 1]\n"), "arm_length = 0.30", "")),
    "arm.urdf": lambda p: p.write_text(ARM_URDF),
    "continuous.urdf": lambda p: p.write_text(_edit(ARM_URDF, '"elbow" type="revolute"', '"elbow" type="continuous"')),
    "branch.urdf": lambda p: p.write_text(_edit(ARM_URDF, "</robot>", SIDE_JOINT)),
    "urdf-tip.toml": lambda p: p.write_text(_edit(ARM_TOML, 'tip_link = "gripper"', 'tip_link = "griper"')),
    "continuous.toml": lambda p: p.write_text(_edit(ARM_TOML, 'urdf = "arm.urdf"', 'urdf = "continuous.urdf"')),
    "branch.toml": lambda p: p.write_text(_edit(ARM_TOML, 'urdf = "arm.urdf"', 'urdf = "branch.urdf"')),
    "short-arm.toml": lambda p: p.write_text(_edit(_edit(ARM_TOML, 'tip_link = "gripper"', 'tip_link = "turret"'),
                                                   "q_initial_deg = [0.0, -40.0, 60.0, -20.0, 0.0]", "")),
    "frame.xml": lambda p: p.write_text(_edit(MJCF, SITE, f'<frame pos="0.5 0 0">{SITE.replace("0.5 0 0", "0 0 0")}</frame>')),
    "frame.toml": lambda p: p.write_text(_edit(MJCF_TOML, 'mjcf = "section6.xml"', 'mjcf = "frame.xml"')),
    "typo-topics.toml": lambda p: p.write_text(_edit((ROOT / "datasets/grasp-stack4/topics.toml").read_text(),
                                                     "[imu]\ntopic", "[imu]\ntopik")),
    "batch.toml": lambda p: p.write_text("[[simulate]]\n[simulate.set]\nduration = 1.0\n"),
    "typo-batch.toml": lambda p: p.write_text('[[simulate]]\nscenrio = "grasp"\n'),
    "bad-set.toml": lambda p: p.write_text("[[simulate]]\n[simulate.set]\nduration = -1\n"),
    "escape.toml": lambda p: p.write_text('name = "../../x"\n[[simulate]]\n'),
    "typo-thresholds.toml": lambda p: p.write_text("[simulate]\nfinal_e_p_norms = 0.01\n"),
    "strict.toml": lambda p: p.write_text("[simulate]\ndone = true\n"),
    "quick.toml": lambda p: p.write_text('[[simulate]]\nvision = "ideal"\nstack = "1"\nrecord = false\n'
                                         "[simulate.set]\nduration = 0.5\n"),
    "extrinsics.yaml": lambda p: p.write_text("T_body_cam: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"),
    "not-toml.toml": lambda p: p.write_text("name = \n"),
    "gt.tum": lambda p: p.write_text(TUM),
    "short.tum": lambda p: p.write_text("0.0 0 0 0\n"),
    "swapped.tum": lambda p: p.write_text("".join(TUM.splitlines(keepends=True)[i] for i in (0, 2, 1, 3))),
    "dup.tum": lambda p: p.write_text("".join(TUM.splitlines(keepends=True)[i] for i in (0, 1, 1, 3))),
    "busy": lambda p: _hold_lock(p.parent / f".{p.name}.lock"),
    "used": lambda p: (p.mkdir(), (p / "manifest.json").write_text(
        '{"kind": "simulate", "status": "complete", "start": "2026-12-16T10:00:00"}\n')),
}


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def rows() -> list[tuple[str, str, str, int]]:
    """(bad input, command, message, exit code) of each row of the page's tables with a uamtool command."""
    out = []
    for line in PAGE.read_text(encoding="utf-8").splitlines():
        cells = _cells(line) if line.startswith("|") else []
        if len(cells) == 4 and cells[1].startswith("`uamtool "):
            out.append((cells[0], cells[1].strip("`"), cells[2].strip("`"), int(cells[3])))
    return out


def listed_inputs() -> set[str]:
    text = PAGE.read_text(encoding="utf-8").split("The inputs of the examples:", 1)[1]
    return {name.rstrip("/") for line in text.splitlines() if line.startswith("| `")
            for name in re.findall(r"`([^`]+)`", _cells(line)[0])}


ROWS = rows()


def _pattern(message: str) -> re.Pattern[str]:
    return re.compile(".*".join(re.escape(part) for part in message.split("…")))


@pytest.fixture
def folder(tmp_path: Path) -> Iterator[Path]:
    """``tmp_path`` holding every input (a held lock is released at the end)."""
    held = [make(tmp_path / name) for name, make in INPUTS.items()]
    yield tmp_path
    for h in held:
        if hasattr(h, "close"):
            h.close()


def _argv(command: str) -> list[str]:
    words = shlex.split(command)
    assert words[0] == "uamtool"
    return [sys.executable, "-m", "uamtool", *words[1:]]


def test_the_page_has_the_rows_and_the_inputs_it_promises():
    assert len(ROWS) >= 20 and {code for *_, code in ROWS} >= {2, 3, 130, 143}
    assert listed_inputs() == set(INPUTS), "the page's list of inputs and the test's recipes differ"
    used = {w for _, cmd, _, _ in ROWS for w in shlex.split(cmd) if "." in w or w == "used"}
    assert {w for w in used if (Path(w).suffix in (".toml", ".mcap", ".tum", ".yaml") or w == "used")
            and not w.startswith("nope")} <= set(INPUTS)


@pytest.mark.parametrize(("what", "command", "message", "code"), [r for r in ROWS if r[3] < 128],
                         ids=[r[0] for r in ROWS if r[3] < 128])
def test_each_row_exits_with_its_code_and_message(folder, what, command, message, code):
    res = subprocess.run(_argv(command), cwd=folder, capture_output=True, text=True, timeout=300)
    assert res.returncode == code, (res.stdout[-2000:], res.stderr[-2000:])
    assert "Traceback" not in res.stderr
    pattern = _pattern(message)
    if code == 2:  # refused: exactly one error line, the message
        errors = [ln for ln in res.stderr.splitlines() if ln.startswith("uamtool: error: ")]
        assert len(errors) == 1 and pattern.fullmatch(errors[0].removeprefix("uamtool: error: ")), res.stderr
    else:
        assert pattern.search(res.stdout + res.stderr), (res.stdout[-2000:], res.stderr[-2000:])


@pytest.mark.slow
@pytest.mark.parametrize(("what", "command", "message", "code"), [r for r in ROWS if r[3] >= 128],
                         ids=[r[0] for r in ROWS if r[3] >= 128])
def test_each_interrupt_row_exits_with_its_code_and_message(folder, what, command, message, code):
    """The signal the row names is sent once the run reports simulated time (its first progress line)."""
    signum = signal.SIGINT if "SIGINT" in what else signal.SIGTERM
    assert 128 + signum == code
    proc = subprocess.Popen(_argv(command), cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "COLUMNS": "200"})
    try:
        assert proc.stderr is not None
        deadline = time.monotonic() + 240
        seen = []
        for line in proc.stderr:
            seen.append(line)
            if " t = " in line or time.monotonic() > deadline:
                break
        proc.send_signal(signum)
        _, rest = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    stderr = "".join(seen) + rest
    assert proc.returncode == code, stderr[-2000:]
    assert _pattern(message).search(stderr) and "Traceback" not in stderr, stderr[-2000:]
