"""``simulate --stack all --workers N`` flies the stacks at once and writes what one after the other writes (issue 15).

The oracle is four single-stack runs with the same seed: each ``stack-N/`` of a parallel run (the
main process flies some stacks, a spawned one the others, each rendering on its share of the cores)
has the same time series, poses, recording (every MCAP message and image, byte for byte) and topic
map, and a manifest equal apart from the wall-clock times and the group's stack list. A signal
stops every running stack at its next frame; a failure lets the running stacks finish; the stacks
not started are not run, and the top-level manifest says so. A killed main process leaves no stack
process behind. The command line flies the stacks at once by default.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

import uamtool.sim.run
from uamtool.cli.app import app
from uamtool.sim.run import render_threads, simulate
from uamtool.sim.scenario import load_scenario

from procs import alive, children

pytestmark = pytest.mark.slow

#: Manifest entries that hold wall-clock times, the command line, or which stacks the command ran.
CLOCK_KEYS = {"start", "end", "command", "name"}
SUMMARY_CLOCK = {"wall_s", "real_time_factor"}


def _messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.publish_time, bytes(m.data)) for _, c, m in make_reader(f).iter_messages()]


def _manifest(run: Path) -> dict:
    m = {k: v for k, v in json.loads((run / "manifest.json").read_text()).items() if k not in CLOCK_KEYS}
    m["summary"] = {k: v for k, v in m["summary"].items() if k not in SUMMARY_CLOCK}
    m["config"] = {k: v for k, v in m["config"].items() if k != "stacks"}
    return m


def assert_same_stack(a: Path, b: Path) -> None:
    """Two stack folders hold the same run apart from wall-clock times."""
    assert sorted(p.relative_to(a) for p in a.rglob("*")) == sorted(p.relative_to(b) for p in b.rglob("*"))
    pd.testing.assert_frame_equal(pd.read_parquet(a / "timeseries.parquet"), pd.read_parquet(b / "timeseries.parquet"),
                                  check_exact=True)
    ta, tb = pd.read_parquet(a / "timing.parquet"), pd.read_parquet(b / "timing.parquet")
    assert list(ta.columns) == list(tb.columns) and ta["t"].tolist() == tb["t"].tolist()
    for name in ("topics.toml", "poses/estimate.tum", "poses/groundtruth.tum"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert _messages(a / "recording.mcap") == _messages(b / "recording.mcap")
    assert _manifest(a) == _manifest(b)


def test_stack_all_with_two_workers_equals_four_single_stack_runs(tmp_path: Path) -> None:
    sc = load_scenario("grasp").with_overrides({"duration": 2.0})
    results = simulate(sc, list(sc.stacks), tmp_path / "all", vision="rendered", seed=3, workers=2)
    assert [p.name for p, _ in results] == [f"stack-{s}" for s in sc.stacks]
    top = json.loads((tmp_path / "all" / "manifest.json").read_text())
    assert top["status"] == "complete" and [r["path"] for r in top["runs"]] == [f"stack-{s}" for s in sc.stacks]
    for label, (run_dir, summary) in zip(sc.stacks, results):
        [(single, single_summary)] = simulate(sc, [label], tmp_path / f"single-{label}", vision="rendered", seed=3)
        assert_same_stack(run_dir, single)
        assert (summary.frames, summary.t_end, summary.done) == (single_summary.frames, single_summary.t_end,
                                                                 single_summary.done) and summary.frames > 40
    # Whether two stacks overlap in time depends on how long the spawned process takes to start against the
    # main process's first stack (under the suite's load it may not overlap at all); that the stacks do run in
    # spawned processes is what the kill test below checks, on the processes themselves.


def test_a_signal_stops_every_running_stack_and_the_rest_are_not_run(tmp_path: Path) -> None:
    out = tmp_path / "runs" / "all"
    proc = subprocess.Popen([sys.executable, "-m", "uamtool", "-q", "simulate", "--stack", "all", "--vision",
                             "rendered", "--duration", "60", "--workers", "2", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    hidden = None
    while proc.poll() is None and time.monotonic() < deadline:  # both stacks writing
        hidden = next(iter(out.parent.glob(f".{out.name}.partial-*")), None)
        if hidden is not None and all((hidden / f"stack-{s}").is_dir() for s in "12"):
            break
        time.sleep(0.05)
    time.sleep(2.0)
    assert proc.poll() is None and hidden is not None
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 143, err
    assert err.strip().startswith("uamtool: interrupted by SIGTERM at simulated time ")
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "interrupted" and m["reason"].endswith("; not run: stack-3, stack-4")
    assert {r["path"]: r["status"] for r in m["runs"]} == {"stack-1": "interrupted", "stack-2": "interrupted"}
    for s in "12":
        st = json.loads((out / f"stack-{s}" / "manifest.json").read_text())
        assert st["status"] == "interrupted" and f"(stack {s})" in st["reason"]
        ts = pd.read_parquet(out / f"stack-{s}" / "timeseries.parquet")
        assert len(ts) == st["rows"] > 0 and ts["t"].iloc[-1] == pytest.approx(st["t_last"])


def test_a_failing_stack_lets_the_running_ones_finish_and_the_rest_are_not_run(tmp_path: Path) -> None:
    sc = load_scenario("grasp").with_overrides({"duration": 8.0})
    seen: set[str] = set()

    def progress(label: str, t: float, _total: float) -> None:  # stack 1 (this process) fails once 2 is flying
        seen.add(label)
        if label == "1":
            if "2" in seen:
                raise RuntimeError("stack 1 breaks")
            time.sleep(0.05)  # while the spawned process starts

    with pytest.raises(RuntimeError, match="stack 1 breaks"):
        simulate(sc, list(sc.stacks), tmp_path / "all", vision="rendered", seed=3, workers=2, progress=progress)
    m = json.loads((tmp_path / "all" / "manifest.json").read_text())
    assert m["status"] == "failed" and m["reason"].endswith("; not run: stack-3, stack-4")
    assert {r["path"]: r["status"] for r in m["runs"]} == {"stack-1": "failed", "stack-2": "complete"}
    st = json.loads((tmp_path / "all" / "stack-2" / "manifest.json").read_text())
    assert st["summary"]["t_end"] == pytest.approx(8.0, abs=0.05)  # flown to the end


def test_the_command_line_flies_the_stacks_at_once_by_default(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    asked: list[int | None] = []

    def fake(sc, stacks, out, **kw):  # noqa: ANN001, ANN202
        asked.append(kw["workers"])
        return []

    monkeypatch.setattr(uamtool.sim.run, "simulate", fake)
    for extra in ([], ["--workers", "1"], ["-j", "3"]):
        res = CliRunner().invoke(app, ["-q", "simulate", "--stack", "all", "--out", str(tmp_path / "o"), *extra])
        assert res.exit_code == 0, res.output
    assert asked == [None, 1, 3]  # None: the usable cores (simulate's docstring)


@pytest.mark.parametrize(("cores", "processes", "threads"), [(2, 2, 0), (2, 4, 0), (3, 2, 0), (4, 2, 2), (16, 4, 4),
                                                             (16, 3, 5), (1, 1, 0)])
def test_each_process_renders_on_its_share_of_the_cores(monkeypatch: pytest.MonkeyPatch, cores: int, processes: int,
                                                        threads: int) -> None:
    monkeypatch.setattr(uamtool.sim.run, "default_workers", lambda: cores)
    assert render_threads(processes) == threads


def _environ(pid: int) -> dict[str, str]:
    raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(kv.decode().split("=", 1) for kv in raw if b"=" in kv)


@pytest.mark.parametrize("user", [None, "1"])
def test_killing_the_main_process_leaves_no_stack_process(tmp_path: Path, user: str | None) -> None:
    env = {k: v for k, v in os.environ.items() if k != "LP_NUM_THREADS"} | ({"LP_NUM_THREADS": user} if user else {})
    proc = subprocess.Popen([sys.executable, "-m", "uamtool", "-q", "simulate", "--stack", "all", "--vision",
                             "rendered", "--duration", "60", "--workers", "3", "--out", str(tmp_path / "all")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.monotonic() + 120
    kids: set[int] = set()
    while len(kids) < 2 and proc.poll() is None and time.monotonic() < deadline:
        kids = children(proc.pid, spawned_only=True)
        time.sleep(0.05)
    time.sleep(3.0)  # flying
    assert len(kids) == 2 and proc.poll() is None  # --workers 3: this process and two spawned ones
    # llvmpipe's threads: the share of the cores of each of the 3 processes, or what the user set
    assert {_environ(p).get("LP_NUM_THREADS") for p in kids} == {user or str(render_threads(3))}
    proc.kill()
    proc.wait(timeout=60)
    deadline = time.monotonic() + 15
    while any(alive(p) for p in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in kids if alive(p)]
