"""Time association of the streams with a camera frame: interpolation, gyro averaging, ϖ.

Pure functions on arrays (times in seconds or ns, both work as long as they are consistent).

* pose at t: linear in position, spherical-linear (slerp) in rotation, between the samples that
  bracket t (:func:`interpolate_pose`);
* joints at t: linear (:func:`interpolate_vector`);
* ω over a frame: the mean of the gyro samples in the frame interval (t_prev, t]
  (:func:`average_in_interval`), then ϖ = [ω_x, ω_y] of ω_world = R_world_body ω_body
  (:func:`varpi_from_gyro`, docs/conventions.md "Angular velocity").
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["average_in_interval", "interpolate_pose", "interpolate_vector", "slerp", "varpi_from_gyro"]


def slerp(q0_wxyz: ArrayLike, q1_wxyz: ArrayLike, u: float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (scalar first), shortest path, u in [0, 1]."""
    q0 = np.asarray(q0_wxyz, dtype=float)
    q1 = np.asarray(q1_wxyz, dtype=float)
    q0 = q0 / np.linalg.norm(q0)
    q1 = q1 / np.linalg.norm(q1)
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    th = math.acos(min(1.0, d))
    s = math.sin(th)
    return (math.sin((1.0 - u) * th) / s) * q0 + (math.sin(u * th) / s) * q1


def _fraction(t: float, t0: float, t1: float) -> float:
    return 0.0 if t1 == t0 else (t - t0) / (t1 - t0)


def interpolate_vector(t: float, t0: float, x0: ArrayLike, t1: float, x1: ArrayLike) -> np.ndarray:
    """Linear interpolation of a vector between (t0, x0) and (t1, x1) (t0 <= t <= t1 expected)."""
    u = _fraction(t, t0, t1)
    a = np.asarray(x0, dtype=float)
    return a + u * (np.asarray(x1, dtype=float) - a)


def interpolate_pose(t: float, t0: float, p0: ArrayLike, q0_wxyz: ArrayLike, t1: float, p1: ArrayLike,
                     q1_wxyz: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Pose at ``t`` between two samples: position linear, rotation slerp. Returns ``(p, q_wxyz)``."""
    u = _fraction(t, t0, t1)
    return interpolate_vector(t, t0, p0, t1, p1), slerp(q0_wxyz, q1_wxyz, u)


def average_in_interval(times: Sequence[float], values: Sequence[ArrayLike], t_a: float, t_b: float
                        ) -> tuple[np.ndarray | None, int]:
    """Mean of the values with ``t_a < t <= t_b`` and how many there were; ``(None, 0)`` if none."""
    sel = [np.asarray(v, dtype=float) for t, v in zip(times, values, strict=True) if t_a < t <= t_b]
    if not sel:
        return None, 0
    return np.mean(sel, axis=0), len(sel)


def varpi_from_gyro(R_world_body: ArrayLike, omega_body: ArrayLike) -> np.ndarray:
    """ϖ = [ω_x, ω_y] of ω_world = R_world_body ω_body (the uncontrolled roll/pitch rates, MATH.md S.1.2)."""
    w = np.asarray(R_world_body, dtype=float) @ np.asarray(omega_body, dtype=float)
    return w[:2].copy()
