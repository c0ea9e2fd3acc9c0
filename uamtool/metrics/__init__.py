"""Pose-error, task-error and timing statistics (pure: arrays in, numbers out).

* :mod:`~uamtool.metrics.trajectory`: stamped trajectories, association by stamp, interpolation.
* :mod:`~uamtool.metrics.alignment`: none / SE(3) / Sim(3) / scale / origin / yaw-only alignment.
* :mod:`~uamtool.metrics.pose_error`: APE and RPE with evo's definitions and statistics.
* :mod:`~uamtool.metrics.task_errors`: summaries of a run's task-error series.
* :mod:`~uamtool.metrics.timing`: stage latency, sampling regularity, dropouts, latency.
"""

from uamtool.metrics.alignment import ALIGNMENTS, Alignment, align, umeyama, yaw_only
from uamtool.metrics.pose_error import RELATIONS, PoseErrorResult, ape, error_statistics, rpe
from uamtool.metrics.task_errors import TaskSummary, summarize_task_errors
from uamtool.metrics.timing import sampling_stats, stage_stats, timing_report
from uamtool.metrics.trajectory import NoMatchingStampsError, Trajectory, TrajectoryError, associate

__all__ = [
    "ALIGNMENTS",
    "RELATIONS",
    "Alignment",
    "NoMatchingStampsError",
    "PoseErrorResult",
    "TaskSummary",
    "Trajectory",
    "TrajectoryError",
    "align",
    "ape",
    "associate",
    "error_statistics",
    "rpe",
    "sampling_stats",
    "stage_stats",
    "summarize_task_errors",
    "timing_report",
    "umeyama",
    "yaw_only",
]


def evaluate(ref: Trajectory, est: Trajectory, metric: str = "ape", relation: str = "trans",
             alignment: str = "none", n_align: int = -1, max_diff: float = 0.01, offset: float = 0.0,
             sync: str = "nearest", delta: float = 1, delta_unit: str = "f",
             all_pairs: bool = False) -> tuple[PoseErrorResult, Alignment]:
    """Associate, align and compute APE or RPE in one call (what ``uamtool metrics`` does)."""
    ref_s, est_s = associate(ref, est, max_diff=max_diff, offset_2=offset, method=sync)
    est_a, al = align(est_s, ref_s, alignment, n_align)
    if metric == "ape":
        res = ape(ref_s, est_a, relation)
    elif metric == "rpe":
        res = rpe(ref_s, est_a, relation, delta=delta, delta_unit=delta_unit, all_pairs=all_pairs)
    else:
        raise TrajectoryError(f"unknown metric {metric!r}; use 'ape' or 'rpe'")
    res.info.update({"alignment": al.method, "align_scale": al.scale, "n_matched": len(ref_s),
                     "n_ref": len(ref), "n_est": len(est), "max_diff": max_diff, "t_offset": offset})
    return res, al


__all__ += ["evaluate"]
