"""Vision benchmark (issue 4): marker detection + multi-marker object pose per 640x480 frame.

Usage::

    .venv/bin/python benchmarks/bench_vision.py                 # 300 frames, 3 passes, one OpenCV thread
    .venv/bin/python benchmarks/bench_vision.py --frames 100 --json out.json

What it does: renders ``--frames`` 640x480 gray images of the section-6 target bar (two 8 cm
DICT_4X4_50 markers 0.4 m apart) at random poses 0.5-1.5 m from the camera (tilt up to 35 deg,
sensor noise 2 grey levels), then times ``ObjectPoseEstimator.estimate(image)`` per frame
(``cv2.aruco.ArucoDetector`` with sub-pixel refinement, then IPPE/AP3P-RANSAC/LM pose on the
contour points) with ``cv2.setNumThreads(1)`` (one core). Also times the pose step alone on
projected corners (the simulator's ideal-vision mode). Reports median, p99 and max per stage in
ms, the best of ``--passes`` passes over the same frames (other processes share the machine),
and the pose error against the rendered ground truth. Wall-clock p99 on a shared machine is
dominated by preemption; the thread CPU time (``time.thread_time``) of the same calls is printed
as well.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--passes", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="cv2.setNumThreads (1 = one core)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-edges", action="store_true", help="PoseConfig(refine_edges=False): corners as detected")
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = ap.parse_args()

    import cv2

    cv2.setNumThreads(args.threads)
    from uamtool.geometry import invert, make_transform, rotation_angle, rpy_to_matrix
    from uamtool.model.description import load_description
    from uamtool.vision import ObjectModel, ObjectPoseEstimator, PinholeCamera, PoseConfig
    from uamtool.vision.synthetic import project_marker_corners, render_markers

    desc = load_description("section6-quadrotor")
    cam = PinholeCamera.from_description(desc.camera)
    model = ObjectModel.from_description(desc.objects["target"])
    est = ObjectPoseEstimator(cam, model, config=PoseConfig(refine_edges=not args.no_edges))
    rng = np.random.default_rng(args.seed)
    frames, truths = [], []
    while len(frames) < args.frames:
        tilt = np.radians(35)
        R = rpy_to_matrix([np.pi + rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt), rng.uniform(-np.pi, np.pi)])
        T = make_transform(R, [rng.uniform(-0.1, 0.1), rng.uniform(-0.08, 0.08), rng.uniform(0.5, 1.5)])
        if len(project_marker_corners(cam, model, T)) < 2:
            continue
        frames.append(render_markers(cam, model, T, noise_sigma=2.0, rng=rng))
        truths.append(T)
    corners = [project_marker_corners(cam, model, T, noise_px=0.3, rng=rng) for T in truths]
    for img in frames[:20]:  # warm-up
        est.estimate(img)

    best: dict[str, np.ndarray] = {}
    for _ in range(args.passes):
        det_ms, pose_ms, total_ms, ideal_ms, cpu_ms = [], [], [], [], []
        for img in frames:
            c0 = time.thread_time()
            t0 = time.perf_counter()
            _, pose = est.estimate(img)
            total_ms.append((time.perf_counter() - t0) * 1e3)
            cpu_ms.append((time.thread_time() - c0) * 1e3)
            det_ms.append(pose.t_detect_s * 1e3)
            pose_ms.append(pose.t_pose_s * 1e3)
        for d in corners:
            t0 = time.perf_counter()
            est.estimate_from_corners(d.ids, d.corners)
            ideal_ms.append((time.perf_counter() - t0) * 1e3)
        run = {"detect+pose": np.array(total_ms), "detect+pose, thread CPU time": np.array(cpu_ms),
               "detect": np.array(det_ms), "pose": np.array(pose_ms),
               "pose from corners (ideal vision)": np.array(ideal_ms)}
        if not best or np.median(run["detect+pose"]) < np.median(best["detect+pose"]):
            best = run
    ok, errs = 0, []
    for img, T in zip(frames, truths):
        _, pose = est.estimate(img)
        ok += pose.ok
        if pose.ok:
            E = invert(T) @ pose.T_cam_obj
            errs.append((1e3 * np.linalg.norm(E[:3, 3]), np.degrees(rotation_angle(E[:3, :3]))))
    errs_a = np.array(errs)
    out = {
        "frames": args.frames, "passes": args.passes, "threads": args.threads, "refine_edges": not args.no_edges, "python": platform.python_version(),
        "opencv": cv2.__version__, "machine": platform.machine(), "processor": platform.processor() or "",
        "stages_ms": {k: {"median": float(np.median(v)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}
                      for k, v in best.items()},
        "pose_ok_fraction": ok / len(frames),
        "error_mm_median": float(np.median(errs_a[:, 0])), "error_deg_median": float(np.median(errs_a[:, 1])),
        "error_mm_p95": float(np.percentile(errs_a[:, 0], 95)), "error_deg_p95": float(np.percentile(errs_a[:, 1], 95)),
    }
    print(f"{args.frames} frames 640x480, OpenCV {cv2.__version__}, {args.threads} thread(s), best of {args.passes} passes, "
          f"edge refinement {'off' if args.no_edges else 'on'}, load average {os.getloadavg()[0]:.2f}")
    print("| stage | median ms | p99 ms | max ms |")
    print("|---|---|---|---|")
    for k, v in out["stages_ms"].items():
        print(f"| {k} | {v['median']:.3f} | {v['p99']:.3f} | {v['max']:.3f} |")
    print(f"pose ok in {100 * out['pose_ok_fraction']:.1f} % of frames; error median {out['error_mm_median']:.2f} mm / "
          f"{out['error_deg_median']:.3f} deg, p95 {out['error_mm_p95']:.2f} mm / {out['error_deg_p95']:.3f} deg")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
