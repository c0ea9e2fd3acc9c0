"""SIGINT and SIGTERM stop simulate and replay at the next frame, keeping everything up to there (uamtool.io.stop).

Each case starts the CLI, waits until it is writing, sends the signal and checks: exit 130/143, the folder
under its final name (nothing hidden left), status and reason in the manifest, a recording.mcap whose summary
and index were written (the mcap library and rosbags read it), and time series rows that end at the stop time.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from mcap_logs import looped_log

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]


def _start(args: list[str], out: Path, wait_s: float) -> subprocess.Popen[str]:
    """The CLI with ``args``, once it has written for ``wait_s`` seconds into its hidden folder."""
    proc = subprocess.Popen([sys.executable, "-m", "uamtool", "-q", *args, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(out.parent.glob(f".{out.name}.partial-*")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(wait_s)
    assert proc.poll() is None, f"ended before the signal: {proc.communicate()}"
    return proc


def _stopped(proc: subprocess.Popen[str], sig: int, out: Path, group: bool = False) -> dict:
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err and err.strip().startswith(f"uamtool: interrupted by {signal.Signals(sig).name} at ")
    assert out.is_dir() and not [p.name for p in out.parent.rglob("*") if p.name.startswith(".")]
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "interrupted" and list(m)[-1] == "status"
    expected = f"interrupted by {signal.Signals(sig).name} at "
    assert (expected in m["reason"]) if group else m["reason"].startswith(expected)
    return m


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_simulate_stops_at_the_next_frame_and_keeps_every_frame(tmp_path: Path, sig: int) -> None:
    out = tmp_path / "runs" / "sim"
    proc = _start(["simulate", "--scenario", "grasp", "--stack", "4", "--vision", "rendered", "--duration", "60"],
                  out, 2.0)
    m = _stopped(proc, sig, out)
    assert "at simulated time" in m["reason"] and m["t_last"] > 0
    ts = pd.read_parquet(out / "timeseries.parquet")
    assert len(ts) == m["rows"] > 0 and ts["t"].iloc[-1] == pytest.approx(m["t_last"])
    assert f"{m['t_last']:.3f} s" in m["reason"]
    with open(out / "recording.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0  # summary and index written
    with AnyReader([out / "recording.mcap"], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        images = [c for c in reader.connections if c.topic == "/uam/camera/image_raw"]
        stamps = [t for _, t, _ in reader.messages(connections=images)]
    assert len(stamps) == len(ts) and stamps[-1] == pytest.approx(m["t_last"] * 1e9, abs=1e3)
    assert (out / "topics.toml").is_file()


def test_replay_stops_at_the_next_frame_and_keeps_every_frame(tmp_path: Path) -> None:
    out = tmp_path / "runs" / "rep"
    log = tmp_path / "log"
    log.mkdir()
    (log / "topics.toml").write_text((REPO / "datasets" / "grasp-stack4" / "topics.toml").read_text())
    looped_log(REPO / "datasets" / "grasp-stack4" / "recording.mcap", log / "recording.mcap", 6)
    proc = _start(["replay", str(log)], out, 2.0)
    m = _stopped(proc, signal.SIGINT, out)
    assert "at log time" in m["reason"]
    ts = pd.read_parquet(out / "timeseries.parquet")
    assert len(ts) == m["rows"] > 0 and ts["t"].iloc[-1] == pytest.approx(m["t_last"])
    assert f"at log time {ts['log_time'].iloc[-1]:.3f} s" in m["reason"]


def test_stack_all_writes_its_top_level_manifest_with_each_stacks_status(tmp_path: Path) -> None:
    out = tmp_path / "runs" / "all"
    proc = _start(["simulate", "--stack", "all", "--vision", "rendered", "--duration", "60", "--workers", "1"], out, 2.0)
    m = _stopped(proc, signal.SIGTERM, out, group=True)
    assert m["reason"].startswith("stack-1: interrupted by SIGTERM at simulated time ") and \
        m["reason"].endswith("; not run: stack-2, stack-3, stack-4")
    runs = {r["path"]: r["status"] for r in json.loads((out / "manifest.json").read_text())["runs"]}
    assert runs == {"stack-1": "interrupted"}
    st = json.loads((out / "stack-1" / "manifest.json").read_text())
    assert st["status"] == "interrupted" and st["name"] == "stack-1"
