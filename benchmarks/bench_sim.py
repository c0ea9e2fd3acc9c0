"""Simulator speed: the grasp scenario against a bare ``mj_step`` loop of the same model, same run.

Usage::

    .venv/bin/python benchmarks/bench_sim.py [--duration 20] [--repeats 3] [--stack 4] [--no-rendered] [--breakdown]

Each repeat runs, interleaved: the ideal-vision simulation, the rendered one (fresh Simulation
each, no recording) and the physics floor, a bare ``mujoco.mj_step(m, d)`` loop from Python over
the same simulated time on the same model (1 s chunks from the scenario's initial state at hover
thrust, controls frozen, so the vehicle stays airborne; the resets are not timed). Printed as a
markdown table for BENCHMARKS.md: median and spread (min-max) of the real-time factor and of the
wall time over the floor's, and the split of the wall time into the camera frames (image or
projected corners, the pipeline, the command) and the rest, the physics loop: MuJoCo with the
compiled flight loops in its control callback, plus the sensor samples. The targets: ideal vision
at most 1.5x the floor's wall time, rendered at least 2x real time on a quiet machine.

``--breakdown`` also runs the ideal-vision simulation ``--repeats`` more times with a timer around
each stage (the physics steps with the flight loops, the sensor plan and samples, the corner
projection, the pose estimator, the controller, the rest of the pipeline step, the rest of the
frame and of the loop) and prints the microseconds per camera-frame interval beside the bare
loop's; each timer adds well under a microsecond.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def _spread(xs: list[float], fmt: str = ".2f") -> str:
    return f"{statistics.median(xs):{fmt}} ({min(xs):{fmt}}-{max(xs):{fmt}})"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--stack", default="4")
    ap.add_argument("--no-rendered", action="store_true", help="skip the rendered runs")
    ap.add_argument("--breakdown", action="store_true", help="also time each stage of the ideal-vision run")
    args = ap.parse_args()

    import mujoco
    import numpy as np

    from uamtool.sim.scenario import load_scenario
    from uamtool.sim.simulation import Simulation

    sc = load_scenario("grasp").with_overrides({"duration": args.duration})
    visions = ["ideal"] + ([] if args.no_rendered else ["rendered"])
    runs: dict[str, list] = {v: [] for v in visions}
    bare_wall: list[float] = []
    bare_nstep_wall: list[float] = []
    warm = Simulation(sc, stack=args.stack, vision="ideal", seed=0).plant
    t0 = time.perf_counter()
    warm.advance(1, np.zeros(0, dtype=np.int64))  # the flight loops' first call: numba's cache (or compilation)
    first_call = time.perf_counter() - t0
    for rep in range(args.repeats):
        for vision in visions:
            runs[vision].append(Simulation(sc, stack=args.stack, vision=vision, seed=rep).run())
        sim = Simulation(sc, stack=args.stack, vision="ideal", seed=0)
        m, d = sim.plant.m, sim.plant.d
        n = round(runs["ideal"][-1].physics_steps)
        wall = wall_nstep = 0.0
        for chunk_start in range(0, n, 1000):
            k = min(1000, n - chunk_start)
            sim.plant.reset(sim.ic.state)
            t0 = time.perf_counter()
            for _ in range(k):
                mujoco.mj_step(m, d)
            wall += time.perf_counter() - t0
            sim.plant.reset(sim.ic.state)
            t0 = time.perf_counter()
            mujoco.mj_step(m, d, nstep=k)
            wall_nstep += time.perf_counter() - t0
        bare_wall.append(wall)
        bare_nstep_wall.append(wall_nstep)

    print(f"grasp scenario, stack {args.stack}, {args.duration:.0f} s simulated, {args.repeats} repeats, "
          f"640x480 camera at 25 Hz, physics 1 kHz; median (min-max)")
    print()
    print("| run | real-time factor | wall time / bare mj_step loop | per camera frame (ms) | "
          "physics loop per step incl. sensors (us) | physics loop / bare mj_step loop |")
    print("|---|---|---|---|---|---|")
    bare_us = [1e6 * w / s.physics_steps for w, s in zip(bare_wall, runs["ideal"], strict=True)]
    for vision in visions:
        ss = runs[vision]
        rtf = [s.real_time_factor for s in ss]
        ratio = [1e6 * s.wall_s / s.physics_steps / b for s, b in zip(ss, bare_us, strict=True)]  # same simulated time
        frame_ms = [1e3 * s.render_s / s.frames for s in ss]
        loop_us = [1e6 * (s.wall_s - s.render_s) / s.physics_steps for s in ss]
        loop_ratio = [u / b for u, b in zip(loop_us, bare_us, strict=True)]
        print(f"| {vision} vision | {_spread(rtf, '.1f')}x | {_spread(ratio)} | {_spread(frame_ms)} | "
              f"{_spread(loop_us, '.1f')} | {_spread(loop_ratio)} |")
    rtf = [s.t_end / w for s, w in zip(runs["ideal"], bare_wall, strict=True)]
    print(f"| bare mj_step loop from Python (the floor) | {_spread(rtf, '.1f')}x | 1 | | "
          f"{_spread(bare_us, '.1f')} | 1 |")
    rtf = [s.t_end / w for s, w in zip(runs["ideal"], bare_nstep_wall, strict=True)]
    us = [1e6 * w / s.physics_steps for w, s in zip(bare_nstep_wall, runs["ideal"], strict=True)]
    print(f"| bare mj_step(m, d, nstep=1000) (no Python per step) | {_spread(rtf, '.1f')}x | | | "
          f"{_spread(us, '.1f')} | |")
    print()
    print(f"first call of the flight loops in this process (numba cache load, or compilation): {first_call:.2f} s")
    if args.breakdown:
        intervals = statistics.median(s.frames + 1 for s in runs["ideal"])
        _breakdown(sc, args.stack, args.repeats, 1e6 * statistics.median(bare_wall) / intervals)


def _breakdown(sc, stack: str, repeats: int, bare_us: float) -> None:
    """The ideal-vision run's wall time per camera-frame interval, stage by stage (timers around each)."""
    import functools

    from uamtool import pipeline
    from uamtool.control import Controller
    from uamtool.sim import simulation
    from uamtool.sim.flight import PhysicsLoop
    from uamtool.vision import ObjectPoseEstimator

    spent: dict[str, float] = {}
    clock = time.perf_counter

    def timed(owner, name: str, key: str) -> None:
        f = getattr(owner, name)

        @functools.wraps(f)
        def g(*a, **k):
            t0 = clock()
            try:
                return f(*a, **k)
            finally:
                spent[key] = spent.get(key, 0.0) + clock() - t0

        setattr(owner, name, g)

    stages = [(PhysicsLoop, "run", "physics steps with the flight loops (PhysicsLoop.run)"),
              (simulation.Simulation, "_plan", "sensor plan"),
              (simulation.Simulation, "_sample_sensors", "sensor samples"),
              (simulation.Simulation, "_frame", "frame"), (simulation, "project_marker_corners", "corner projection"),
              (pipeline.Pipeline, "step", "pipeline step"),
              (ObjectPoseEstimator, "estimate_from_detections", "pose estimator"),
              (Controller, "step", "controller")]
    originals = [(o, n, getattr(o, n)) for o, n, _ in stages]
    for o, n, key in stages:
        timed(o, n, key)
    try:
        walls, intervals = 0.0, 0
        for rep in range(repeats):
            res = simulation.Simulation(sc, stack=stack, vision="ideal", seed=rep).run()
            walls += res.wall_s
            intervals += res.frames + 1
    finally:
        for o, n, f in originals:
            setattr(o, n, f)
    us = {k: 1e6 * v / intervals for k, v in spent.items()}
    rows = [("physics steps with the flight loops (PhysicsLoop.run)", us.get(stages[0][2], 0.0)),
            ("sensor plan", us.get("sensor plan", 0.0)), ("sensor samples", us.get("sensor samples", 0.0)),
            ("corner projection", us.get("corner projection", 0.0)),
            ("pose estimator", us.get("pose estimator", 0.0)), ("controller", us.get("controller", 0.0)),
            ("rest of the pipeline step", us["pipeline step"] - us["pose estimator"] - us["controller"]),
            ("rest of the frame (sensor readings, true camera pose, records)",
             us["frame"] - us["pipeline step"] - us["corner projection"])]
    total = 1e6 * walls / intervals
    rows.append(("rest of the loop (truth of the snapshot, command, clock)", total - sum(v for _, v in rows)))
    print()
    print(f"ideal vision, per camera-frame interval (us; {repeats} runs with timers, {intervals // repeats} "
          f"intervals each):")
    print()
    print("| stage | us per interval |")
    print("|---|---|")
    for name, v in rows:
        print(f"| {name} | {v:.1f} |")
    print(f"| total | {total:.1f} |")
    print(f"| bare mj_step loop, same steps (the floor) | {bare_us:.1f} |")


if __name__ == "__main__":
    main()
