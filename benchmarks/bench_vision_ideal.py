"""Ideal-vision cost per camera frame: corner projection, pose from corners, pipeline bookkeeping.

Usage::

    .venv/bin/python benchmarks/bench_vision_ideal.py                # 15 passes
    .venv/bin/python benchmarks/bench_vision_ideal.py --passes 31 --json out.json

What it does: runs the grasp scenario (stack 4, ``--duration`` s, ``vision="ideal"``, seed 0) once
and records, at every camera frame, the true ``T_cam_obj`` that the simulator projects and the
:class:`~uamtool.pipeline.FrameInputs` it hands the pipeline (two 12 cm markers, 0.3 px noise).
Then it replays those frames ``--passes`` times through

- ``project``: :func:`uamtool.vision.synthetic.project_marker_corners` (noise from a seeded generator),
- ``estimate``: ``ObjectPoseEstimator.estimate_from_detections`` on the recorded detections,
- ``step``: ``Pipeline.step`` with a controller that does nothing (the estimate plus the
  pipeline's own bookkeeping, the controller excluded),

and, as the peers on the same inputs, OpenCV's ``cv2.projectPoints`` of the same corners and
``cv2.solvePnP`` (SQPnP, then ``solvePnPRefineLM``) on all visible corners. Per stage it prints the
mean time per frame, median and spread (min-max) over the passes, and the median and p99 of single
frames, and each estimator's pose error against the truth. The machine is shared: the spread
shows how much other processes moved the numbers.

``--rtf N`` also runs the whole simulation (grasp, stack 4, ideal vision, ``--duration`` s) N
times, each run in a fresh process, and prints the real-time factors.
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
    from uamtool.sim import simulation
    from uamtool.sim.scenario import load_scenario

    sim = simulation.Simulation(load_scenario("grasp").with_overrides({"duration": duration}), stack="4",
                                vision="ideal", seed=0)
    poses: list[Any] = []
    inputs: list[Any] = []
    project = simulation.project_marker_corners
    step = sim.pipeline.step

    def project_and_record(camera: Any, model: Any, T_cam_obj: Any, **kw: Any) -> Any:
        poses.append(np.array(T_cam_obj, dtype=float))
        return project(camera, model, T_cam_obj, **kw)

    def step_and_record(frame: Any) -> Any:
        if frame.detections is not None and len(frame.detections):
            inputs.append((frame, poses[-1]))  # the pose its corners were projected from
        return step(frame)

    simulation.project_marker_corners = project_and_record  # type: ignore[assignment]
    sim.pipeline.step = step_and_record  # type: ignore[method-assign]
    try:
        sim.run()
    finally:
        simulation.project_marker_corners = project  # type: ignore[assignment]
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


def _rtf_child(duration: float) -> None:
    """One simulation run (the ``--rtf`` child): print its real-time factor."""
    from uamtool.sim.scenario import load_scenario
    from uamtool.sim.simulation import Simulation

    sim = Simulation(load_scenario("grasp").with_overrides({"duration": duration}), stack="4", vision="ideal", seed=0)
    print(sim.run().real_time_factor)


def _rtf(duration: float, runs: int) -> list[float]:
    import subprocess

    out = []
    for _ in range(runs):
        cmd = [sys.executable, __file__, "--duration", str(duration), "--rtf-child"]
        res = subprocess.run(cmd, capture_output=True, text=True, check=True)
        out.append(float(res.stdout.strip().splitlines()[-1]))
    return out


def _opencv_points(model: Any, det: Any) -> tuple[Any, Any]:
    """Object-frame corners and their pixels for OpenCV (the detections' markers, corners TL, TR, BR, BL)."""
    obj = np.concatenate([model.markers[int(i)].contour_obj[:4] for i in det.ids])
    return obj, det.corners.reshape(-1, 2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds recorded (25 frames/s)")
    ap.add_argument("--passes", type=int, default=15)
    ap.add_argument("--rtf", type=int, default=0, metavar="N", help="also N whole simulations, each in a fresh process")
    ap.add_argument("--rtf-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = ap.parse_args()
    if args.rtf_child:
        _rtf_child(args.duration)
        return

    import cv2

    from uamtool.pipeline import Pipeline
    from uamtool.vision import ObjectPoseEstimator
    from uamtool.vision.synthetic import project_marker_corners

    sim, poses, recorded = _record(args.duration)
    frames = [f for f, _ in recorded]
    cam, model = sim.camera, sim.object_model
    noise = sim.scenario.sensors.pixel_noise
    est = ObjectPoseEstimator(cam, model)
    dets = [f.detections for f in frames]
    K, dist = np.asarray(cam.K, dtype=float), np.asarray(cam.distortion, dtype=float)
    all_corners = np.concatenate([model.markers[i].contour_obj[:4] for i in sorted(model.markers)])

    def project_opencv(T: Any) -> Any:
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        return cv2.projectPoints(all_corners, rvec, T[:3, 3], K, dist)[0]

    def estimate_opencv(det: Any) -> Any:
        obj, img = _opencv_points(model, det)
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_SQPNP)
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        return T

    fast = [est.estimate_from_detections(d) for d in dets]
    ok = [p.ok for p in fast]
    # accuracy against the truth the corners were projected from: (translation mm, rotation deg)
    err = {"uamtool": np.array([_pose_error(T, p.T_cam_obj) for (_, T), p in zip(recorded, fast) if p.ok]),
           "OpenCV SQPnP + LM": np.array([_pose_error(T, estimate_opencv(d)) for (_, T), d in zip(recorded, dets)])}

    rng = np.random.default_rng(0)
    pipe = Pipeline(sim.model, est, _NoController())
    res: dict[str, dict[str, float]] = {}
    for _ in range(2):  # warm up, then measure (interleaved so that load affects both alike)
        res["project"] = _time(lambda T: project_marker_corners(cam, model, T, noise_px=noise, rng=rng), poses,
                               args.passes)
        res["project (cv2.projectPoints)"] = _time(project_opencv, poses, args.passes)
        res["estimate"] = _time(est.estimate_from_detections, dets, args.passes)
        res["estimate (cv2.solvePnP SQPnP + LM)"] = _time(estimate_opencv, dets, args.passes)
        res["step"] = _time(pipe.step, frames, args.passes)
    total = res["project"]["median"] + res["step"]["median"]

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"grasp scenario, stack 4, {len(frames)} frames with markers ({args.duration:.0f} s at 25 Hz), two 12 cm "
          f"markers, {noise} px noise; {args.passes} passes; {platform.python_implementation()} "
          f"{platform.python_version()}, OpenCV {cv2.__version__}, numpy {np.__version__}; load average {load:.2f}")
    print(f"poses accepted by the estimator: {sum(ok)}/{len(dets)} frames")
    for name, e in err.items():
        print(f"pose error against the truth, {name}: median {np.median(e[:, 0]):.3f} mm / {np.median(e[:, 1]):.4f} deg,"
              f" p95 {np.percentile(e[:, 0], 95):.3f} mm / {np.percentile(e[:, 1], 95):.4f} deg")
    print("| stage (us per frame) | mean: median (min-max) over passes | single frame: median | p99 |")
    print("|---|---|---|---|")
    for name, r in res.items():
        print(f"| {name} | {r['median'] * 1e6:.1f} ({r['min'] * 1e6:.1f}-{r['max'] * 1e6:.1f}) | "
              f"{r['frame_p50'] * 1e6:.1f} | {r['frame_p99'] * 1e6:.1f} |")
    print(f"| project + step (ideal vision per frame) | {total * 1e6:.1f} | | |")
    rtf = _rtf(args.duration, args.rtf) if args.rtf else []
    if rtf:
        print(f"simulation real-time factor, ideal vision: median {statistics.median(rtf):.1f}x "
              f"({min(rtf):.1f}-{max(rtf):.1f}, {len(rtf)} runs in fresh processes)")
    if args.json:
        args.json.write_text(json.dumps({"frames": len(frames), "passes": args.passes, "load": load,
                                         "stages_s": res, "total_s": total, "accepted": sum(ok), "rtf": rtf,
                                         "pose_error_median": {k: np.median(e, axis=0).tolist() for k, e in err.items()}},
                                        indent=2))


if __name__ == "__main__":
    main()
