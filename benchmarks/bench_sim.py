"""Simulator speed: real-time factor of the grasp scenario (rendered and ideal vision), physics steps/s.

Usage::

    .venv/bin/python benchmarks/bench_sim.py [--duration 20] [--repeats 3] [--stack 4]

Each configuration runs ``--repeats`` times (fresh Simulation each time, no recording); the
median and the spread (min-max) are printed as a markdown table for BENCHMARKS.md, with the
wall time per camera frame (image or projected corners, the pipeline, the command) and per
physics step between frames (plant and sensors). Ideal vision also runs with the Python
reference plant (``Plant.native = False``) for the ratio, and a bare ``mj_step`` loop of the
same model is the physics floor.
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
    configs = [("rendered", True), ("ideal", True), ("ideal", False)]
    for vision, compiled in configs:
        rtf, sps, frame_ms, step_us = [], [], [], []
        for rep in range(args.repeats):
            sim = Simulation(sc, stack=args.stack, vision=vision, seed=rep)
            sim.plant.native = compiled
            s = sim.run()
            rtf.append(s.real_time_factor)
            sps.append(s.physics_steps / s.wall_s)
            frame_ms.append(1e3 * s.render_s / s.frames)  # the whole frame: image or corners, pipeline, command
            step_us.append(1e6 * (s.wall_s - s.render_s) / s.physics_steps)  # physics + sensors, per step
        label = vision if compiled else f"{vision}, Python plant (UAMTOOL_NATIVE=0 reference)"
        if not sim.plant.native and compiled:
            label += " (extension not built: Python plant)"
        rows.append((label, rtf, sps, frame_ms, step_us))
    sim = Simulation(sc, stack=args.stack, vision="ideal", seed=0)
    m, d = sim.plant.m, sim.plant.d
    n = 1000  # 1 s at hover thrust, controls frozen: still airborne, no contacts
    rates = []
    for _ in range(5):
        sim.plant.reset(sim.ic.state)
        t0 = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(m, d)
        rates.append(n / (time.perf_counter() - t0))
    bare = statistics.median(rates)
    print(f"grasp scenario, stack {args.stack}, {args.duration:.0f} s simulated, {args.repeats} repeats, "
          f"640x480 camera at 25 Hz, physics 1 kHz")
    print("| vision | real-time factor, median (min-max) | physics steps/s, median (min-max) | "
          "per camera frame (ms) | per physics step incl. sensors (us) |")
    print("|---|---|---|---|---|")
    for label, rtf, sps, frame_ms, step_us in rows:
        print(f"| {label} | {statistics.median(rtf):.1f}x ({min(rtf):.1f}-{max(rtf):.1f}) | "
              f"{statistics.median(sps):,.0f} ({min(sps):,.0f}-{max(sps):,.0f}) | {statistics.median(frame_ms):.2f} | "
              f"{statistics.median(step_us):.1f} |")
    print(f"| bare mj_step from Python, no control (physics floor) | {bare / 1000:.1f}x | {bare:,.0f} | | "
          f"{1e6 / bare:.1f} |")


if __name__ == "__main__":
    main()
