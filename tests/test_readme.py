"""The README's "Try it" section is a test: every command runs, in order, as typed, in a fresh working folder.

The commands are parsed from README.md itself, so the test fails when the README changes without it. They run
in a temporary working directory with relative paths (``datasets/`` is linked in). Allowed differences from
what a user types: ``--duration 1`` on each simulation (the flow, not the flight, is under test), and
``./dev.sh run ARGS`` runs as ``uamtool simulate ARGS`` (what dev.sh runs after cd-ing into the repository).
Inputs the README assumes (``GT.tum``, ``EST.tum``, ``imgs/``, ``sweep.toml``, ``thresholds.toml``) are small
generated files under exactly those names. Each command must exit 0 and leave the files the README promises.
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from uamtool.geometry import make_transform, rpy_to_matrix
from uamtool.io.trajectory import TUM_HEADER, tum_line
from uamtool.vision import PinholeCamera
from uamtool.vision.calibration import CalibrationPattern
from uamtool.vision.synthetic import render_planes

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
UAMTOOL = Path(sys.executable).parent / "uamtool"
#: Every simulation of the flow is shortened to this (s).
DURATION = "1"
#: What ``simulate`` promises in each run folder (README: "A simulate run folder holds ...").
RUN_FILES = ("manifest.json", "timeseries.parquet", "timing.parquet", "poses/estimate.tum", "poses/groundtruth.tum",
             "recording.mcap", "topics.toml")


def try_it_commands(readme: Path = REPO / "README.md") -> list[str]:
    """The commands of the README's "Try it" section (its first bash block), comments removed."""
    text = readme.read_text(encoding="utf-8")
    section = text.split("\n## Try it\n", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, re.S)
    assert block is not None, "the Try it section has no bash block"
    lines = [ln.split("  #", 1)[0].split(" # ", 1)[0].strip() for ln in block.group(1).splitlines()]
    return [ln for ln in lines if ln and not ln.startswith("#")]


def as_run(command: str) -> str:
    """The command line the test runs for a README line (see the module docstring)."""
    words = shlex.split(command)
    if words[:2] == ["./dev.sh", "run"]:
        words = [str(UAMTOOL), "simulate", *words[2:]]
    elif words[0] == ".venv/bin/uamtool":
        words = [str(UAMTOOL), *words[1:]]
    else:
        raise AssertionError(f"README command {command!r}: neither ./dev.sh run nor .venv/bin/uamtool")
    if words[1] == "simulate":
        words += ["--duration", DURATION]
    # quoted words keep their text; globs (runs/grasp-*/) stay for the shell, as typed
    return " ".join(w if re.fullmatch(r"[\w./*:=,+-]+", w) else shlex.quote(w) for w in words)


# -------------------------------------------------------------------------------------------- inputs
def _tum(path: Path, T_offset: np.ndarray | None, noise: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    lines = [TUM_HEADER]
    for i in range(60):
        t = 0.1 * i
        T = make_transform(rpy_to_matrix([0.1 * np.sin(t), 0.05 * t, 0.3 * t]),
                           [np.cos(t), np.sin(t), 0.2 * t])
        if T_offset is not None:
            T = T_offset @ T
            T[:3, 3] += rng.normal(0.0, noise, 3)
        R = T[:3, :3]
        w = np.sqrt(max(1e-12, 1.0 + np.trace(R))) / 2.0
        q = np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)])
        lines.append(tum_line(t, T[:3, 3], q))
    path.write_text("".join(lines))


def _chessboard_images(folder: Path) -> None:
    """Eight rendered views of a 9x6 (inner corners), 25 mm chessboard, as a user's imgs/ folder."""
    folder.mkdir()
    cam = PinholeCamera(np.array([[520.0, 0, 322.0], [0, 518.0, 241.0], [0, 0, 1]]), [-0.2, 0.05, 0, 0, 0], 640, 480)
    tex, w, h, T_bt = CalibrationPattern.parse("chessboard:9x6:0.025").texture()
    rng = np.random.default_rng(0)
    for i in range(8):
        R = rpy_to_matrix([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        t = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.06, 0.06), rng.uniform(0.45, 0.6)]) - R @ T_bt[:3, 3]
        img = render_planes(cam, [(tex, w, h, make_transform(R, t) @ T_bt)], background=110, noise_sigma=1.0, rng=rng)
        cv2.imwrite(str(folder / f"view-{i}.png"), img)


SWEEP = """name = "sweep"
[[simulate]]
name = "seeds"
scenario = "grasp"
stack = "4"
vision = "ideal"
record = false
[simulate.set]
duration = 1.0
[simulate.sweep]
seed = "range(2)"
"""

THRESHOLDS = """[simulate]
final_e_p_norm = { max = 100.0 }
"""


def _inputs(cwd: Path) -> None:
    (cwd / "datasets").symlink_to(REPO / "datasets", target_is_directory=True)
    _tum(cwd / "GT.tum", None, 0.0, 0)
    _tum(cwd / "EST.tum", make_transform(rpy_to_matrix([0.0, 0.0, 0.4]), [0.5, -0.2, 0.1]), 0.002, 1)
    _chessboard_images(cwd / "imgs")
    (cwd / "sweep.toml").write_text(SWEEP)
    (cwd / "thresholds.toml").write_text(THRESHOLDS)


# ------------------------------------------------------------------------------------ what each promises
def _run_folder(folder: Path, stacks: int | None) -> None:
    if stacks is None:
        for f in RUN_FILES:
            assert (folder / f).is_file(), f"{folder}: no {f}"
        assert json.loads((folder / "manifest.json").read_text())["status"] == "complete"
        return
    doc = json.loads((folder / "manifest.json").read_text())
    assert doc["status"] == "complete" and [r["path"] for r in doc["runs"]] == [f"stack-{i}" for i in
                                                                             range(1, stacks + 1)]
    for i in range(1, stacks + 1):
        _run_folder(folder / f"stack-{i}", None)


def _one(cwd: Path, pattern: str) -> Path:
    hits = sorted(cwd.glob(pattern))
    assert len(hits) == 1, (pattern, hits)
    return hits[0]


def _promised(cwd: Path, words: list[str], stdout: str) -> None:
    """The files (and output) the README promises for the command ``words``."""
    cmd = words[1]
    out = Path(words[words.index("--out") + 1]) if "--out" in words else None
    if cmd == "simulate":
        folder = cwd / out if out is not None else _one(cwd, "runs/grasp-*")
        _run_folder(folder, 4 if "--stack" not in words or words[words.index("--stack") + 1] == "all" else None)
        if "ideal" in words:  # an ideal-vision run records no images, and says so
            assert "[camera]" not in (folder / "stack-1" / "topics.toml").read_text()
    elif cmd == "replay":
        # named after the dataset folder unless --out names it
        folder = cwd / out if out is not None else _one(cwd, f"runs/replay-{Path(words[2]).name}-*")
        for f in ("manifest.json", "timeseries.parquet", "timing.parquet", "poses/estimate.tum"):
            assert (folder / f).is_file(), f
        assert "frames replayed" in stdout
    elif cmd == "info":
        assert "proposed topic map" in stdout and "problems: none" in stdout
    elif cmd == "report":
        assert out is not None and (cwd / out / "report.html").is_file()
    elif cmd == "model":
        assert out is None and "chain" in stdout and "joint6" in stdout
        urdf = cwd / words[words.index("--urdf-out") + 1]
        assert urdf.read_text().lstrip().startswith("<?xml") and "<robot" in urdf.read_text()
    elif cmd == "metrics":
        assert re.search(r"rmse\s+\d", stdout), stdout
    elif cmd == "calib":
        assert out is not None and "camera_matrix" in (cwd / out).read_text()
    elif cmd == "batch":
        for f in ("summary.parquet", "summary.md", "junit.xml", "manifest.json"):
            assert (cwd / "runs" / "sweep" / f).is_file(), f
    else:
        raise AssertionError(f"README command uamtool {cmd}: the test does not know what it promises; add it")


def test_the_try_it_section_is_parsed_from_the_readme() -> None:
    cmds = try_it_commands()
    assert cmds[0].startswith("./dev.sh run") and len(cmds) >= 8
    assert all(c.startswith((".venv/bin/uamtool ", "./dev.sh run")) for c in cmds)
    assert "--duration" in as_run(cmds[1]) and as_run(cmds[0]).split()[1] == "simulate"


def test_every_try_it_command_runs_as_typed_and_leaves_what_the_readme_promises(tmp_path: Path) -> None:
    _inputs(tmp_path)
    for command in try_it_commands():
        line = as_run(command)
        res = subprocess.run(line, shell=True, executable="/bin/bash", cwd=tmp_path, capture_output=True, text=True,
                             timeout=600)
        assert res.returncode == 0, f"{command}\n-> {line}\nexit {res.returncode}\n{res.stderr[-3000:]}"
        _promised(tmp_path, shlex.split(line), res.stdout)
    assert not [p.name for p in (tmp_path / "runs").rglob("*") if p.name.startswith(".")], "nothing hidden is left"
