"""Absolute and relative pose errors (APE, RPE) with evo's definitions and statistics.

Notation (evo, after Kümmerle et al. and Sturm et al.): reference poses ``Q_i``, estimated poses
``P_i`` (already associated and aligned), ``rel(A, B) = A^{-1} B``.

* APE: ``E_i = rel(P_i, Q_i) = P_i^{-1} Q_i``; translation part ``||p_est,i − p_ref,i||`` (m).
* RPE: ``E_ij = rel(rel(Q_i, Q_j), rel(P_i, P_j))`` over index pairs ``(i, j)`` picked on the
  estimate by :func:`pairs_by_frames` (``0, δ, 2δ, …``) or :func:`pairs_by_path` (each time the
  travelled path since the last pick reaches δ m).

Pose relations: ``trans`` ``||E[:3, 3]||`` (m); ``angle_rad`` / ``angle_deg`` the rotation angle
``|log(E[:3, :3])|`` (rad, or degrees); ``rot`` ``||E[:3, :3] − I||_F``; ``full`` ``||E − I||_F``
(dimensionless); ``point_distance`` (RPE: ``| ||Δp_ref|| − ||Δp_est|| |``).
Statistics: rmse ``sqrt(mean e²)``, mean, median, std (population, ddof 0), min, max, sse ``Σ e²``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from uamtool.metrics.trajectory import Trajectory, TrajectoryError

Array = NDArray[np.float64]

__all__ = [
    "PoseErrorResult",
    "RELATIONS",
    "ape",
    "error_statistics",
    "pairs_by_frames",
    "pairs_by_path",
    "rpe",
]

#: Pose relation name → unit.
RELATIONS = {"trans": "m", "angle_deg": "deg", "angle_rad": "rad", "rot": "", "full": "",
             "point_distance": "m"}
STAT_NAMES = ("rmse", "mean", "median", "std", "min", "max", "sse")


def error_statistics(error: Array) -> dict[str, float]:
    """rmse, mean, median, std, min, max and sse of an error array (evo ``get_all_statistics``)."""
    e = np.asarray(error, dtype=float)
    if e.size == 0:
        raise TrajectoryError("no errors to summarise (empty error array)")
    sq = np.power(e, 2)
    return {
        "rmse": float(np.sqrt(np.mean(sq))),
        "mean": float(np.mean(e)),
        "median": float(np.median(e)),
        "std": float(np.std(e)),
        "min": float(np.min(e)),
        "max": float(np.max(e)),
        "sse": float(np.sum(sq)),
    }


@dataclass(frozen=True)
class PoseErrorResult:
    """A self-describing pose-error result (like evo's ``Result``): info, stats and arrays."""

    metric: str  # "ape" | "rpe"
    relation: str
    unit: str
    error: Array
    stamps: Array
    stats: dict[str, float]
    info: dict[str, object] = field(default_factory=dict)

    def as_dict(self, arrays: bool = False) -> dict[str, object]:
        doc: dict[str, object] = {"metric": self.metric, "relation": self.relation, "unit": self.unit,
                                  "n": int(self.error.size), "stats": dict(self.stats), "info": dict(self.info)}
        if arrays:
            doc["stamps"] = self.stamps.tolist()
            doc["error"] = self.error.tolist()
        return doc


def _inv_batch(T: Array) -> Array:
    Ti = np.zeros_like(T)
    Rt = np.transpose(T[:, :3, :3], (0, 2, 1))
    Ti[:, :3, :3] = Rt
    Ti[:, :3, 3] = -np.einsum("nij,nj->ni", Rt, T[:, :3, 3])
    Ti[:, 3, 3] = 1.0
    return Ti


def _relative(A: Array, B: Array) -> Array:
    """``A_i^{-1} B_i`` for stacks of rigid transforms."""
    return _inv_batch(A) @ B


def _angles(R: Array) -> Array:
    from scipy.spatial.transform import Rotation

    return np.linalg.norm(Rotation.from_matrix(R).as_rotvec(), axis=1)


def _relation_error(E: Array, relation: str) -> Array:
    if relation == "trans":
        return np.linalg.norm(E[:, :3, 3], axis=1)
    if relation == "rot":
        return np.linalg.norm(E[:, :3, :3] - np.eye(3), axis=(1, 2))
    if relation == "full":
        return np.linalg.norm(E - np.eye(4), axis=(1, 2))
    if relation == "angle_rad":
        return np.abs(_angles(E[:, :3, :3]))
    if relation == "angle_deg":
        return np.abs(np.rad2deg(_angles(E[:, :3, :3])))
    raise TrajectoryError(f"unknown pose relation {relation!r}; choose one of {', '.join(RELATIONS)}")


def _check_pair(ref: Trajectory, est: Trajectory, relation: str) -> None:
    if relation not in RELATIONS:
        raise TrajectoryError(f"unknown pose relation {relation!r}; choose one of {', '.join(RELATIONS)}")
    if len(ref) != len(est):
        raise TrajectoryError(f"{ref.name} has {len(ref)} poses and {est.name} {len(est)}; associate them first")
    if len(ref) == 0:
        raise TrajectoryError("no poses to compare")


def ape(ref: Trajectory, est: Trajectory, relation: str = "trans") -> PoseErrorResult:
    """Absolute pose error per pose (evo ``APE``); ``ref`` and ``est`` associated and aligned."""
    _check_pair(ref, est, relation)
    if relation in ("trans", "point_distance"):
        err = np.linalg.norm(est.positions - ref.positions, axis=1)
    else:
        err = _relation_error(_relative(est.matrices, ref.matrices), relation)
    return PoseErrorResult("ape", relation, RELATIONS[relation], err, ref.stamps.copy(), error_statistics(err),
                           {"ref_name": ref.name, "est_name": est.name, "n_poses": len(ref)})


def pairs_by_frames(n: int, delta: int, all_pairs: bool = False) -> list[tuple[int, int]]:
    """Index pairs δ frames apart: consecutive ``(0, δ), (δ, 2δ), …`` or all ``(i, i + δ)``."""
    if delta < 1:
        raise TrajectoryError(f"delta in frames must be a positive integer, got {delta}")
    if all_pairs:
        return [(i, i + delta) for i in range(n) if i + delta < n]
    ids = np.arange(0, n, delta)
    return [(int(i), int(j)) for i, j in zip(ids, ids[1:])]


def pairs_by_path(positions: Array, delta: float, tol: float = 0.0, all_pairs: bool = False) -> list[tuple[int, int]]:
    """Index pairs δ metres of travelled path apart (evo ``filter_pairs_by_path``).

    Consecutive mode starts at pose 0 and picks index ``i`` each time the path accumulated since
    the last pick reaches δ, then pairs successive picks (evo 1.38: ``(0, i_1), (i_1, i_2), …``);
    all-pairs mode pairs every ``i`` with the ``j`` whose path distance is nearest δ, within ``tol``.
    """
    if delta <= 0:
        raise TrajectoryError(f"delta in metres must be positive, got {delta}")
    positions = np.asarray(positions, dtype=float)
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    if all_pairs:
        dist = np.concatenate([[0.0], np.cumsum(steps)])
        pairs = []
        for i in range(dist.size - 1):
            rest = dist[i + 1:] - dist[i]
            k = int(np.argmin(np.abs(rest - delta)))
            if abs(rest[k] - delta) <= tol:
                pairs.append((i, k + i + 1))
        return pairs
    ids = [0]
    current = 0.0
    for i, step in enumerate(np.concatenate([[0.0], steps])):
        current += float(step)
        if current >= delta:
            ids.append(i)
            current = 0.0
    return list(zip(ids, ids[1:]))


def rpe(ref: Trajectory, est: Trajectory, relation: str = "trans", delta: float = 1, delta_unit: str = "f",
        all_pairs: bool = False, rel_delta_tol: float = 0.1, pairs_from_reference: bool = False) -> PoseErrorResult:
    """Relative pose error over pose pairs δ apart (evo ``RPE``); ``ref`` and ``est`` associated.

    Args:
        delta: the pair distance, in frames (``delta_unit="f"``) or metres of path (``"m"``).
        all_pairs: all overlapping pairs instead of consecutive ones.
        rel_delta_tol: relative tolerance on δ for all-pairs path mode.
        pairs_from_reference: pick the pairs on the reference instead of the estimate.
    """
    _check_pair(ref, est, relation)
    pick = ref if pairs_from_reference else est
    if delta_unit == "f":
        if float(delta) != int(delta):
            raise TrajectoryError(f"delta must be an integer number of frames, got {delta}")
        pairs = pairs_by_frames(len(pick), int(delta), all_pairs)
    elif delta_unit == "m":
        pairs = pairs_by_path(pick.positions, float(delta), float(delta) * rel_delta_tol, all_pairs)
    else:
        raise TrajectoryError(f"unknown delta unit {delta_unit!r}; use 'f' (frames) or 'm' (metres)")
    if not pairs:
        raise TrajectoryError(f"delta = {delta} ({'frames' if delta_unit == 'f' else 'm'}) produced no pose "
                              f"pairs among {len(pick)} poses (path {pick.path_length:.3f} m); try a smaller --delta")
    i = np.array([p[0] for p in pairs])
    j = np.array([p[1] for p in pairs])
    if relation == "point_distance":
        d_ref = np.linalg.norm(ref.positions[i] - ref.positions[j], axis=1)
        d_est = np.linalg.norm(est.positions[i] - est.positions[j], axis=1)
        err = np.abs(d_ref - d_est)
    else:
        Q, P = ref.matrices, est.matrices
        E = _relative(_relative(Q[i], Q[j]), _relative(P[i], P[j]))
        err = _relation_error(E, relation)
    return PoseErrorResult("rpe", relation, RELATIONS[relation], err, ref.stamps[j].copy(), error_statistics(err),
                           {"ref_name": ref.name, "est_name": est.name, "delta": delta, "delta_unit": delta_unit,
                            "all_pairs": all_pairs, "n_pairs": len(pairs)})
