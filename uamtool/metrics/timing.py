"""Timing statistics: per-stage latency against the camera period, sampling regularity, latency.

In the manner of PX4 Flight Review's sampling-regularity and dropout checks:

* stage latency (``decode, detect, pose, control, write`` durations in s, and their sum) as
  median / p95 / p99 / max, the fraction over the budget (the camera period) = deadline misses;
* sampling regularity of a stamp series: rate ``1/median(Δt)``, jitter ``std(Δt)`` and
  ``p99 |Δt − median Δt|``, dropouts = gaps with ``Δt > factor · median Δt`` and the estimated
  number of missing samples ``round(Δt / median Δt) − 1`` in each;
* header-vs-log latency ``log_time − header_time`` statistics.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "STAGES",
    "LatencyStats",
    "SamplingStats",
    "StageStats",
    "latency_stats",
    "normalize_stage_columns",
    "sampling_stats",
    "stage_stats",
    "timing_report",
]

#: Pipeline stages recorded in ``timing.parquet`` (s each); missing ones are skipped.
STAGES = ("decode", "detect", "pose", "control", "write")


@dataclass(frozen=True)
class StageStats:
    """Latency of one stage, s."""

    name: str
    n: int
    mean: float
    median: float
    p95: float
    p99: float
    max: float
    budget: float
    deadline_misses: int

    @property
    def miss_fraction(self) -> float:
        return self.deadline_misses / self.n if self.n else float("nan")

    def as_dict(self) -> dict[str, Any]:
        return {"stage": self.name, "n": self.n, "mean_s": self.mean, "median_s": self.median, "p95_s": self.p95,
                "p99_s": self.p99, "max_s": self.max, "budget_s": self.budget,
                "deadline_misses": self.deadline_misses, "miss_fraction": self.miss_fraction}


def _stage(name: str, x: np.ndarray, budget: float) -> StageStats:
    x = x[np.isfinite(x)]
    if x.size == 0:
        nan = float("nan")
        return StageStats(name, 0, nan, nan, nan, nan, nan, budget, 0)
    p = np.percentile(x, [50, 95, 99])
    return StageStats(name, int(x.size), float(np.mean(x)), float(p[0]), float(p[1]), float(p[2]), float(np.max(x)),
                      budget, int(np.count_nonzero(x > budget)))


#: Other names drivers use for the stages (``<stage>_s``, ``pnp`` for the pose stage).
_ALIASES = {"pnp": "pose", "estimate": "pose", "decode_image": "decode", "record": "write"}


def normalize_stage_columns(columns: Mapping[str, ArrayLike]) -> dict[str, ArrayLike]:
    """Timing columns under stage names: ``detect_s`` → ``detect``, ``pnp_s`` → ``pose``.

    The :data:`STAGES` come first, in pipeline order; other numeric columns (a simulator's
    ``render``) follow under their own names. ``t`` is kept.
    """
    known: dict[str, ArrayLike] = {}
    extra: dict[str, ArrayLike] = {}
    for name in columns:
        key = name[:-2] if name.endswith("_s") else name
        key = _ALIASES.get(key, key)
        values = columns[name]
        if key != "t" and np.asarray(values).dtype.kind not in "fiu":
            continue
        (known if key in STAGES or key == "t" else extra).setdefault(key, values)
    out = {k: known[k] for k in ("t", *STAGES) if k in known}
    out.update(extra)
    return out


def stage_stats(durations: Mapping[str, ArrayLike], budget: float,
                stages: tuple[str, ...] = STAGES) -> list[StageStats]:
    """Per-stage statistics and the ``total`` (sum of the pipeline stages present, per step) against ``budget`` s.

    Stages absent from ``durations`` are skipped; other columns (not ``t``) are reported after the
    pipeline stages but not added to ``total``. A deadline miss is a duration above ``budget``.
    """
    present = [s for s in stages if s in durations]
    extras = [s for s in durations if s not in stages and s != "t"]
    out = [_stage(s, np.asarray(durations[s], dtype=float), budget) for s in present + extras]
    if present:
        total = np.nansum(np.column_stack([np.asarray(durations[s], dtype=float) for s in present]), axis=1)
        out.append(_stage("total", total, budget))
    return out


@dataclass(frozen=True)
class SamplingStats:
    """Regularity of a stamp series."""

    n: int
    rate_hz: float
    nominal_period: float
    dt_mean: float
    dt_min: float
    dt_max: float
    jitter_std: float
    jitter_p99: float
    dropouts: int
    missing_samples: int
    dropout_times: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {"n": self.n, "rate_hz": self.rate_hz, "nominal_period_s": self.nominal_period,
                "dt_mean_s": self.dt_mean, "dt_min_s": self.dt_min, "dt_max_s": self.dt_max,
                "jitter_std_s": self.jitter_std, "jitter_p99_s": self.jitter_p99, "dropouts": self.dropouts,
                "missing_samples": self.missing_samples, "dropout_times_s": list(self.dropout_times)}


def sampling_stats(stamps: ArrayLike, nominal_period: float | None = None, factor: float = 1.5) -> SamplingStats:
    """Rate, jitter and dropouts of a stamp series (s).

    Args:
        stamps: sample times in s.
        nominal_period: the expected period; default the median Δt.
        factor: a gap longer than ``factor`` periods is a dropout.
    """
    t = np.asarray(stamps, dtype=float)
    t = t[np.isfinite(t)]
    nan = float("nan")
    if t.size < 2:
        return SamplingStats(int(t.size), nan, nan, nan, nan, nan, nan, nan, 0, 0, [])
    dt = np.diff(t)
    med = float(np.median(dt))
    period = float(nominal_period) if nominal_period else med
    gaps = np.flatnonzero(dt > factor * period)
    missing = int(np.sum(np.maximum(np.round(dt[gaps] / period) - 1, 0))) if period > 0 else 0
    return SamplingStats(
        n=int(t.size), rate_hz=1.0 / med if med > 0 else nan, nominal_period=period, dt_mean=float(np.mean(dt)),
        dt_min=float(np.min(dt)), dt_max=float(np.max(dt)), jitter_std=float(np.std(dt)),
        jitter_p99=float(np.percentile(np.abs(dt - med), 99)), dropouts=int(gaps.size), missing_samples=missing,
        dropout_times=[float(t[i]) for i in gaps])


@dataclass(frozen=True)
class LatencyStats:
    """``log_time − header_time`` in s."""

    n: int
    mean: float
    median: float
    p95: float
    p99: float
    min: float
    max: float

    def as_dict(self) -> dict[str, Any]:
        return {"n": self.n, "mean_s": self.mean, "median_s": self.median, "p95_s": self.p95, "p99_s": self.p99,
                "min_s": self.min, "max_s": self.max}


def latency_stats(header_time: ArrayLike, log_time: ArrayLike) -> LatencyStats:
    """Statistics of the receive latency ``log_time − header_time`` (both in s)."""
    d = np.asarray(log_time, dtype=float) - np.asarray(header_time, dtype=float)
    d = d[np.isfinite(d)]
    if d.size == 0:
        nan = float("nan")
        return LatencyStats(0, nan, nan, nan, nan, nan, nan)
    p = np.percentile(d, [50, 95, 99])
    return LatencyStats(int(d.size), float(np.mean(d)), float(p[0]), float(p[1]), float(p[2]), float(np.min(d)),
                        float(np.max(d)))


def timing_report(timing: Mapping[str, ArrayLike] | None, timeseries: Mapping[str, ArrayLike] | None,
                  camera_period: float) -> dict[str, Any]:
    """Everything the report's timing section shows, as plain data.

    Args:
        timing: ``timing.parquet`` columns (``t`` and stage durations), or None.
        timeseries: ``timeseries.parquet`` columns (``t``, optional ``log_time``, ``header_time``), or None.
        camera_period: the budget per frame in s (1 / camera rate).
    """
    out: dict[str, Any] = {"budget_s": camera_period}
    if timing is not None:
        timing = normalize_stage_columns(timing)
    if timing is not None and "t" in timing:
        out["stages"] = [s.as_dict() for s in stage_stats(timing, camera_period)]
        out["step_sampling"] = sampling_stats(timing["t"], camera_period).as_dict()
    if timeseries is not None and "t" in timeseries:
        out["control_sampling"] = sampling_stats(timeseries["t"]).as_dict()
        if "header_time" in timeseries:
            out["header_sampling"] = sampling_stats(timeseries["header_time"]).as_dict()
        if "header_time" in timeseries and "log_time" in timeseries:
            out["latency"] = latency_stats(timeseries["header_time"], timeseries["log_time"]).as_dict()
    return out
