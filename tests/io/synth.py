"""A synthetic UAM recording written with uamtool's own recorder (tests and benchmarks/bench_logs.py).

The base flies a smooth analytic trajectory; every stream is written at its own rate with
``stamp_ns`` (measurement) and a log time a little later (``latency_ns``), like the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uamtool.geometry import angular_rate_map, make_transform, rpy_to_matrix
from uamtool.io.logs import McapRecorder, topics

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
D = np.array([0.01, -0.02, 0.001, 0.0, 0.0])
T0_NS = 1_000_000_000  # the recording starts at t = 1 s


def base_rpy(t: float) -> np.ndarray:
    return np.array([0.1 * np.sin(t), 0.05 * np.cos(t), 0.2 * t])


def base_rpy_dot(t: float) -> np.ndarray:
    return np.array([0.1 * np.cos(t), -0.05 * np.sin(t), 0.2])


def base_position(t: float) -> np.ndarray:
    return np.array([0.5 * np.sin(0.5 * t), 0.3 * np.cos(0.3 * t), 1.0 + 0.1 * t])


def T_world_body(t: float) -> np.ndarray:
    return make_transform(rpy_to_matrix(base_rpy(t)), base_position(t))


def omega_body(t: float) -> np.ndarray:
    rpy = base_rpy(t)
    return rpy_to_matrix(rpy).T @ (angular_rate_map(rpy) @ base_rpy_dot(t))


def joints(t: float) -> np.ndarray:
    return np.array([0.1 * i * np.sin(t + i) for i in range(1, 7)])


@dataclass
class Written:
    """What was written: per topic the (log_ns, stamp_ns) lists and a few values."""

    times: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    frames: list[np.ndarray] = field(default_factory=list)

    def add(self, topic: str, log_ns: int, stamp_ns: int) -> None:
        self.times.setdefault(topic, []).append((log_ns, stamp_ns))


def write_synthetic(path: str | Path, duration_s: float = 2.0, *, camera_hz: float = 25.0, imu_hz: float = 200.0,
                    mocap_hz: float = 100.0, joints_hz: float = 50.0, width: int = 640, height: int = 480,
                    latency_ns: int = 2_000_000, compressed: bool = False, color: bool = False,
                    keep_frames: bool = True, compression: str = "zstd", seed: int = 0) -> Written:
    """Write a recording of ``duration_s`` to ``path``; returns what was written."""
    rng = np.random.default_rng(seed)
    base_img = rng.integers(0, 256, size=(height, width, 3) if color else (height, width), dtype=np.uint8)
    w = Written()
    events: list[tuple[int, int, str]] = []  # (stamp_ns, order, kind)
    for kind, hz, order in (("imu", imu_hz, 0), ("mocap", mocap_hz, 1), ("joints", joints_hz, 2),
                            ("camera", camera_hz, 3)):
        n = int(np.floor(duration_s * hz + 1e-9))
        for i in range(n):
            events.append((T0_NS + int(round(i * 1e9 / hz)), order, kind))
    events.sort()
    with McapRecorder(path, compression=compression) as rec:
        rec.transform(T0_NS, make_transform(np.eye(3), [0.0, 0.0, -0.1]), topics.FRAME_BODY, topics.FRAME_CAMERA,
                      static=True)
        k = 0
        for stamp, _, kind in events:
            t = stamp / 1e9
            log = stamp + latency_ns
            if kind == "imu":
                rec.imu(log, omega_body(t), [0.0, 0.0, 9.81], stamp_ns=stamp)
                w.add(topics.IMU, log, stamp)
            elif kind == "mocap":
                rec.pose(log, T_world_body(t), stamp_ns=stamp)
                rec.pose(log, T_world_body(t), topic=topics.GROUNDTRUTH_BASE, stamp_ns=stamp)
                rec.pose(log, make_transform(np.eye(3), [1.0, 0.5, 0.0]), topic=topics.groundtruth_object("target"),
                         stamp_ns=stamp)
                w.add(topics.MOCAP_BASE, log, stamp)
            elif kind == "joints":
                rec.joint_state(log, joints(t), 0.1 * joints(t), stamp_ns=stamp)
                w.add(topics.JOINT_STATES, log, stamp)
            else:
                img = np.roll(base_img, k, axis=1)
                rec.camera_info(log, K, D, width=width, height=height, stamp_ns=stamp)
                if compressed:
                    rec.compressed_image(log, img, fmt="png", stamp_ns=stamp)
                    w.add(topics.COMPRESSED_IMAGE, log, stamp)
                else:
                    rec.image(log, img, stamp_ns=stamp)
                    w.add(topics.IMAGE, log, stamp)
                if keep_frames:
                    w.frames.append(img)
                v = np.concatenate([[0.01 * k, -0.01 * k, 0.001 * k, 0.1], 0.01 * joints(t)])
                rec.command(log + 1_000_000, v, stamp_ns=stamp)
                rec.json(log + 1_000_000, {"k": k, "stack": "4", "e_p_norm": 1.0 / (k + 1), "vision_ok": True})
                w.add(topics.CMD, log + 1_000_000, stamp)
                k += 1
    return w
