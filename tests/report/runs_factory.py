"""Synthetic run directories that follow the run directory contract (docs/design.md) exactly.

The simulator and replay write these for real; the report tests build their own so that they
depend only on the contract: ``manifest.json`` (status last), ``timeseries.parquet`` with the
required columns, ``timing.parquet`` (``t`` + stage durations in s), ``poses/*.tum``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from uamtool.geometry import matrix_to_quat, rpy_to_matrix
from uamtool.io.files import write_json

DOF = 6
STAGES = ("decode", "detect", "pose", "control", "write")


def _manifest(name: str, stack: str, status: str = "complete", **extra: object) -> dict:
    doc = {
        "name": name,
        "kind": "simulate",
        "command": "uamtool simulate --stack all",
        "config": {"scenario": "section6-grasp", "stack": stack, "camera_rate_hz": 25.0,
                   "tasks": {"fov": {"threshold": 0.20, "hysteresis": 0.02}}},
        "seed": 7,
        "versions": {"uamtool": "0.1.0", "numpy": np.__version__},
        "inputs": [],
        "start": "2026-12-13T10:00:00.000Z",
        "end": "2026-12-13T10:00:40.000Z",
        "outputs": ["timeseries.parquet", "timing.parquet", "poses/estimate.tum", "poses/groundtruth.tum"],
    }
    doc.update(extra)
    doc["status"] = status
    return doc


def _tum(path: Path, t: np.ndarray, p: np.ndarray, rpy: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["# t x y z qx qy qz qw"]
    for ti, pi, ri in zip(t, p, rpy):
        w, x, y, z = matrix_to_quat(rpy_to_matrix(ri))
        lines.append(f"{ti:.6f} {pi[0]:.6f} {pi[1]:.6f} {pi[2]:.6f} {x:.9f} {y:.9f} {z:.9f} {w:.9f}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def make_run(folder: Path, stack: str = "1", seed: int = 0, duration: float = 12.0, rate: float = 25.0,
             plugging: bool = False, dropouts: tuple[int, ...] = (), status: str = "complete",
             true_offset: tuple[float, float] | None = None, kind: str = "simulate",
             carried: tuple[str, float] | None = None) -> Path:
    """One run directory with ``duration`` s of control steps at ``rate`` Hz.

    ``true_offset = (m, deg)`` adds the simulator's ``true_e_p_norm`` and ``true_e_o_deg``, the estimated
    errors plus these; ``kind`` is the manifest's; ``carried = (name, m)`` adds the carried object's
    ``poses/estimate_<name>.tum`` and ``poses/groundtruth_<name>.tum``, the estimate that many m off along x.
    """
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    n = int(duration * rate)
    t = np.arange(n) / rate
    keep = np.ones(n, dtype=bool)
    keep[list(dropouts)] = False
    t = t[keep]
    n = len(t)
    t_app = 0.6 * duration + 0.3 * int(stack)
    k = int(stack)
    e_p = 0.4 * np.exp(-t / (2.0 + 0.3 * k)) + 0.002 * rng.random(n)
    e_o = 8.0 * np.exp(-t / 1.5) + 0.05 * rng.random(n)
    e_s = 0.26 * np.exp(-t / (6.0 if k > 1 else 40.0)) + 0.02
    e_g = 0.12 * np.exp(-t / (4.0 if k >= 3 else 60.0)) + 0.01
    jl = np.clip(0.12 + (0.2 if k == 4 else 0.0) * (1 - np.exp(-t / 3)) + 0.01 * np.sin(t), 0, 0.5)
    fov_active = (e_s > 0.20) & (k > 1)
    tasks = ["position,orientation" + (",fov" if a else "") + (",cog" if k >= 3 else "")
             + (",joint_limits" if k == 4 else "") for a in fov_active]
    phase2 = "plug" if plugging else "grasp"
    ts = {
        "t": t, "stack": [stack] * n, "phase": np.where(t < t_app, "approach", phase2).tolist(),
        "active_tasks": tasks, "e_p_norm": e_p, "e_o_norm": np.sin(np.radians(e_o) / 2) * 2, "e_o_deg": e_o,
        "e_s_norm": e_s, "e_g_norm": e_g, "joint_limit_distance": jl,
        "cmd_vx": -e_p * 0.5, "cmd_vy": 0.01 * np.sin(t), "cmd_vz": -0.02 * np.ones(n), "cmd_wz": 0.0 * t,
        "vision_ok": rng.random(n) > 0.02, "n_markers": np.full(n, 2),
        "base_x": 1.0 - 0.8 * (1 - np.exp(-t / 3)), "base_y": 0.2 * np.exp(-t / 3), "base_z": 1.5 - 0.3 * t / duration,
        "base_roll": 0.02 * np.sin(t), "base_pitch": 0.02 * np.cos(t), "base_yaw": 0.1 * np.exp(-t),
        "log_time": 1.7e9 + t + 0.004 + 0.001 * rng.random(n), "header_time": 1.7e9 + t,
    }
    if true_offset is not None:
        ts["true_e_p_norm"] = e_p + true_offset[0]
        ts["true_e_o_deg"] = e_o + true_offset[1]
    for i in range(DOF):
        ts[f"cmd_dq{i + 1}"] = 0.01 * np.cos(t + i)
        ts[f"q{i + 1}"] = 0.3 * np.sin(0.2 * t + i)
    pd.DataFrame(ts).to_parquet(folder / "timeseries.parquet")
    timing = {"t": t}
    for j, s in enumerate(STAGES):
        timing[s] = rng.lognormal(np.log(0.002 * (j + 1)), 0.3, n)
    timing["detect"][::50] = 0.06  # a few deadline misses (> 40 ms)
    pd.DataFrame(timing).to_parquet(folder / "timing.parquet")
    # object: fixed bar at the origin; the estimate has mm-level noise that shrinks as the UAM approaches
    p_gt = np.tile([0.0, 0.0, 0.05], (n, 1))
    rpy_gt = np.tile([0.0, 0.0, 0.3], (n, 1))
    p_est = p_gt + rng.normal(size=(n, 3)) * (0.003 + 0.01 * e_p[:, None])
    rpy_est = rpy_gt + np.radians(rng.normal(size=(n, 3)) * 0.5)
    _tum(folder / "poses" / "groundtruth.tum", t, p_gt, rpy_gt)
    _tum(folder / "poses" / "estimate.tum", t + 1e-4, p_est, rpy_est)
    if carried is not None:
        name, off = carried
        p_bar = p_gt + np.array([0.3, 0.0, 0.4]) * np.exp(-t / 3.0)[:, None]
        _tum(folder / "poses" / f"groundtruth_{name}.tum", t, p_bar, rpy_gt)
        _tum(folder / "poses" / f"estimate_{name}.tum", t + 1e-4, p_bar + [off, 0.0, 0.0], rpy_gt)
    write_json(folder / "manifest.json", _manifest(folder.name, stack, status, kind=kind))
    return folder


def make_stack_all(folder: Path, duration: float = 12.0, **kwargs: object) -> Path:
    """A ``simulate --stack all`` folder: ``stack-1`` … ``stack-4`` and a top manifest listing them."""
    runs = []
    for k in range(1, 5):
        make_run(folder / f"stack-{k}", stack=str(k), seed=k, duration=duration, **kwargs)  # type: ignore[arg-type]
        runs.append({"path": f"stack-{k}", "status": "complete"})
    doc = _manifest(folder.name, "all")
    doc.pop("outputs")
    doc.pop("status")
    doc["runs"] = runs
    doc["status"] = "complete"
    write_json(folder / "manifest.json", doc)
    return folder
