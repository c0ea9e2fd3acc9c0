"""Aligning an estimated trajectory to a reference: none, SE(3), Sim(3), scale, origin, yaw-only.

Umeyama (1991) least squares, with the same arithmetic as evo's ``geometry.umeyama_alignment``:
``y ≈ c R x + t`` with ``Σ_xy = 1/n Σ (y_i − μ_y)(x_i − μ_x)^T = U D V^T``, ``S = diag(1, 1, ±1)``,
``R = U S V^T``, ``c = tr(D S) / σ_x²`` (Sim(3) only), ``t = μ_y − c R μ_x``. The aligned estimate is
``T'_i = [R, t] · diag(c, c, c, 1) T_i`` applied to positions (rotations are only rotated by R).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uamtool.metrics.trajectory import Trajectory, TrajectoryError

Array = NDArray[np.float64]

__all__ = ["ALIGNMENTS", "Alignment", "align", "umeyama", "yaw_only"]

#: Alignment names accepted by :func:`align`.
ALIGNMENTS = ("none", "se3", "sim3", "scale", "origin", "yaw")


@dataclass(frozen=True)
class Alignment:
    """The similarity applied to the estimate: ``p' = scale * R @ p + t``."""

    method: str
    R: Array
    t: Array
    scale: float
    n_used: int

    @property
    def matrix(self) -> Array:
        """4x4 Sim(3) matrix ``[[sR, t], [0, 1]]``."""
        T = np.eye(4)
        T[:3, :3] = self.scale * self.R
        T[:3, 3] = self.t
        return T

    def as_dict(self) -> dict[str, object]:
        return {"method": self.method, "rotation": self.R.tolist(), "translation": self.t.tolist(),
                "scale": self.scale, "n_used": self.n_used}


def umeyama(x: ArrayLike, y: ArrayLike, with_scale: bool = False) -> tuple[Array, Array, float]:
    """``(R, t, c)`` minimising ``Σ ||y_i − (c R x_i + t)||²`` for (n, 3) point sets (Umeyama eqs. 34–43).

    Raises:
        TrajectoryError: fewer than 2 points or a degenerate (collinear-rank) covariance.
    """
    x = np.asarray(x, dtype=float).T
    y = np.asarray(y, dtype=float).T
    if x.shape != y.shape:
        raise TrajectoryError(f"alignment needs point sets of the same shape, got {x.T.shape} and {y.T.shape}")
    m, n = x.shape
    if n < 2:
        raise TrajectoryError(f"alignment needs at least 2 matched poses, got {n}")
    mean_x = x.mean(axis=1)
    mean_y = y.mean(axis=1)
    sigma_x = 1.0 / n * (np.linalg.norm(x - mean_x[:, None]) ** 2)
    cov_xy = ((y - mean_y[:, None]) @ (x - mean_x[:, None]).T) / n
    u, d, v = np.linalg.svd(cov_xy)
    if np.count_nonzero(d > np.finfo(d.dtype).eps) < m - 1:
        raise TrajectoryError("degenerate point configuration (all matched positions on a line or a point): "
                              "Umeyama alignment is not possible; use --align none or origin")
    s = np.eye(m)
    if np.linalg.det(u) * np.linalg.det(v) < 0.0:
        s[m - 1, m - 1] = -1.0
    r = u @ s @ v
    c = 1.0 / sigma_x * np.trace(np.diag(d) @ s) if with_scale else 1.0
    t = mean_y - c * (r @ mean_x)
    return r, t, float(c)


def yaw_only(x: ArrayLike, y: ArrayLike) -> tuple[Array, Array]:
    """4-DoF alignment ``y ≈ Rz(ψ) x + t`` (gravity-aligned estimators: VIO, mocap) in closed form.

    With centred points ``x̃, ỹ``: ``ψ = atan2(Σ x̃_x ỹ_y − x̃_y ỹ_x, Σ x̃_x ỹ_x + x̃_y ỹ_y)``,
    ``t = μ_y − Rz(ψ) μ_x``.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or len(x) < 1:
        raise TrajectoryError(f"yaw alignment needs matched point sets, got {x.shape} and {y.shape}")
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    psi = math.atan2(float(np.sum(xc[:, 0] * yc[:, 1] - xc[:, 1] * yc[:, 0])),
                     float(np.sum(xc[:, 0] * yc[:, 0] + xc[:, 1] * yc[:, 1])))
    c, s = math.cos(psi), math.sin(psi)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R, my - R @ mx


def _apply(traj: Trajectory, R: Array, t: Array, scale: float) -> Trajectory:
    T = traj.matrices
    out = np.empty_like(T)
    out[:, :3, :3] = R @ T[:, :3, :3]
    out[:, :3, 3] = (R @ (scale * T[:, :3, 3]).T).T + t
    out[:, 3, :] = (0.0, 0.0, 0.0, 1.0)
    return Trajectory.from_matrices(traj.stamps, out, name=traj.name, has_stamps=traj.has_stamps)


def align(est: Trajectory, ref: Trajectory, method: str = "se3", n: int = -1) -> tuple[Trajectory, Alignment]:
    """Align ``est`` onto ``ref`` (both already associated, equal length).

    Args:
        est: the estimate.
        ref: the reference (ground truth).
        method: one of :data:`ALIGNMENTS`: ``none``; ``se3`` (Umeyama, rigid); ``sim3`` (Umeyama with
            scale); ``scale`` (scale only, evo ``--correct_scale`` without ``--align``); ``origin``
            (first estimated pose onto the first reference pose, ``T = T_ref_0 T_est_0^{-1}``); ``yaw``
            (rotation about z and translation, 4-DoF).
        n: use only the first ``n`` poses to compute the alignment (``-1``: all), as evo ``--n_to_align``.

    Returns:
        The aligned estimate and the :class:`Alignment` applied.
    """
    if method not in ALIGNMENTS:
        raise TrajectoryError(f"unknown alignment {method!r}; choose one of {', '.join(ALIGNMENTS)}")
    if len(est) != len(ref):
        raise TrajectoryError(f"align: {est.name} has {len(est)} poses and {ref.name} {len(ref)}; associate first")
    if n == 0 or n < -1:
        raise TrajectoryError(f"the number of poses to align with must be positive or -1 (all), got {n}")
    k = len(est) if n == -1 else min(n, len(est))
    eye, zero = np.eye(3), np.zeros(3)
    if method == "none":
        return est, Alignment("none", eye, zero, 1.0, 0)
    if method == "origin":
        T = ref.matrices[0] @ _inv(est.matrices[0])
        return _apply(est, T[:3, :3], T[:3, 3], 1.0), Alignment("origin", T[:3, :3], T[:3, 3], 1.0, 1)
    if method == "yaw":
        R, t = yaw_only(est.positions[:k], ref.positions[:k])
        return _apply(est, R, t, 1.0), Alignment("yaw", R, t, 1.0, k)
    R, t, c = umeyama(est.positions[:k], ref.positions[:k], with_scale=method in ("sim3", "scale"))
    if method == "scale":
        return _apply(est, eye, zero, c), Alignment("scale", eye, zero, c, k)
    return _apply(est, R, t, c), Alignment(method, R, t, c, k)


def _inv(T: Array) -> Array:
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti
