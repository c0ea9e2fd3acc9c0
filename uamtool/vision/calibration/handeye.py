"""Camera-to-body extrinsics against motion capture (Section VII's two-step calibration).

Mocap gives the body pose ``T_world_body_i``; the camera sees a target (pattern or marker layout)
at ``T_cam_target_i``. The unknown is ``X = T_body_cam``. For every pair (i, j) of views,
``A X = X B`` with ``A = T_world_body_i^-1 T_world_body_j`` (body motion) and
``B = T_cam_target_i T_cam_target_j^-1`` (camera motion), when the target is static in the mocap
world. When mocap also tracks the target (``T_world_target_i``), the target frame plays the
world's role: ``T_target_body_i = T_world_target_i^-1 T_world_body_i``, and a direct estimate
``T_body_cam = T_world_body^-1 T_world_target T_cam_target^-1`` per view is available too.

Solvers: ``cv2.calibrateHandEye`` with all five methods (Tsai, Park, Horaud, Andreff, Daniilidis)
and ``cv2.calibrateRobotWorldHandEye`` (Shah, Li). Views are selected greedily so that every pair
of used views rotates by at least ``min_rotation_deg`` (OpenCV uses all pairs; small rotations make
AX = XB ill-conditioned).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from uamtool.errors import CalibrationError
from uamtool.geometry import Array, invert, matrix_to_quat, rotation_angle

__all__ = [
    "HAND_EYE_METHODS",
    "ROBOT_WORLD_METHODS",
    "HandEyeResult",
    "ax_xb_residuals",
    "calibrate_hand_eye",
    "mean_transform",
    "select_views",
    "transform_difference",
]

HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD_METHODS = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
MIN_VIEWS = 3


def transform_difference(T_a: Array, T_b: Array) -> tuple[float, float]:
    """(rotation angle in degrees, translation distance in mm) between two transforms."""
    return (math.degrees(rotation_angle(T_a[:3, :3].T @ T_b[:3, :3])),
            1000.0 * float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])))


def mean_transform(Ts: Sequence[Array]) -> Array:
    """Chordal mean of rotations (SVD projection of the summed matrices) and mean translation."""
    M = np.sum([T[:3, :3] for T in Ts], axis=0)
    U, _, Vt = np.linalg.svd(M)
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.mean([T_[:3, 3] for T_ in Ts], axis=0)
    return T


def select_views(T_base_gripper: Sequence[Array], min_rotation_deg: float, max_views: int = 60) -> list[int]:
    """Greedy subset in which every pair of views differs by at least ``min_rotation_deg``."""
    kept: list[int] = []
    lim = math.radians(min_rotation_deg)
    for i, T in enumerate(T_base_gripper):
        if all(rotation_angle(T_base_gripper[k][:3, :3].T @ T[:3, :3]) >= lim for k in kept):
            kept.append(i)
            if len(kept) >= max_views:
                break
    return kept


def ax_xb_residuals(T_base_gripper: Sequence[Array], T_cam_target: Sequence[Array], X: Array) -> tuple[Array, Array]:
    """Per-pair AX = XB residuals over all pairs i < j: (rotation in deg, translation in mm)."""
    rot, trans = [], []
    n = len(T_base_gripper)
    for i in range(n):
        for j in range(i + 1, n):
            A = invert(T_base_gripper[i]) @ T_base_gripper[j]
            B = T_cam_target[i] @ invert(T_cam_target[j])
            r, t = transform_difference(A @ X, X @ B)
            rot.append(r)
            trans.append(t)
    return np.array(rot), np.array(trans)


@dataclass(frozen=True, eq=False)
class HandEyeResult:
    """Camera-to-body extrinsics and how well the data support them.

    Attributes:
        T_body_cam: the chosen solution (4x4).
        method: the method chosen (lowest AX = XB residual, or the one asked for).
        solutions: method name -> ``T_body_cam`` for every solver that ran.
        residuals: method name -> ``{"rot_deg_rms", "rot_deg_max", "trans_mm_rms", "trans_mm_max"}``.
        spread_deg, spread_mm: the largest deviation of any method from the chosen one.
        T_world_target: the static target in the mocap world implied by the solution (or identity
            when mocap tracks the target).
        n_views, n_used, n_pairs: views given, views used after the rotation filter, pairs.
        pairs: ``(i, j, rot_deg, trans_mm)`` of every used pair under the chosen solution, ``i`` and
            ``j`` indexing the views given.
        method_spread: method name -> ``(rot_deg, trans_mm)`` of its solution from the chosen one.
    """

    T_body_cam: Array
    method: str
    solutions: dict[str, Array]
    residuals: dict[str, dict[str, float]]
    spread_deg: float
    spread_mm: float
    T_world_target: Array
    n_views: int
    n_used: int
    n_pairs: int
    tracked_target: bool = False
    pairs: tuple[tuple[int, int, float, float], ...] = ()
    method_spread: dict[str, tuple[float, float]] = field(default_factory=dict)

    def worst_pairs(self, n: int = 5) -> list[tuple[int, int, float, float]]:
        """The ``n`` pairs of views with the largest AX = XB residual (rotation / 0.1 deg + translation / 1 mm)."""
        return sorted(self.pairs, key=lambda p: -(p[2] / 0.1 + p[3]))[:n]

    def to_dict(self) -> dict[str, Any]:
        q = matrix_to_quat(self.T_body_cam[:3, :3])
        return {
            "T_body_cam": np.round(self.T_body_cam, 9).tolist(),
            "translation_m": np.round(self.T_body_cam[:3, 3], 6).tolist(),
            "quaternion_wxyz": np.round(q, 9).tolist(),
            "method": self.method,
            "spread_deg": round(self.spread_deg, 5), "spread_mm": round(self.spread_mm, 4),
            "residuals": {k: {kk: round(vv, 5) for kk, vv in v.items()} for k, v in self.residuals.items()},
            "solutions": {k: np.round(v, 9).tolist() for k, v in self.solutions.items()},
            "T_world_target": np.round(self.T_world_target, 9).tolist(),
            "n_views": self.n_views, "n_used": self.n_used, "n_pairs": self.n_pairs,
            "tracked_target": self.tracked_target,
            "method_spread": {k: {"rot_deg": round(d, 5), "trans_mm": round(m, 4)}
                              for k, (d, m) in self.method_spread.items()},
            "pairs": [{"i": i, "j": j, "rot_deg": round(r, 5), "trans_mm": round(t, 4)} for i, j, r, t in self.pairs],
        }


def _split(Ts: Sequence[Array]) -> tuple[list[Array], list[Array]]:
    return [T[:3, :3].copy() for T in Ts], [T[:3, 3].reshape(3, 1).copy() for T in Ts]


def _join(R: Any, t: Any) -> Array:
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def calibrate_hand_eye(T_world_body: Sequence[Array], T_cam_target: Sequence[Array], *,
                       T_world_target: Sequence[Array] | None = None, min_rotation_deg: float = 5.0,
                       method: str = "auto", max_views: int = 60) -> HandEyeResult:
    """Solve ``T_body_cam`` from synchronised mocap body poses and camera target poses.

    Args:
        T_world_body: body poses from mocap, one per view.
        T_cam_target: target poses seen by the camera, one per view.
        T_world_target: target poses from mocap when it tracks the target (else it is static).
        min_rotation_deg: every pair of used views must rotate by at least this much.
        method: ``"auto"`` (``direct`` for a tracked target, else the lowest AX = XB residual), a hand-eye method (``tsai``, ``park``,
            ``horaud``, ``andreff``, ``daniilidis``), a robot-world method (``shah``, ``li``) or
            ``"direct"`` (tracked target only).

    Raises:
        CalibrationError: different list lengths, fewer than 3 usable views, an unknown method.
    """
    n = len(T_world_body)
    if len(T_cam_target) != n or (T_world_target is not None and len(T_world_target) != n):
        raise CalibrationError(f"need one camera target pose per body pose, got {n} and {len(T_cam_target)}")
    known = {*HAND_EYE_METHODS, *ROBOT_WORLD_METHODS, "auto", "direct"}
    if method not in known:
        raise CalibrationError(f"unknown hand-eye method {method!r}; use one of {', '.join(sorted(known))}")
    tracked = T_world_target is not None
    if tracked:
        T_base_gripper = [invert(Tt) @ Tb for Tt, Tb in zip(T_world_target, T_world_body)]  # type: ignore[arg-type]
    else:
        T_base_gripper = [np.asarray(T, dtype=float) for T in T_world_body]
    T_ct = [np.asarray(T, dtype=float) for T in T_cam_target]
    idx = select_views(T_base_gripper, min_rotation_deg, max_views)
    if len(idx) < MIN_VIEWS:
        raise CalibrationError(f"only {len(idx)} of {n} views differ by >= {min_rotation_deg:g} deg of rotation; "
                               f"need at least {MIN_VIEWS}: rotate the vehicle about two different axes while "
                               "the camera sees the target")
    Tg = [T_base_gripper[i] for i in idx]
    Tc = [T_ct[i] for i in idx]
    Rg, tg = _split(Tg)
    Rc, tc = _split(Tc)
    solutions: dict[str, Array] = {}
    for name, flag in HAND_EYE_METHODS.items():
        try:
            R, t = cv2.calibrateHandEye(Rg, tg, Rc, tc, method=flag)
        except cv2.error:
            continue
        if R is not None and np.all(np.isfinite(R)) and abs(np.linalg.det(R) - 1) < 1e-3:
            solutions[name] = _join(R, t)
    # Robot-world: world = target frame, base = mocap world, gripper = body.
    Rw, tw = _split(Tc)  # world(target)->cam
    Rb, tb = _split([invert(T) for T in Tg])  # base->gripper
    for name, flag in ROBOT_WORLD_METHODS.items():
        try:
            _, _, R_g2c, t_g2c = cv2.calibrateRobotWorldHandEye(Rw, tw, Rb, tb, method=flag)
        except cv2.error:
            continue
        if R_g2c is not None and np.all(np.isfinite(R_g2c)):
            solutions[name] = invert(_join(R_g2c, t_g2c))
    if tracked:
        solutions["direct"] = mean_transform([invert(Tg[k]) @ invert(Tc[k]) for k in range(len(Tg))])
    if not solutions:
        raise CalibrationError("every hand-eye solver failed on these views")
    residuals: dict[str, dict[str, float]] = {}
    for name, X in solutions.items():
        r, t = ax_xb_residuals(Tg, Tc, X)
        residuals[name] = {"rot_deg_rms": float(np.sqrt(np.mean(r ** 2))), "rot_deg_max": float(r.max()),
                           "trans_mm_rms": float(np.sqrt(np.mean(t ** 2))), "trans_mm_max": float(t.max())}
    if method == "auto" and tracked:
        # the paper's two-step calibration: one independent estimate per view, averaged
        chosen = "direct"
    elif method == "auto":
        # 0.1 deg and 1 mm weigh the same: the typical mocap noise ratio
        chosen = min(residuals, key=lambda k: residuals[k]["rot_deg_rms"] / 0.1 + residuals[k]["trans_mm_rms"])
    else:
        if method not in solutions:
            raise CalibrationError(f"method {method!r} gave no solution on these views"
                                   + ("" if tracked or method != "direct" else " (direct needs a tracked target)"))
        chosen = method
    X = solutions[chosen]
    spread = {name: transform_difference(X, S) for name, S in solutions.items()}
    T_world_target = mean_transform([Tg[k] @ X @ Tc[k] for k in range(len(Tg))]) if not tracked else np.eye(4)
    r, t = ax_xb_residuals(Tg, Tc, X)  # the same pair order: i < j over the used views
    pairs = tuple((idx[a], idx[b], float(rr), float(tt)) for (a, b), rr, tt in
                  zip(((a, b) for a in range(len(idx)) for b in range(a + 1, len(idx))), r, t))
    return HandEyeResult(X, chosen, solutions, residuals, max(d[0] for d in spread.values()),
                         max(d[1] for d in spread.values()), T_world_target, n, len(idx), len(pairs), tracked,
                         pairs, spread)
