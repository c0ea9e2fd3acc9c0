"""Batch benchmark (issue 8): jobs/minute for replays of the sample recording on 1 and 2 local workers and on a
``dask.distributed`` LocalCluster, and the scaling of 2 workers over 1.

Usage::

    .venv/bin/python benchmarks/bench_batch.py                     # 12 replays of datasets/grasp-stack4 per run
    .venv/bin/python benchmarks/bench_batch.py --jobs 4 --quick    # smoke run (1 repetition)
    .venv/bin/python benchmarks/bench_batch.py --out results.json

What it does: the same N replay jobs of one recording (each its own run directory in a fresh batch
folder) go through :func:`uamtool.batch.run_batch` three ways: a spawn process pool of 1 worker, one of
2 workers, and a ``LocalCluster(n_workers=2, threads_per_worker=1)`` on 127.0.0.1 started here (its
start-up is not counted; the local pools' start-up is). The wall time of the whole batch gives
jobs/minute; scaling = rate(2 workers) / rate(1 worker), 2.0 being perfect. Each configuration is run
``--repeat`` times (best kept), interleaved, and the load average is recorded next to each number
because the machine may be shared. "workers busy" is the job time over (wall time x workers): what is
not busy is pool start-up (spawn + imports, in the local pools) and waiting for the last jobs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")


def make_spec(log: Path, n: int):  # noqa: ANN201
    from uamtool.batch.spec import BatchSpec, Job
    from uamtool.replay.run import find_topic_map

    topics = find_topic_map(log)
    jobs = [Job(f"replay-{i:02d}", "replay", {"log": str(log), "topics": str(topics) if topics else None,
                                              "options": {}}, index=i) for i in range(n)]
    return BatchSpec("bench", jobs)


def run_once(spec, out: Path, **kw) -> dict:  # noqa: ANN001
    from uamtool.batch import run_batch

    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    res = run_batch(spec, out, force=True, **kw)
    wall = time.perf_counter() - t0
    ok = res.count("complete")
    if ok != len(spec.jobs):
        raise SystemExit(f"{len(spec.jobs) - ok} job(s) failed: {[r['reason'] for r in res.failed]}")
    job_wall = sorted(float(r["row"]["wall_s"]) for r in res.results.values())
    frames = int(res.table["n_steps"].sum())
    slots = kw.get("workers") or 2
    return {"wall_s": wall, "jobs_per_min": 60.0 * len(spec.jobs) / wall, "frames": frames,
            "frames_per_s": frames / wall, "job_wall_median_s": job_wall[len(job_wall) // 2],
            "busy_fraction": sum(job_wall) / (wall * slots),  # time the workers spent inside jobs
            "load_before": load0, "load_after": os.getloadavg()[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--log", type=Path, default=ROOT / "datasets" / "grasp-stack4" / "recording.mcap")
    ap.add_argument("--jobs", type=int, default=12, help="replay jobs per batch")
    ap.add_argument("--repeat", type=int, default=2, help="runs of each configuration (best kept)")
    ap.add_argument("--quick", action="store_true", help="one repetition")
    ap.add_argument("--out", type=Path, help="write the results as JSON here")
    args = ap.parse_args()
    if not args.log.is_file():
        raise SystemExit(f"{args.log}: no such recording (run datasets/regenerate.sh)")
    from distributed import LocalCluster

    spec = make_spec(args.log, args.jobs)
    repeat = 1 if args.quick else args.repeat
    results: dict[str, list[dict]] = {"local-1": [], "local-2": [], "dask-2": []}
    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp, \
            LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                         processes=True) as cluster:
        for r in range(repeat):
            for name, kw in (("local-1", {"workers": 1}), ("local-2", {"workers": 2}),
                             ("dask-2", {"scheduler": cluster.scheduler_address})):
                res = run_once(spec, Path(tmp) / f"{name}-{r}", **kw)
                results[name].append(res)
                print(f"{name:8s} run {r + 1}: {res['wall_s']:6.1f} s  {res['jobs_per_min']:6.2f} jobs/min  "
                      f"(job median {res['job_wall_median_s']:.2f} s, load {res['load_before']:.1f}"
                      f"->{res['load_after']:.1f})", flush=True)
    best = {k: min(v, key=lambda x: x["wall_s"]) for k, v in results.items()}
    scaling = best["local-2"]["jobs_per_min"] / best["local-1"]["jobs_per_min"]
    doc = {"log": str(args.log), "jobs": args.jobs, "repeat": repeat, "best": best, "all": results,
           "scaling_2_vs_1": scaling,
           "dask_vs_local_2": best["dask-2"]["jobs_per_min"] / best["local-2"]["jobs_per_min"],
           "cpus": os.cpu_count(), "python": platform.python_version(), "machine": platform.machine(),
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    print()
    print("| executor | wall s | jobs/min | frames/s | median job s | workers busy | load avg (1 min) before → "
          "after |")
    print("|---|---|---|---|---|---|---|")
    for name, label in (("local-1", "local pool, 1 worker"), ("local-2", "local pool, 2 workers"),
                        ("dask-2", "dask LocalCluster, 2 workers")):
        b = best[name]
        print(f"| {label} | {b['wall_s']:.1f} | {b['jobs_per_min']:.2f} | {b['frames_per_s']:.0f} | "
              f"{b['job_wall_median_s']:.2f} | {100 * b['busy_fraction']:.0f} % | {b['load_before']:.1f} → "
              f"{b['load_after']:.1f} |")
    print(f"\nscaling 2 workers vs 1: {scaling:.2f}x; dask / local (2 workers): {doc['dask_vs_local_2']:.2f}")
    if args.out:
        args.out.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
