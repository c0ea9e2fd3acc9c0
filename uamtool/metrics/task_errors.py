"""Summaries of the task-error series of one run (paper Section VI Fig. 2, Section VII Fig. 6).

Inputs are the ``timeseries.parquet`` columns of the run directory contract (docs/design.md) as a
mapping of column name to array (a pandas DataFrame works): ``t``, ``phase``, ``active_tasks``,
``e_p_norm``, ``e_o_deg`` (or ``e_o_norm``), ``e_s_norm``, ``e_g_norm``, ``joint_limit_distance``.
Missing columns are skipped.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

__all__ = [
    "ERROR_COLUMNS",
    "Interval",
    "PhaseChange",
    "TaskSummary",
    "activation_intervals",
    "final_value",
    "phase_changes",
    "summarize_task_errors",
    "task_activation_intervals",
    "time_to_converge",
]

#: Error columns and their units, in the order of the paper's panels (a)-(e), then the simulator's
#: true errors beside panels (a)-(b) (docs/design.md; a replay has none).
ERROR_COLUMNS = {"e_p_norm": "m", "e_o_deg": "deg", "e_o_norm": "", "e_s_norm": "", "e_g_norm": "m",
                 "joint_limit_distance": "", "true_e_p_norm": "m", "true_e_o_deg": "deg"}


@dataclass(frozen=True)
class Interval:
    """A time interval ``[start, end]`` in s."""

    start: float
    end: float

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass(frozen=True)
class PhaseChange:
    t: float
    before: str
    after: str


def final_value(t: ArrayLike, x: ArrayLike, window: float = 0.0) -> float:
    """The last value of ``x`` or, with ``window > 0`` s, its mean over the last ``window`` seconds."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    if not ok.any():
        return float("nan")
    t, x = t[ok], x[ok]
    if window <= 0:
        return float(x[-1])
    return float(np.mean(x[t >= t[-1] - window]))


def time_to_converge(t: ArrayLike, x: ArrayLike, threshold: float) -> float:
    """First time after which ``x`` stays at or below ``threshold`` to the end (NaN if it never does)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    above = ~(x <= threshold)  # NaN counts as not converged
    if not len(x) or above[-1]:
        return float("nan")
    idx = np.flatnonzero(above)
    return float(t[0] if idx.size == 0 else t[idx[-1] + 1])


def activation_intervals(t: ArrayLike, active: ArrayLike) -> list[Interval]:
    """Maximal intervals where ``active`` is true; an interval ends at the first inactive sample."""
    t = np.asarray(t, dtype=float)
    a = np.asarray(active, dtype=bool)
    out = []
    i, n = 0, len(a)
    while i < n:
        if a[i]:
            j = i
            while j < n and a[j]:
                j += 1
            out.append(Interval(float(t[i]), float(t[j] if j < n else t[-1])))
            i = j
        else:
            i += 1
    return out


def _task_sets(active_tasks: Sequence[Any]) -> list[set[str]]:
    return [set() if v is None or (isinstance(v, float) and np.isnan(v))
            else {s.strip() for s in str(v).split(",") if s.strip()} for v in active_tasks]


def task_activation_intervals(t: ArrayLike, active_tasks: Sequence[Any]) -> dict[str, list[Interval]]:
    """Activation intervals of each task named in the ``active_tasks`` column (comma-separated names)."""
    sets = _task_sets(active_tasks)
    names = sorted(set().union(*sets)) if sets else []
    return {name: activation_intervals(t, [name in s for s in sets]) for name in names}


def phase_changes(t: ArrayLike, phase: Sequence[Any]) -> list[PhaseChange]:
    """Each time the ``phase`` label changes."""
    t = np.asarray(t, dtype=float)
    out = []
    for k in range(1, len(phase)):
        if phase[k] != phase[k - 1]:
            out.append(PhaseChange(float(t[k]), str(phase[k - 1]), str(phase[k])))
    return out


@dataclass(frozen=True)
class TaskSummary:
    """What one run achieved (one row of the report's task-outcome table)."""

    duration: float
    n_steps: int
    final: dict[str, float]
    max: dict[str, float]
    min_joint_limit_distance: float
    approach_end: float
    time_to_converge: dict[str, float]
    phase_changes: list[PhaseChange] = field(default_factory=list)
    activations: dict[str, list[Interval]] = field(default_factory=dict)
    vision_ok_fraction: float = float("nan")
    done_at: float = float("nan")

    def as_dict(self) -> dict[str, Any]:
        return {
            "duration_s": self.duration,
            "n_steps": self.n_steps,
            "final": dict(self.final),
            "max": dict(self.max),
            "min_joint_limit_distance": self.min_joint_limit_distance,
            "approach_end_s": self.approach_end,
            "time_to_converge_s": dict(self.time_to_converge),
            "phase_changes": [{"t": c.t, "from": c.before, "to": c.after} for c in self.phase_changes],
            "activations": {k: [[i.start, i.end] for i in v] for k, v in self.activations.items()},
            "vision_ok_fraction": self.vision_ok_fraction,
            "done_at_s": self.done_at,
        }


def summarize_task_errors(columns: Mapping[str, Any], thresholds: Mapping[str, float] | None = None,
                          final_window: float = 0.0) -> TaskSummary:
    """Final and peak errors, convergence times, phase changes, task activations and the time the
    mission was done (first ``done`` row: the grasping/plugging instant) of one run.

    Args:
        columns: the run's time series (``t`` required).
        thresholds: convergence thresholds per error column; default the paper's grasping
            thresholds: 2 cm on ``e_p_norm``, 2 deg on ``e_o_deg`` (Section VI).
        final_window: average the final value over the last seconds (0: last sample).
    """
    if "t" not in columns:
        raise KeyError("time series has no column 't'")
    t = np.asarray(columns["t"], dtype=float)
    thresholds = {"e_p_norm": 0.02, "e_o_deg": 2.0} if thresholds is None else dict(thresholds)
    final, peak, conv = {}, {}, {}
    for name in ERROR_COLUMNS:
        if name in columns:
            x = np.asarray(columns[name], dtype=float)
            final[name] = final_value(t, x, final_window)
            peak[name] = float(np.nanmax(x)) if np.isfinite(x).any() else float("nan")
            if name in thresholds:
                conv[name] = time_to_converge(t, x, thresholds[name])
    jl = np.asarray(columns["joint_limit_distance"], dtype=float) if "joint_limit_distance" in columns else None
    min_jl = float(np.nanmin(jl)) if jl is not None and np.isfinite(jl).any() else float("nan")
    changes = phase_changes(t, list(columns["phase"])) if "phase" in columns else []
    approach_end = next((c.t for c in changes if c.before == "approach"), float("nan"))
    acts = task_activation_intervals(t, list(columns["active_tasks"])) if "active_tasks" in columns else {}
    vis = float(np.mean(np.asarray(columns["vision_ok"], dtype=bool))) if "vision_ok" in columns and len(t) else float("nan")
    done_at = float("nan")
    if "done" in columns:
        done = np.asarray(columns["done"], dtype=bool)
        if done.any():
            done_at = float(t[int(np.argmax(done))])
    return TaskSummary(duration=float(t[-1] - t[0]) if len(t) else 0.0, n_steps=len(t), final=final, max=peak,
                       min_joint_limit_distance=min_jl, approach_end=approach_end, time_to_converge=conv,
                       phase_changes=changes, activations=acts, vision_ok_fraction=vis, done_at=done_at)
