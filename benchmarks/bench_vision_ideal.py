"""Ideal-vision cost per camera frame: corner projection, pose from corners, pipeline bookkeeping.

Usage::

    .venv/bin/python benchmarks/bench_vision_ideal.py                # fast path and the reference, 15 passes
    .venv/bin/python benchmarks/bench_vision_ideal.py --passes 31 --json out.json

What it does: runs the grasp scenario (stack 4, ``--duration`` s, ``vision="ideal"``, seed 0) once
and records, at every camera frame, the true ``T_cam_obj`` that the simulator projects and the
:class:`~uamtool.pipeline.FrameInputs` it hands the pipeline (two 12 cm markers, 0.3 px noise).
Then it replays those frames ``--passes`` times through

- ``project``: :func:`uamtool.vision.synthetic.project_marker_corners` (noise from a seeded generator),
- ``estimate``: ``ObjectPoseEstimator.estimate_from_detections`` on the recorded detections,
- ``step``: ``Pipeline.step`` with a controller that does nothing (the estimate plus the
  pipeline's own bookkeeping, the controller excluded),

and, with the same inputs, the implementations they replaced (``uamtool.vision._reference``),
whose results it compares with the fast path's. Per stage it prints the mean time per frame,
median and spread (min-max) over the passes, and the median and p99 of single frames. The
machine is shared: the spread shows how much other processes moved the numbers.

``--rtf N`` also runs the whole simulation (grasp, stack 4, ideal vision, ``--duration`` s) N
times with each implementation, each run in a fresh process, and prints the real-time factors.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")


class _NoController:
    """Stands in for the controller: ``Pipeline.step`` minus the control law."""

    def step(self, *args: Any) -> None:
        return None


def _record(duration: float) -> tuple[Any, list[Any], list[Any]]:
    """Run the grasp scenario once; the simulator, the projected poses and the pipeline inputs."""
    from uamtool.sim.scenario import load_scenario
    from uamtool.sim.simulation import Simulation
    from uamtool.vision import synthetic

    sim = Simulation(load_scenario("grasp").with_overrides({"duration": duration}), stack="4", vision="ideal", seed=0)
    poses: list[Any] = []
    inputs: list[Any] = []
    project = synthetic.project_marker_corners
    step = sim.pipeline.step

    def project_and_record(camera: Any, model: Any, T_cam_obj: Any, **kw: Any) -> Any:
        poses.append(np.array(T_cam_obj, dtype=float))
        return project(camera, model, T_cam_obj, **kw)

    def step_and_record(frame: Any) -> Any:
        if frame.detections is not None and len(frame.detections):
            inputs.append((frame, poses[-1]))  # the pose its corners were projected from
        return step(frame)

    synthetic.project_marker_corners = project_and_record  # type: ignore[assignment]
    sim.pipeline.step = step_and_record  # type: ignore[method-assign]
    try:
        sim.run()
    finally:
        synthetic.project_marker_corners = project  # type: ignore[assignment]
    return sim, poses, inputs


def _pose_error(T_true: Any, T_est: Any) -> tuple[float, float]:
    from uamtool.geometry import rotation_angle

    return (1e3 * float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])),
            float(np.degrees(rotation_angle(T_true[:3, :3].T @ T_est[:3, :3]))))


def _time(fn: Any, items: list[Any], passes: int) -> dict[str, float]:
    """Per-frame seconds: mean over a pass (median, min, max over passes), single-frame median and p99."""
    means, singles = [], []
    clock = time.perf_counter
    for _ in range(passes):
        ts = []
        for x in items:
            t0 = clock()
            fn(x)
            ts.append(clock() - t0)
        means.append(sum(ts) / len(ts))
        singles += ts
    return {"median": statistics.median(means), "min": min(means), "max": max(means),
            "frame_p50": float(np.percentile(singles, 50)), "frame_p99": float(np.percentile(singles, 99))}


def _rtf_child(duration: float, reference: bool) -> None:
    """One simulation run (the ``--rtf`` child): print its real-time factor."""
    from uamtool.sim.scenario import load_scenario
    from uamtool.sim.simulation import Simulation
    from uamtool.vision import synthetic
    from uamtool.vision._reference import estimate_object_pose_reference, project_marker_corners_reference

    sim = Simulation(load_scenario("grasp").with_overrides({"duration": duration}), stack="4", vision="ideal", seed=0)
    if reference:
        synthetic.project_marker_corners = project_marker_corners_reference  # type: ignore[assignment]
        e = sim.estimator
        e.estimate_from_detections = (  # type: ignore[method-assign]
            lambda d: estimate_object_pose_reference(e.model, e.camera, d, e.config))
    print(sim.run().real_time_factor)


def _rtf(duration: float, runs: int) -> dict[str, list[float]]:
    import subprocess

    out: dict[str, list[float]] = {"fast": [], "reference": []}
    for _ in range(runs):
        for name, values in out.items():  # alternate, so that load affects both alike
            cmd = [sys.executable, __file__, "--duration", str(duration), "--rtf-child", name]
            res = subprocess.run(cmd, capture_output=True, text=True, check=True)
            values.append(float(res.stdout.strip().splitlines()[-1]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds recorded (25 frames/s)")
    ap.add_argument("--passes", type=int, default=15)
    ap.add_argument("--rtf", type=int, default=0, metavar="N", help="also N whole simulations per implementation")
    ap.add_argument("--rtf-child", choices=["fast", "reference"], help=argparse.SUPPRESS)
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = ap.parse_args()
    if args.rtf_child:
        _rtf_child(args.duration, args.rtf_child == "reference")
        return

    import cv2

    from uamtool.pipeline import Pipeline
    from uamtool.vision import ObjectPoseEstimator
    from uamtool.vision._reference import estimate_object_pose_reference, project_marker_corners_reference
    from uamtool.vision.synthetic import project_marker_corners

    sim, poses, recorded = _record(args.duration)
    frames = [f for f, _ in recorded]
    cam, model = sim.camera, sim.object_model
    noise = sim.scenario.sensors.pixel_noise
    est = ObjectPoseEstimator(cam, model)
    dets = [f.detections for f in frames]

    # Same results? (noise from the same seed, pose from the same corners)
    a = [project_marker_corners(cam, model, T, noise_px=noise, rng=np.random.default_rng(i)) for i, T in enumerate(poses)]
    b = [project_marker_corners_reference(cam, model, T, noise_px=noise, rng=np.random.default_rng(i))
         for i, T in enumerate(poses)]
    proj_same = all(np.array_equal(x.ids, y.ids) for x, y in zip(a, b))
    proj_diff = max(float(np.abs(x.corners - y.corners).max(initial=0.0)) for x, y in zip(a, b))
    fast = [est.estimate_from_detections(d) for d in dets]
    ref = [estimate_object_pose_reference(model, cam, d, est.config) for d in dets]
    same_outcome = sum((p.ok, p.reason, p.markers_used, p.n_inliers) == (q.ok, q.reason, q.markers_used, q.n_inliers)
                       for p, q in zip(fast, ref))
    dT = max(float(np.abs(p.T_cam_obj - q.T_cam_obj).max()) for p, q in zip(fast, ref))
    # accuracy against the truth the corners were projected from: (translation mm, rotation deg)
    err = {name: np.array([_pose_error(T, p.T_cam_obj) for (_, T), p in zip(recorded, ests)])
           for name, ests in (("fast", fast), ("reference", ref))}

    rng = np.random.default_rng(0)
    pipe = Pipeline(sim.model, est, _NoController())

    class _RefEstimator:
        model, camera, config = est.model, est.camera, est.config

        def estimate_from_detections(self, d: Any) -> Any:
            return estimate_object_pose_reference(self.model, self.camera, d, self.config)

    pipe_ref = Pipeline(sim.model, _RefEstimator(), _NoController())
    res: dict[str, dict[str, float]] = {}
    for _ in range(2):  # warm up, then measure (interleaved so that load affects both alike)
        res["project"] = _time(lambda T: project_marker_corners(cam, model, T, noise_px=noise, rng=rng), poses,
                               args.passes)
        res["project (reference)"] = _time(
            lambda T: project_marker_corners_reference(cam, model, T, noise_px=noise, rng=rng), poses, args.passes)
        res["estimate"] = _time(est.estimate_from_detections, dets, args.passes)
        res["estimate (reference)"] = _time(lambda d: estimate_object_pose_reference(model, cam, d, est.config), dets,
                                            args.passes)
        res["step"] = _time(pipe.step, frames, args.passes)
        res["step (reference estimator)"] = _time(pipe_ref.step, frames, args.passes)
    total = res["project"]["median"] + res["step"]["median"]
    total_ref = res["project (reference)"]["median"] + res["step (reference estimator)"]["median"]

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"grasp scenario, stack 4, {len(frames)} frames with markers ({args.duration:.0f} s at 25 Hz), two 12 cm "
          f"markers, {noise} px noise; {args.passes} passes; {platform.python_implementation()} "
          f"{platform.python_version()}, OpenCV {cv2.__version__}, numpy {np.__version__}; load average {load:.2f}")
    print(f"same detections as the reference: {proj_same} (corners within {proj_diff:.1e} px); same ok/reason/"
          f"markers/inliers: {same_outcome}/{len(dets)} frames; T_cam_obj within {dT:.1e}")
    for name, e in err.items():
        print(f"pose error against the truth, {name}: median {np.median(e[:, 0]):.3f} mm / {np.median(e[:, 1]):.4f} deg,"
              f" p95 {np.percentile(e[:, 0], 95):.3f} mm / {np.percentile(e[:, 1], 95):.4f} deg")
    print("| stage (us per frame) | mean: median (min-max) over passes | single frame: median | p99 |")
    print("|---|---|---|---|")
    for name, r in res.items():
        print(f"| {name} | {r['median'] * 1e6:.1f} ({r['min'] * 1e6:.1f}-{r['max'] * 1e6:.1f}) | "
              f"{r['frame_p50'] * 1e6:.1f} | {r['frame_p99'] * 1e6:.1f} |")
    print(f"| project + step (ideal vision per frame) | {total * 1e6:.1f} | | |")
    print(f"| the same with the reference implementations | {total_ref * 1e6:.1f} | | |")
    rtf = _rtf(args.duration, args.rtf) if args.rtf else {}
    for name, values in rtf.items():
        print(f"simulation real-time factor, {name} vision: median {statistics.median(values):.1f}x "
              f"({min(values):.1f}-{max(values):.1f}, {len(values)} runs)")
    if args.json:
        args.json.write_text(json.dumps({"frames": len(frames), "passes": args.passes, "load": load,
                                         "stages_s": res, "total_s": total, "total_reference_s": total_ref,
                                         "same_outcome": same_outcome, "max_dT": dT, "rtf": rtf,
                                         "pose_error_median": {k: np.median(e, axis=0).tolist() for k, e in err.items()}},
                                        indent=2))


if __name__ == "__main__":
    main()
