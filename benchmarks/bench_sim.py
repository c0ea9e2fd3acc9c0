"""Simulator speed: real-time factor of the grasp scenario (rendered and ideal vision), physics steps/s.

Usage::

    .venv/bin/python benchmarks/bench_sim.py [--duration 20] [--repeats 3] [--stack 4]

Each configuration runs ``--repeats`` times (fresh Simulation each time, no recording); the
median and the spread (min-max) are printed as a markdown table for BENCHMARKS.md. Also times a
bare ``mj_step`` loop of the same model (the physics floor) for the ratio.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--stack", default="4")
    args = ap.parse_args()

    import mujoco

    from uamtool.sim.scenario import load_scenario
    from uamtool.sim.simulation import Simulation

    sc = load_scenario("grasp").with_overrides({"duration": args.duration})
    rows = []
    for vision in ("rendered", "ideal"):
        rtf, sps = [], []
        for rep in range(args.repeats):
            sim = Simulation(sc, stack=args.stack, vision=vision, seed=rep)
            s = sim.run()
            rtf.append(s.real_time_factor)
            sps.append(s.physics_steps / s.wall_s)
        rows.append((vision, rtf, sps))
    sim = Simulation(sc, stack=args.stack, vision="ideal", seed=0)
    m, d = sim.plant.m, sim.plant.d
    t0 = time.perf_counter()
    n = 20000
    for _ in range(n):
        mujoco.mj_step(m, d)
    bare = n / (time.perf_counter() - t0)
    print(f"grasp scenario, stack {args.stack}, {args.duration:.0f} s simulated, {args.repeats} repeats, "
          f"640x480 camera at 25 Hz, physics 1 kHz")
    print("| vision | real-time factor, median (min-max) | physics steps/s, median (min-max) |")
    print("|---|---|---|")
    for vision, rtf, sps in rows:
        print(f"| {vision} | {statistics.median(rtf):.1f}x ({min(rtf):.1f}-{max(rtf):.1f}) | "
              f"{statistics.median(sps):,.0f} ({min(sps):,.0f}-{max(sps):,.0f}) |")
    print(f"| bare mj_step loop (physics floor) | {bare / 1000:.1f}x | {bare:,.0f} |")


if __name__ == "__main__":
    main()
