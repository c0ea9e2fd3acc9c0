"""The installed evo package (1.38.1, a test dependency) as the oracle of :mod:`uamtool.metrics`.

Conversions between :class:`uamtool.metrics.Trajectory` and evo's ``PoseTrajectory3D``, and evo's own
pipeline (``evo_ape`` / ``evo_rpe``: associate, align, metric) in terms of the arguments of
:func:`uamtool.metrics.evaluate`.
"""

from __future__ import annotations

import numpy as np
from evo.core import metrics as evo_metrics
from evo.core import sync as evo_sync
from evo.core.sync_method import SyncMethod
from evo.core.trajectory import PoseTrajectory3D
from evo.core.units import Unit

from uamtool.metrics import Trajectory

#: uamtool relation name -> evo PoseRelation.
RELATION = {
    "trans": evo_metrics.PoseRelation.translation_part,
    "rot": evo_metrics.PoseRelation.rotation_part,
    "full": evo_metrics.PoseRelation.full_transformation,
    "angle_rad": evo_metrics.PoseRelation.rotation_angle_rad,
    "angle_deg": evo_metrics.PoseRelation.rotation_angle_deg,
    "point_distance": evo_metrics.PoseRelation.point_distance,
}
#: uamtool delta unit -> evo Unit.
DELTA_UNIT = {"f": Unit.frames, "m": Unit.meters}
#: uamtool association method -> evo SyncMethod.
SYNC = {"nearest": SyncMethod.nearest_time, "interpolate": SyncMethod.interpolation}
STATS = ("rmse", "mean", "median", "std", "min", "max", "sse")


def to_evo(traj: Trajectory) -> PoseTrajectory3D:
    """The same poses as an evo trajectory (scalar-first quaternions, as both store them)."""
    return PoseTrajectory3D(positions_xyz=traj.positions.copy(), orientations_quat_wxyz=traj.quats_wxyz.copy(),
                            timestamps=traj.stamps.copy(), name=traj.name)


def matrices(traj: PoseTrajectory3D) -> np.ndarray:
    """(n, 4, 4) poses of an evo trajectory."""
    return np.asarray(traj.poses_se3)


def evo_align(est: PoseTrajectory3D, ref: PoseTrajectory3D, method: str,
              n: int = -1) -> tuple[np.ndarray, np.ndarray, float]:
    """Align ``est`` in place as ``evo_ape -a / -s / --align_origin`` does; returns (R, t, s) applied."""
    if method == "none":
        return np.eye(3), np.zeros(3), 1.0
    if method == "origin":
        T = est.align_origin(ref)
        return T[:3, :3], T[:3, 3], 1.0
    r, t, s = est.align(ref, correct_scale=method == "sim3", correct_only_scale=method == "scale", n=n)
    if method == "scale":
        return np.eye(3), np.zeros(3), float(s)
    return r, t, float(s)


def evo_pipeline(ref: Trajectory | PoseTrajectory3D, est: Trajectory | PoseTrajectory3D, metric: str = "ape",
                 relation: str = "trans", alignment: str = "none", n_align: int = -1, max_diff: float = 0.01,
                 offset: float = 0.0, sync: str = "nearest", delta: float = 1, delta_unit: str = "f",
                 all_pairs: bool = False) -> evo_metrics.PE:
    """What ``evo_ape`` / ``evo_rpe`` compute for the arguments of :func:`uamtool.metrics.evaluate`; ``ref`` and
    ``est`` are uamtool trajectories or evo's own (e.g. as ``file_interface`` read them)."""
    ref_e = ref if isinstance(ref, PoseTrajectory3D) else to_evo(ref)
    est_e = est if isinstance(est, PoseTrajectory3D) else to_evo(est)
    ref_e, est_e = evo_sync.associate_trajectories(ref_e, est_e, sync_method=SYNC[sync], max_diff=max_diff,
                                                   offset_2=offset)
    evo_align(est_e, ref_e, alignment, n_align)
    if metric == "ape":
        m: evo_metrics.PE = evo_metrics.APE(RELATION[relation])
    else:
        m = evo_metrics.RPE(RELATION[relation], delta=delta, delta_unit=DELTA_UNIT[delta_unit], all_pairs=all_pairs)
    m.process_data((ref_e, est_e))
    return m
