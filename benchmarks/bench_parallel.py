"""Parallel replay, parallel stacks and the two batch executors (issue 15), each compared in the same run.

Usage::

    .venv/bin/python benchmarks/bench_parallel.py                      # everything, ~5 minutes on 2 cores
    .venv/bin/python benchmarks/bench_parallel.py --quick              # 1-minute log, 3 s stacks, 2 batch jobs
    .venv/bin/python benchmarks/bench_parallel.py --out results.json

1. Replay: ``uamtool.replay.run.replay`` of a 5-minute log with ``workers=1`` and ``workers=2``,
   interleaved, ``--repeats`` times each, each in a fresh child process (worker start-up
   included); camera frames/s, median and spread, and the ratio of the medians. The shipped
   datasets are 26 s and 13 s long, so the 5-minute log is built here as ``bench_replay.py``
   builds its own: the grasp recording's messages looped, times shifted (7,495 frames).
2. Serial fraction: the CPU time of the main process over the CPU time of the main process and
   its workers (``getrusage``), in the 2-worker runs: what does not shrink with more workers. The
   workers read, associate, decode and measure a range of the log each; the main process does the
   stateful part in log order (tracking, the controller, the tables), takes the workers' results
   and, while the workers start, reads and measures the first range itself. Also from the
   single-process profile (``timing.parquet``): 1 - (detection + pose) / wall per frame (what was
   serial when the main process read the log). The Amdahl projection 1 / (s + (1 - s) / n) for
   n = 8 and 16 is a projection, not a measurement (this machine has 2 cores).
3. Peak memory: the main process's peak RSS and the largest worker's (``RUSAGE_CHILDREN``,
   workers and multiprocessing's resource tracker) in the 2-worker runs of the 5-minute log.
4. ``simulate --stack all`` (grasp, rendered vision, ``--duration`` s per stack) with 1 and 2
   workers, wall time of the whole command, each in a fresh child process.
5. Batch: the same replay jobs on the local process pool with N workers and on a ``dask.distributed``
   ``LocalCluster(n_workers=N, threads_per_worker=1)`` (its start-up not counted), via
   ``bench_batch.run_once``; the ratio of the wall times.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "egl")

REPLAY_CHILD = """
import json, resource, sys, time
from uamtool.replay.run import replay
if __name__ == "__main__":
    log, out, topics, workers = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
    t0 = time.perf_counter()
    r = replay(log, out, topic_map=topics, workers=workers)
    wall = time.perf_counter() - t0
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    print(json.dumps({"frames": r.frames, "wall_s": wall, "in_workers": r.frames_in_workers,
                      "main_cpu_s": me.ru_utime + me.ru_stime, "workers_cpu_s": kids.ru_utime + kids.ru_stime,
                      "main_rss_mib": me.ru_maxrss / 1024, "worker_rss_mib": kids.ru_maxrss / 1024}))
"""

SIM_CHILD = """
import json, sys, time
from uamtool.sim.run import simulate
from uamtool.sim.scenario import load_scenario
if __name__ == "__main__":
    out, duration, workers = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    sc = load_scenario("grasp").with_overrides({"duration": duration})
    t0 = time.perf_counter()
    res = simulate(sc, list(sc.stacks), out, vision="rendered", seed=0, workers=workers)
    print(json.dumps({"wall_s": time.perf_counter() - t0, "frames": sum(s.frames for _, s in res)}))
"""


def child(code: str, *args: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(out.stderr)
    return json.loads(out.stdout.strip().splitlines()[-1])


def spread(xs: list[float], fmt: str = ".0f") -> str:
    return f"{statistics.median(xs):{fmt}} ({min(xs):{fmt}}-{max(xs):{fmt}})"


def amdahl(s: float, n: int) -> float:
    return 1.0 / (s + (1.0 - s) / n)


def bench_replay(log: Path, topics: Path, tmp: Path, repeats: int) -> dict:
    import pandas as pd

    runs: dict[int, list[dict]] = {1: [], 2: []}
    for r in range(repeats):
        for w in (1, 2):
            res = child(REPLAY_CHILD, str(log), str(tmp / f"replay-w{w}-{r}"), str(topics), str(w))
            res["fps"] = res["frames"] / res["wall_s"]
            res["load"] = os.getloadavg()[0]
            runs[w].append(res)
            print(f"replay workers={w} run {r + 1}: {res['frames']} frames, {res['wall_s']:.1f} s, "
                  f"{res['fps']:.0f} frames/s, load {res['load']:.2f}", flush=True)
    fps1, fps2 = ([x["fps"] for x in runs[w]] for w in (1, 2))
    # serial fraction from the 2-worker runs' CPU split, and from the 1-worker profile
    s_cpu = [x["main_cpu_s"] / (x["main_cpu_s"] + x["workers_cpu_s"]) for x in runs[2]]
    prof = []
    for r in range(repeats):
        t = pd.read_parquet(tmp / f"replay-w1-{r}" / "timing.parquet")
        wall_per_frame = runs[1][r]["wall_s"] / runs[1][r]["frames"]
        prof.append(1.0 - float((t["detect"] + t["pose"]).mean()) / wall_per_frame)
    return {"fps_1": fps1, "fps_2": fps2, "ratio": statistics.median(fps2) / statistics.median(fps1),
            "serial_cpu": s_cpu, "serial_profile": prof, "runs": runs,
            "main_rss_mib": max(x["main_rss_mib"] for x in runs[2]),
            "worker_rss_mib": max(x["worker_rss_mib"] for x in runs[2]),
            "main_rss_1_mib": max(x["main_rss_mib"] for x in runs[1])}


def bench_simulate(tmp: Path, duration: float, repeats: int) -> dict:
    runs: dict[int, list[float]] = {1: [], 2: []}
    for r in range(repeats):
        for w in (1, 2):
            res = child(SIM_CHILD, str(tmp / f"sim-w{w}-{r}"), str(duration), str(w))
            runs[w].append(res["wall_s"])
            print(f"simulate --stack all workers={w} run {r + 1}: {res['wall_s']:.1f} s ({res['frames']} frames), "
                  f"load {os.getloadavg()[0]:.2f}", flush=True)
    return {"wall_1": runs[1], "wall_2": runs[2], "ratio": statistics.median(runs[1]) / statistics.median(runs[2])}


def bench_batch_executors(log: Path, tmp: Path, jobs: int, workers: int) -> dict:
    from bench_batch import make_spec, run_once
    from distributed import LocalCluster

    spec = make_spec(log, jobs)
    out: dict[str, dict] = {}
    with LocalCluster(n_workers=workers, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                      processes=True) as cluster:
        for name, kw in (("local", {"workers": workers}), ("dask", {"scheduler": cluster.scheduler_address})):
            out[name] = run_once(spec, tmp / f"batch-{name}", **kw)
            print(f"batch {name} ({workers} workers, {jobs} jobs): {out[name]['wall_s']:.1f} s, "
                  f"load {out[name]['load_before']:.2f} -> {out[name]['load_after']:.2f}", flush=True)
    out["ratio_dask_over_local_wall"] = out["dask"]["wall_s"] / out["local"]["wall_s"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--log", type=Path, default=ROOT / "datasets" / "grasp-stack4" / "recording.mcap")
    ap.add_argument("--minutes", type=float, default=5.0, help="length of the looped replay log")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per stack")
    ap.add_argument("--jobs", type=int, default=4, help="batch jobs")
    ap.add_argument("--quick", action="store_true", help="1-minute log, 3 s stacks, 2 batch jobs, 1 repeat")
    ap.add_argument("--skip", nargs="*", default=[], choices=["replay", "simulate", "batch"])
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    if args.quick:
        args.minutes, args.duration, args.jobs, args.repeats = 1.0, 3.0, 2, 1
    from bench_replay import loop_log

    topics = args.log.parent / "topics.toml"
    doc: dict = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "cpus": len(os.sched_getaffinity(0)),
                 "python": platform.python_version(), "machine": platform.machine(), "load_start": os.getloadavg()}
    with tempfile.TemporaryDirectory(prefix="bench-parallel-") as tmp_s:
        tmp = Path(tmp_s)
        if "replay" not in args.skip:
            log = tmp / "loop.mcap"
            loop_log(args.log, log, 60.0 * args.minutes)
            doc["replay"] = rep = bench_replay(log, topics, tmp, args.repeats)
        if "simulate" not in args.skip:
            doc["simulate"] = bench_simulate(tmp, args.duration, args.repeats)
        if "batch" not in args.skip:
            doc["batch"] = bench_batch_executors(args.log, tmp, args.jobs, 2)
    doc["load_end"] = os.getloadavg()
    print(f"\n{doc['date']}, {doc['cpus']} usable cores, load average (1/5/15 min) at start "
          f"{'/'.join(f'{x:.2f}' for x in doc['load_start'])}, at end {'/'.join(f'{x:.2f}' for x in doc['load_end'])}")
    if "replay" in doc:
        n = rep["runs"][1][0]["frames"]
        print(f"\nreplay of a {args.minutes:g}-minute log ({n} frames 640x480), {args.repeats} runs each, interleaved")
        print("| workers | camera frames/s, median (min-max) |")
        print("|---|---|")
        print(f"| 1 (one process) | {spread(rep['fps_1'])} |")
        print(f"| 2 | {spread(rep['fps_2'])} |")
        print(f"ratio 2 / 1 workers: {rep['ratio']:.2f}x")
        s = statistics.median(rep["serial_cpu"])
        print(f"serial fraction, main-process CPU / all CPU in the 2-worker runs: {spread(rep['serial_cpu'], '.3f')}; "
              f"from the 1-process profile (1 - (detect + pose) / wall per frame): "
              f"{spread(rep['serial_profile'], '.3f')}")
        print(f"Amdahl projection from s = {s:.3f}: {amdahl(s, 8):.2f}x at 8 cores, {amdahl(s, 16):.2f}x at 16 cores "
              f"(bound 1/s = {1 / s:.2f}x)")
        cpu = {w: [(x["main_cpu_s"] / x["frames"] * 1e3, x["workers_cpu_s"] / x["frames"] * 1e3,
                    x["wall_s"] / x["frames"] * 1e3) for x in rep["runs"][w]] for w in (1, 2)}
        print("CPU per frame (ms, median): one process {:.2f} at {:.2f} of wall; 2 workers: main process {:.2f}, "
              "workers {:.2f} together, at {:.2f} of wall".format(
                  statistics.median(c[0] for c in cpu[1]), statistics.median(c[2] for c in cpu[1]),
                  statistics.median(c[0] for c in cpu[2]), statistics.median(c[1] for c in cpu[2]),
                  statistics.median(c[2] for c in cpu[2])))
        print(f"peak RSS: main process {rep['main_rss_mib']:.0f} MiB with 2 workers ({rep['main_rss_1_mib']:.0f} MiB "
              f"with one process), largest worker {rep['worker_rss_mib']:.0f} MiB")
    if "simulate" in doc:
        sim = doc["simulate"]
        print(f"\nsimulate --stack all (grasp, rendered, {args.duration:g} s per stack), {args.repeats} runs each")
        print("| workers | wall s, median (min-max) |")
        print("|---|---|")
        print(f"| 1 | {spread(sim['wall_1'], '.1f')} |")
        print(f"| 2 | {spread(sim['wall_2'], '.1f')} |")
        print(f"ratio 1 / 2 workers (wall): {sim['ratio']:.2f}x")
    if "batch" in doc:
        b = doc["batch"]
        print(f"\nbatch of {args.jobs} replay jobs, 2 workers: local pool {b['local']['wall_s']:.1f} s, "
              f"dask LocalCluster {b['dask']['wall_s']:.1f} s, dask / local wall {b['ratio_dask_over_local_wall']:.2f}")
    if args.out:
        args.out.write_text(json.dumps(doc, indent=2, default=str) + "\n")


if __name__ == "__main__":
    main()
