"""The report's figures (matplotlib, headless Agg), one function each, PNG + SVG.

Every function takes run data (see :mod:`uamtool.report.run_dir`) or metric results and an
output stem ``figures/<name>``, writes ``<stem>.png`` and ``<stem>.svg`` atomically and returns
both paths. Nothing here re-simulates: the figures come from the run files alone.

* :func:`plot_section6_panel` — paper Fig. 2 (a)–(e): ‖e_p‖, orientation error, ‖e_s‖ with the
  FoV activation band (20 ± 2 cm), ‖e_g‖, normalised joint-limit distance; the four stacks in
  magenta / red / green / blue; dashed vertical lines at the end of the approach phase.
* :func:`plot_section7_panel` — paper Fig. 6 (a)–(e) for a plugging run; the CoG activation band
  (15 ± 2 cm) on (d); dotted vertical line at the end of the approach.
* :func:`plot_object_pose_error` — paper Fig. 5: object position and orientation error of the
  vision estimate against the ground truth over time.
* :func:`plot_error_over_time`, :func:`plot_trajectory_colored_by_error`,
  :func:`plot_error_distributions` — evo-style trajectory-error plots.
* :func:`plot_stage_latency_histogram`, :func:`plot_sampling_regularity` — timing.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
logging.getLogger("matplotlib").setLevel(logging.WARNING)  # no font-cache chatter on the CLI's stderr

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from uamtool.io.files import atomic_path  # noqa: E402

__all__ = [
    "STACK_COLORS",
    "plot_error_distributions",
    "plot_error_over_time",
    "plot_object_pose_error",
    "plot_sampling_regularity",
    "plot_section6_panel",
    "plot_section7_panel",
    "plot_stage_latency_histogram",
    "plot_trajectory_colored_by_error",
    "save_figure",
]

#: Fig. 2 colours: case 1) magenta, 2) red, 3) green, 4) blue.
STACK_COLORS = {"1": "#d62ad6", "2": "#d62728", "3": "#2ca02c", "4": "#1f5fd6"}
_CYCLE = ["#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#17becf", "#7f7f7f", "#bcbd22"]


def save_figure(fig: Figure, stem: str | Path, dpi: int = 110) -> list[Path]:
    """Write ``<stem>.png`` and ``<stem>.svg`` atomically and close the figure."""
    stem = Path(stem)
    out = []
    try:
        for ext in ("png", "svg"):
            path = stem.with_name(stem.name + "." + ext)
            with atomic_path(path) as tmp:
                fig.savefig(tmp, format=ext, dpi=dpi, metadata=_metadata(ext))
            out.append(path)
    finally:
        plt.close(fig)
    return out


def _metadata(ext: str) -> dict[str, Any]:
    # No creation dates, so the same run gives byte-identical figures.
    return {"Date": None} if ext == "svg" else {"Software": "uamtool"}


def _color(label: str, stack: str, k: int) -> str:
    return STACK_COLORS.get(str(stack), _CYCLE[k % len(_CYCLE)])


def _col(df: Any, name: str) -> np.ndarray | None:
    if name in df.columns:
        return np.asarray(df[name], dtype=float)
    return None


def approach_end(df: Any) -> float | None:
    """Time the phase leaves ``approach`` (None if it never does)."""
    if "phase" not in df.columns or "t" not in df.columns:
        return None
    phase = list(df["phase"])
    t = np.asarray(df["t"], dtype=float)
    for k in range(1, len(phase)):
        if phase[k - 1] == "approach" and phase[k] != "approach":
            return float(t[k])
    return None


def _task_band(manifest: Mapping[str, Any], task: str, default: tuple[float, float]) -> tuple[float, float]:
    """Deactivation/activation thresholds of a task from the manifest config, else ``default``.

    Understands ``<task>_off``/``<task>_on`` (the scenario's controller section) and
    ``tasks.<task>.{threshold, hysteresis}``, at any depth of ``config``.
    """
    from uamtool.io.rundir.reader import find_config

    try:
        on, off = find_config(manifest, f"{task}_on"), find_config(manifest, f"{task}_off")
        if on is not None and off is not None:
            return min(float(on), float(off)), max(float(on), float(off))
        tasks = find_config(manifest, "tasks")
        node = tasks.get(task) if isinstance(tasks, dict) else None
        if isinstance(node, dict) and "threshold" in node and "hysteresis" in node:
            thr, hyst = float(node["threshold"]), float(node["hysteresis"])
            return thr - hyst, thr + hyst
    except (TypeError, ValueError):
        pass
    return default


_PANEL = [
    ("e_p_norm", r"$\|e_p\|$ [m]"),
    ("orientation", "orientation error [deg]"),
    ("e_s_norm", r"$\|e_s\|$"),
    ("e_g_norm", r"$\|e_g\|$ [m]"),
    ("joint_limit_distance", "joint-limit dist. [-]"),
]


def _task_panel(runs: Sequence[Any], stem: str | Path, band_row: int, band: tuple[float, float] | None,
                title: str, vline: str, band_label: str) -> list[Path]:
    fig, axes = plt.subplots(len(_PANEL), 1, figsize=(8, 10), sharex=True)
    for k, run in enumerate(runs):
        df = run.timeseries
        t = np.asarray(df["t"], dtype=float)
        color = _color(run.label, run.stack, k)
        end = approach_end(df)
        for row, (name, _ylabel) in enumerate(_PANEL):
            ax = axes[row]
            y = _col(df, "e_o_deg") if name == "orientation" else _col(df, name)
            if y is None and name == "orientation":
                y = _col(df, "e_o_norm")
            if y is not None:
                ax.plot(t, y, color=color, lw=1.3, label=f"stack {run.stack}" if row == 0 else None)
            if end is not None:
                ax.axvline(end, color=color, ls=vline, lw=1.0)
    if band is not None:
        ax = axes[band_row]
        ax.axhspan(band[0], band[1], color="0.6", alpha=0.3, lw=0, label=band_label)
        for b in band:
            ax.axhline(b, color="0.35", ls="--", lw=0.8)
        ax.legend(loc="upper right", fontsize=8)
    for row, (_name, ylabel) in enumerate(_PANEL):
        axes[row].set_ylabel(ylabel)
        axes[row].grid(True, alpha=0.3)
        axes[row].text(0.005, 0.92, f"({'abcde'[row]})", transform=axes[row].transAxes, fontsize=9, va="top")
    axes[-1].set_ylim(0, 0.55)
    axes[-1].set_xlabel("t [s]")
    if runs:
        axes[0].legend(loc="upper right", fontsize=8, ncol=min(4, len(runs)))
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_section6_panel(runs: Sequence[Any], stem: str | Path,
                        fov_band: tuple[float, float] | None = None) -> list[Path]:
    """Paper Fig. 2 (a)–(e) for the grasping runs (the four stacks overlaid)."""
    if fov_band is None:
        fov_band = _task_band(runs[0].manifest, "fov", (0.18, 0.22)) if runs else (0.18, 0.22)
    return _task_panel(runs, stem, 2, fov_band, "Section VI: grasping, task errors per stack (Fig. 2 a-e)", "--",
                       f"FoV activation band {fov_band[0]:.2f}-{fov_band[1]:.2f}")


def plot_section7_panel(runs: Sequence[Any], stem: str | Path,
                        cog_band: tuple[float, float] | None = None) -> list[Path]:
    """Paper Fig. 6 (a)–(e) for a plugging run."""
    if cog_band is None:
        cog_band = _task_band(runs[0].manifest, "cog", (0.13, 0.17)) if runs else (0.13, 0.17)
    return _task_panel(runs, stem, 3, cog_band, "Section VII: plugging, task errors (Fig. 6 a-e)", ":",
                       f"CoG activation band {cog_band[0]:.2f}-{cog_band[1]:.2f} m")


def plot_object_pose_error(series: Sequence[tuple[str, str, Any, Any, Any]], stem: str | Path) -> list[Path]:
    """Paper Fig. 5: ‖p_est − p_gt‖ (a) and the rotation angle of ``R_est^T R_gt`` (b) over time.

    Args:
        series: ``(label, stack, t, position_error_m, orientation_error_deg)`` per run.
    """
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for k, (label, stack, t, ep, eo) in enumerate(series):
        c = _color(label, stack, k)
        axes[0].plot(t, np.asarray(ep) * 100.0, color=c, lw=1.1, label=label)
        axes[1].plot(t, eo, color=c, lw=1.1)
    axes[0].set_ylabel("position error [cm]")
    axes[1].set_ylabel("orientation error [deg]")
    axes[1].set_xlabel("t [s]")
    for ax, tag in zip(axes, "ab"):
        ax.grid(True, alpha=0.3)
        ax.text(0.005, 0.92, f"({tag})", transform=ax.transAxes, fontsize=9, va="top")
    if series:
        axes[0].legend(loc="upper right", fontsize=8, ncol=min(4, len(series)))
    fig.suptitle("Object pose estimate vs ground truth (Fig. 5)")
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_error_over_time(series: Sequence[tuple[str, Any, Any, Mapping[str, float]]], stem: str | Path,
                         ylabel: str = "APE [m]") -> list[Path]:
    """Error vs time per run with its rmse / median / mean (evo ``plot raw``)."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for k, (label, t, err, stats) in enumerate(series):
        c = _CYCLE[k % len(_CYCLE)]
        ax.plot(t, err, color=c, lw=1.0, label=f"{label} (rmse {stats['rmse']:.4g})")
        ax.axhline(stats["rmse"], color=c, ls="--", lw=0.8)
        ax.axhline(stats["median"], color=c, ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.set_title("Pose error over time (dashed: rmse, dotted: median)")
    if series:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_trajectory_colored_by_error(series: Sequence[tuple[str, Any, Any]], stem: str | Path,
                                     unit: str = "m") -> list[Path]:
    """x-y trajectories (m) coloured by their pose error, one subplot per run (evo ``plot map``).

    Args:
        series: ``(label, positions (n, 3), error (n,))`` per run.
    """
    n = max(1, len(series))
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.0 * rows), squeeze=False)
    for k, (label, pos, err) in enumerate(series):
        ax = axes[k // cols][k % cols]
        pos = np.asarray(pos)
        sc = ax.scatter(pos[:, 0], pos[:, 1], c=err, s=6, cmap="viridis", rasterized=True)
        ax.plot(pos[:, 0], pos[:, 1], color="0.7", lw=0.5, zorder=0)
        fig.colorbar(sc, ax=ax, label=f"error [{unit}]")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(axis="x", labelrotation=30)
    for k in range(len(series), rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle("Trajectory coloured by pose error")
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_error_distributions(errors: Mapping[str, Any], stem: str | Path, ylabel: str = "APE [m]") -> list[Path]:
    """Box plot and violin plot of the error of each run side by side (evo_res)."""
    labels = list(errors)
    data = [np.asarray(errors[k], dtype=float) for k in labels]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.8), sharey=True)
    if data:
        a.boxplot(data, tick_labels=labels, showfliers=True)
        b.violinplot(data, showmedians=True)
        b.set_xticks(range(1, len(labels) + 1), labels)
    a.set_ylabel(ylabel)
    a.set_title("box")
    b.set_title("violin")
    for ax in (a, b):
        ax.grid(True, alpha=0.3)
        ax.tick_params(axis="x", labelrotation=20)
    fig.suptitle("Pose error across runs")
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_stage_latency_histogram(stages: Sequence[tuple[str, Mapping[str, Any]]], budget: float,
                                 stem: str | Path) -> list[Path]:
    """Per-stage latency histograms (ms) against the camera-period budget, one subplot per run.

    Args:
        stages: ``(label, {stage: durations_s})`` per run.
        budget: the camera period in s (drawn as a red vertical line).
    """
    n = max(1, len(stages))
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.6 * n), squeeze=False)
    for k, (label, cols) in enumerate(stages):
        ax = axes[k][0]
        allv = [np.asarray(v, dtype=float) * 1e3 for v in cols.values()]
        allv = [v[np.isfinite(v) & (v > 0)] for v in allv]
        finite = np.concatenate(allv) if allv else np.array([])
        if finite.size:
            lo = max(finite.min(), 1e-3)
            hi = max(finite.max(), budget * 1e3) * 1.2
            bins = np.geomspace(lo, hi, 40)
            for j, (name, v) in enumerate(zip(cols, allv)):
                if v.size:
                    ax.hist(v, bins=bins, histtype="step", lw=1.3, color=_CYCLE[j % len(_CYCLE)], label=name)
            ax.set_xscale("log")
        ax.axvline(budget * 1e3, color="red", lw=1.2, label=f"budget {budget * 1e3:.0f} ms")
        ax.set_ylabel("count")
        ax.set_title(label, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=3)
    axes[-1][0].set_xlabel("stage latency [ms]")
    fig.suptitle("Pipeline stage latency")
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_sampling_regularity(series: Sequence[tuple[str, Any, float]], stem: str | Path,
                             factor: float = 1.5) -> list[Path]:
    """Δt between samples over time, dropouts (Δt > factor · period) marked in red (Flight Review).

    Args:
        series: ``(label, stamps_s, nominal_period_s)`` per run.
    """
    n = max(1, len(series))
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.3 * n), squeeze=False)
    for k, (label, t, period) in enumerate(series):
        ax = axes[k][0]
        t = np.asarray(t, dtype=float)
        if t.size >= 2:
            dt = np.diff(t) * 1e3
            ax.plot(t[1:], dt, lw=0.8, color=_CYCLE[0])
            bad = dt > factor * period * 1e3
            ax.plot(t[1:][bad], dt[bad], "x", color="red", ms=6, label=f"dropouts ({int(bad.sum())})")
        ax.axhline(period * 1e3, color="0.3", ls="--", lw=0.8, label=f"period {period * 1e3:.1f} ms")
        top = max(2.0 * period, float(np.max(np.diff(t))) * 1.1 if t.size >= 2 else 0.0) * 1e3
        ax.set_ylim(0.0, top)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.set_ylabel("Δt [ms]")
        ax.set_title(label, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1][0].set_xlabel("t [s]")
    fig.suptitle("Sampling regularity of the control steps")
    fig.tight_layout()
    return save_figure(fig, stem)
