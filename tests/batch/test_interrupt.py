"""Stopping a batch midway (Ctrl-C on the terminal's process group, or a CI runner's SIGTERM to the command)
keeps every finished run; the same command run again finishes only the missing jobs."""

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

from .helpers import write

pytestmark = pytest.mark.slow  # batches stopped midway and run again

N_JOBS = 6
SWEEP = f"""name = "stop"
[[simulate]]
name = "seeds"
scenario = "grasp"
vision = "ideal"
record = false
[simulate.set]
duration = 2.5
[simulate.sweep]
seed = "range({N_JOBS})"
"""


def _complete(out: Path) -> dict[str, str]:
    """Job id -> the ``end`` stamp of its complete manifest."""
    done = {}
    for m in (out / "jobs").glob("*/manifest.json"):
        try:
            doc = json.loads(m.read_text())
        except json.JSONDecodeError:  # never: manifests are written atomically
            raise AssertionError(f"{m} is not whole") from None
        if doc.get("status") == "complete":
            done[m.parent.name] = doc["end"]
    return done


def _cli(*args: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.Popen([sys.executable, "-m", "uamtool", "-q", "batch", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


REPLAYS = """
[[replay]]
name = "flights"
logs = ["{logs}/corrupt", "{logs}/flight-01"]
"""


@pytest.mark.parametrize("how", ["ctrl-c", "sigterm"])
def test_stopping_midway_keeps_finished_runs_and_a_rerun_finishes_only_the_missing_jobs(tmp_path, flights, how):
    batch = write(tmp_path / "stop.toml", SWEEP + REPLAYS.format(logs=flights / "logs"))
    n_jobs = N_JOBS + 2
    out = tmp_path / "out"
    proc = _cli(str(batch), "--out", str(out), "--workers", "1", start_new_session=True)
    deadline = time.monotonic() + 120
    while len(_complete(out)) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, f"the batch ended before it could be stopped: {proc.communicate()}"
    if how == "ctrl-c":
        os.killpg(proc.pid, signal.SIGINT)  # what the terminal sends: every process of the group
    else:
        proc.send_signal(signal.SIGTERM)  # what a CI runner sends: the command only
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == (130 if how == "ctrl-c" else 143), err
    assert "interrupted; the finished jobs are kept" in err
    finished = _complete(out)
    assert "flights-flight-01" in finished and 3 <= len(finished) < n_jobs - 1, finished
    summary = pd.read_parquet(out / "summary.parquet")
    status = dict(zip(summary["job"], summary["status"]))
    assert status.pop("flights-corrupt") == "failed"
    assert {j for j, s in status.items() if s == "complete"} == set(finished)
    assert all(s == "interrupted" for j, s in status.items() if j not in finished)
    assert json.loads((out / "manifest.json").read_text())["status"] == "failed"

    again = _cli(str(batch), "--out", str(out), "--workers", "1")
    stdout, err = again.communicate(timeout=300)
    assert again.returncode == 1 and "1 of 8 jobs failed" in err, (err, stdout)
    assert f"{n_jobs - 1} of {n_jobs} jobs complete ({len(finished)} skipped as already complete), 1 failed" in stdout
    assert "FAILED flights-corrupt: " in stdout and "cannot read log" in stdout
    summary = pd.read_parquet(out / "summary.parquet")
    ran = dict(zip(summary["job"], summary["this_run"]))
    assert {j for j, r in ran.items() if r == "skipped"} == set(finished)
    assert summary.set_index("job")["status"].to_dict() == {j: "failed" if j == "flights-corrupt" else "complete"
                                                              for j in ran}
    after = _complete(out)
    assert all(after[j] == end for j, end in finished.items()), "a finished run was redone"
    assert not list(out.rglob("*.part")), "no half-written file is left behind"


def test_a_worker_killed_midway_is_replaced_and_its_jobs_run_again(tmp_path):
    """The OOM killer or a crash in a native library takes a worker down: the pool breaks, the jobs it held
    run once more in a fresh pool, and the batch still completes."""
    import psutil

    batch = write(tmp_path / "stop.toml", SWEEP)
    out = tmp_path / "out"
    proc = _cli(str(batch), "--out", str(out), "--workers", "2")
    deadline = time.monotonic() + 120
    while not _complete(out) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    workers = [p for p in psutil.Process(proc.pid).children()
               if "spawn_main" in " ".join(p.cmdline()) and "resource_tracker" not in " ".join(p.cmdline())]
    assert len(workers) == 2 and proc.poll() is None, "two spawn workers are running jobs"
    workers[0].kill()
    stdout, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert f"{N_JOBS} of {N_JOBS} jobs complete" in stdout
    summary = pd.read_parquet(out / "summary.parquet")
    assert (summary["status"] == "complete").all() and len(summary) == N_JOBS
