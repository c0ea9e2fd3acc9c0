"""The report's figures (matplotlib, headless Agg), one function each, PNG + SVG.

Every function takes run data (see :mod:`uamtool.io.rundir.reader`) or metric results and an
output stem ``figures/<name>``, writes ``<stem>.png`` and ``<stem>.svg`` atomically and returns
both paths. Nothing here re-simulates: the figures come from the run files alone.

What a reader can rely on in every figure:

* one :class:`RunStyle` per run (:func:`run_styles`): the paper's colour of its stack (magenta,
  red, green, blue for stacks 1-4, :data:`STACK_COLORS`), another colour for a run without a
  numbered stack, and a line style of its own when two runs share a stack;
* no series hides another: curves that coincide with an earlier one are drawn on top of it
  dashed or dotted with markers at staggered places, and the axes carry a note naming them;
* a unit on every axis (``[-]`` for a dimensionless value), the same as in the report's tables;
* a title that names the scenario, stack(s) and seed(s) (``title=`` of each function).

* :func:`plot_section6_panel` — paper Fig. 2 (a)–(e): ‖e_p‖, orientation error, ‖e_s‖ with the
  FoV activation band (20 ± 2 cm), ‖e_g‖, normalised joint-limit distance; the four stacks in
  magenta / red / green / blue; dashed vertical lines at the end of the approach phase.
* :func:`plot_section7_panel` — paper Fig. 6 (a)–(e) for a plugging run; the CoG activation band
  (15 ± 2 cm) on (d); dotted vertical line at the end of the approach.
* In both panels (a) and (b) also show the true errors of a simulated run (``true_e_p_norm``,
  ``true_e_o_deg``, docs/design.md) dashed in the run's colour beside its estimated ones; a run
  without them is named on the axes ("no ground truth in a replayed log" for a replay), so an
  absent curve is never silent.
* :func:`plot_object_pose_error` — paper Fig. 5: object position and orientation error of the
  vision estimate against the ground truth over time.
* :func:`plot_error_over_time`, :func:`plot_trajectory_colored_by_error`,
  :func:`plot_error_distributions` — evo-style trajectory-error plots.
* :func:`plot_stage_latency_histogram`, :func:`plot_sampling_regularity` — timing.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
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
    "NO_TRUTH_REPLAY",
    "STACK_COLORS",
    "TRUE_COLUMNS",
    "RunStyle",
    "has_true_errors",
    "no_truth_note",
    "plot_error_distributions",
    "plot_error_over_time",
    "plot_object_pose_error",
    "plot_sampling_regularity",
    "plot_section6_panel",
    "plot_section7_panel",
    "plot_stage_latency_histogram",
    "plot_trajectory_colored_by_error",
    "run_styles",
    "save_figure",
    "true_style",
]

#: Fig. 2 colours: case 1) magenta, 2) red, 3) green, 4) blue.
STACK_COLORS = {"1": "#d62ad6", "2": "#d62728", "3": "#2ca02c", "4": "#1f5fd6"}
#: Colours of runs without a numbered stack (none close to a stack colour), and of pipeline stages.
_CYCLE = ["#ff7f0e", "#8c564b", "#17becf", "#7f7f7f", "#bcbd22", "#9467bd"]
#: Line styles of further runs of one stack, and of curves that coincide with an earlier one.
_STYLES = ["-", "--", ":", "-."]
_MARKERS = ["o", "s", "^", "v", "D"]


@dataclass(frozen=True)
class RunStyle:
    """How one run is drawn in every figure: colour, line style, and its stack."""

    color: str
    ls: str = "-"
    stack: str = ""


def run_styles(runs: Sequence[tuple[str, str]]) -> dict[str, RunStyle]:
    """One style per run label, the same in every figure of a report.

    Args:
        runs: ``(label, stack)`` per run, in report order.

    Returns:
        label -> style: the colour of the stack (:data:`STACK_COLORS`) for stacks 1-4, else the next
        colour of a fixed cycle; the second, third ... run of one stack gets a dashed, dotted ... line.
    """
    out: dict[str, RunStyle] = {}
    per_stack: dict[str, int] = {}
    other = 0
    for label, stack in runs:
        stack = str(stack)
        if stack in STACK_COLORS:
            n = per_stack.get(stack, 0)
            per_stack[stack] = n + 1
            out[label] = RunStyle(STACK_COLORS[stack], _STYLES[n % len(_STYLES)], stack)
        else:
            out[label] = RunStyle(_CYCLE[other % len(_CYCLE)], "-", stack)
            other += 1
    return out


def _style(styles: Mapping[str, RunStyle] | None, label: str, stack: str, k: int) -> RunStyle:
    if styles is not None and label in styles:
        return styles[label]
    if str(stack) in STACK_COLORS:
        return RunStyle(STACK_COLORS[str(stack)], "-", str(stack))
    return RunStyle(_CYCLE[k % len(_CYCLE)], "-", str(stack))


#: Curves closer than this fraction of their range everywhere overlap to the eye.
OVERLAP = 0.01


def _same(a: tuple[Any, Any], b: tuple[Any, Any]) -> int:
    """How two (t, y) curves coincide: 0 not, 1 within :data:`OVERLAP` of their range, 2 identical (1e-9)."""
    ta, ya = np.asarray(a[0], dtype=float), np.asarray(a[1], dtype=float)
    tb, yb = np.asarray(b[0], dtype=float), np.asarray(b[1], dtype=float)
    if len(ta) != len(tb) or len(ya) == 0 or not np.allclose(ta, tb, rtol=0, atol=1e-9):
        return 0
    if not np.array_equal(np.isfinite(ya), np.isfinite(yb)):
        return 0
    fin = np.isfinite(ya)
    if not fin.any():
        return 2
    span = max(float(np.ptp(ya[fin])), float(np.ptp(yb[fin])), 1e-12)
    d = float(np.max(np.abs(ya[fin] - yb[fin])))
    return 2 if d <= 1e-9 * span else (1 if d <= OVERLAP * span else 0)


def draw_curves(ax: Any, curves: Sequence[tuple[str, Any, Any, RunStyle]], lw: float = 1.3,
                legend: bool = False) -> list[list[str]]:
    """Draw ``(label, t, y, style)`` curves so that none hides another.

    A curve that coincides with an earlier one (:func:`_same`: identical, or within :data:`OVERLAP` of
    the range) is drawn above it with the next line style of its group and markers at staggered places,
    each narrower than the one below it, so every colour stays visible; the axes get a note "identical: a = b" (or "overlap within 1 % of
    the range: a ≈ b"). Earlier curves are drawn above later distinct ones (stack 1 on top).

    Returns:
        The notes written on the axes, one per group of coinciding curves.
    """
    groups: list[list[int]] = []
    exact: list[bool] = []
    for i, (_, t, y, _) in enumerate(curves):
        for g_i, g in enumerate(groups):
            how = _same((curves[g[0]][1], curves[g[0]][2]), (t, y))
            if how:
                g.append(i)
                exact[g_i] = exact[g_i] and how == 2
                break
        else:
            groups.append([i])
            exact.append(True)
    n = len(curves)
    for g in groups:
        for pos, i in enumerate(g):
            label, t, y, st = curves[i]
            t = np.asarray(t, dtype=float)
            kw: dict[str, Any] = {}
            if pos > 0:
                step = max(1, len(t) // 12)
                kw = {"marker": _MARKERS[(pos - 1) % len(_MARKERS)], "ms": 4.5, "markevery": (
                    (pos * step) // len(g), step), "markerfacecolor": "none" if pos % 2 else st.color}
            ls = st.ls if pos == 0 else _STYLES[pos % len(_STYLES)]
            width = lw * (1.0 + 0.6 * (len(g) - 1 - pos))  # the first of a group widest, below: a visible rim
            ax.plot(t, y, color=st.color, ls=ls, lw=width, zorder=3 + (n - i) if pos == 0 else 3 + n + pos,
                    label=label if legend else None, **kw)
    notes = [("identical: " + " = ".join(curves[i][0] for i in g)) if ex else
             (f"overlap within {100 * OVERLAP:g} % of the range: " + " \u2248 ".join(curves[i][0] for i in g))
             for g, ex in zip(groups, exact) if len(g) > 1]
    if notes:
        ax.text(0.995, 0.04, "\n".join(notes), transform=ax.transAxes, fontsize=7, ha="right", va="bottom",
                color="0.25", zorder=10, bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.8", "alpha": 0.85})
    return notes


def _title(base: str, title: str | None) -> str:
    return f"{base}\n{title}" if title else base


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


#: Task-panel rows: column, axis label with its unit (the units of the report's task table).
_PANEL = [
    ("e_p_norm", r"$\|e_p\|$ [m]"),
    ("orientation", "orientation error [deg]"),
    ("e_s_norm", r"$\|e_s\|$ [-] (normalised image plane)"),
    ("e_g_norm", r"$\|e_g\|$ [m]"),
    ("joint_limit_distance", "joint-limit distance [-] (of range)"),
]


#: The true counterpart (simulate runs, docs/design.md) of an estimated error column.
TRUE_COLUMNS = {"e_p_norm": "true_e_p_norm", "e_o_deg": "true_e_o_deg"}
#: What a figure says of a run without true errors: a replay has no ground truth to compute them from.
NO_TRUTH_REPLAY = "no ground truth in a replayed log"
NO_TRUTH_OTHER = "no true error in the run files"


def has_true_errors(df: Any, column: str = "e_p_norm") -> bool:
    """Whether a time series holds the true counterpart of ``column`` with at least one value."""
    y = _col(df, TRUE_COLUMNS[column])
    return y is not None and bool(np.isfinite(y).any())


def true_style(st: RunStyle) -> RunStyle:
    """How the true error of a run is drawn: its colour, dashed (dash-dotted if the run itself is dashed)."""
    return RunStyle(st.color, "-." if st.ls == "--" else "--", st.stack)


def no_truth_note(runs: Sequence[Any], column: str = "e_p_norm") -> str:
    """One line per kind of run without true errors (``NO_TRUTH_REPLAY: a, b``), or ``""``."""
    missing = [r for r in runs if not has_true_errors(r.timeseries, column)]
    replays = [r.label for r in missing if (r.manifest or {}).get("kind") == "replay"]
    others = [r.label for r in missing if (r.manifest or {}).get("kind") != "replay"]
    return "\n".join(f"{what}: {', '.join(labels)}" for what, labels in ((NO_TRUTH_REPLAY, replays),
                                                                          (NO_TRUTH_OTHER, others)) if labels)


def _task_panel(runs: Sequence[Any], stem: str | Path, band_row: int, band: tuple[float, float] | None,
                title: str, vline: str, band_label: str, styles: Mapping[str, RunStyle] | None) -> list[Path]:
    fig, axes = plt.subplots(len(_PANEL), 1, figsize=(8, 10.5), sharex=True)
    styles = styles or run_styles([(r.label, r.stack) for r in runs])
    labels = [ylabel for _, ylabel in _PANEL]
    # orientation in degrees when every run has it; else the dimensionless ||e_o|| for all (one unit per axis)
    orientation = "e_o_deg" if all("e_o_deg" in r.timeseries.columns for r in runs) else "e_o_norm"
    if orientation == "e_o_norm":
        labels[1] = r"$\|e_o\|$ [-]"
    any_truth = False
    for row, (name, _ylabel) in enumerate(_PANEL):
        curves = []
        column = orientation if name == "orientation" else name
        for k, run in enumerate(runs):
            df = run.timeseries
            y = _col(df, column)
            st = _style(styles, run.label, run.stack, k)
            if y is not None:
                curves.append((run.label, np.asarray(df["t"], dtype=float), y, st))
            if column in TRUE_COLUMNS and has_true_errors(df, column):
                curves.append((f"{run.label} true", np.asarray(df["t"], dtype=float), _col(df, TRUE_COLUMNS[column]),
                               true_style(st)))
                any_truth = True
        draw_curves(axes[row], curves, legend=row == 0)
        if column in TRUE_COLUMNS:
            note = no_truth_note(runs, column)
            if note:
                axes[row].text(0.005, 0.04, note + " (true error not drawn)", transform=axes[row].transAxes,
                               fontsize=7, ha="left", va="bottom", color="0.25", zorder=10,
                               bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.8", "alpha": 0.85})
    if any_truth:
        axes[0].set_title("dashed, in each run's colour: the true error (simulator state)", fontsize=8, loc="left")
    for k, run in enumerate(runs):
        end = approach_end(run.timeseries)
        if end is not None:
            st = _style(styles, run.label, run.stack, k)
            for ax in axes:
                ax.axvline(end, color=st.color, ls=vline, lw=1.0, zorder=2)
    if band is not None:
        ax = axes[band_row]
        ax.axhspan(band[0], band[1], color="0.6", alpha=0.3, lw=0, label=band_label, zorder=1)
        for b in band:
            ax.axhline(b, color="0.35", ls="--", lw=0.8, zorder=1)
        ax.legend(loc="upper right", fontsize=8)
    for row, ylabel in enumerate(labels):
        axes[row].set_ylabel(ylabel, fontsize=8)
        axes[row].grid(True, alpha=0.3)
        axes[row].text(0.005, 0.92, f"({'abcde'[row]})", transform=axes[row].transAxes, fontsize=9, va="top")
    axes[-1].set_ylim(0, 0.55)
    axes[-1].set_xlabel("t [s]")
    if runs:
        axes[0].legend(loc="upper right", fontsize=8, ncol=min(4, len(runs)))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_section6_panel(runs: Sequence[Any], stem: str | Path, fov_band: tuple[float, float] | None = None, *,
                        styles: Mapping[str, RunStyle] | None = None, title: str | None = None) -> list[Path]:
    """Paper Fig. 2 (a)–(e) for the grasping runs (the four stacks overlaid).

    Args:
        fov_band: the FoV task's deactivation/activation thresholds (default from the manifest).
        styles: label -> style (:func:`run_styles`), shared by every figure of a report.
        title: second title line (scenario, stacks, seed).
    """
    if fov_band is None:
        fov_band = _task_band(runs[0].manifest, "fov", (0.18, 0.22)) if runs else (0.18, 0.22)
    return _task_panel(runs, stem, 2, fov_band, _title("Section VI grasping: task errors (paper Fig. 2 a-e)", title),
                       "--", f"FoV activation band {fov_band[0]:.2f}-{fov_band[1]:.2f} [-]", styles)


def plot_section7_panel(runs: Sequence[Any], stem: str | Path, cog_band: tuple[float, float] | None = None, *,
                        styles: Mapping[str, RunStyle] | None = None, title: str | None = None) -> list[Path]:
    """Paper Fig. 6 (a)–(e) for plugging runs: the CoG activation band on (d), dotted approach end."""
    if cog_band is None:
        cog_band = _task_band(runs[0].manifest, "cog", (0.13, 0.17)) if runs else (0.13, 0.17)
    return _task_panel(runs, stem, 3, cog_band, _title("Section VII plugging: task errors (paper Fig. 6 a-e)", title),
                       ":", f"CoG activation band {cog_band[0]:.2f}-{cog_band[1]:.2f} m", styles)


def plot_object_pose_error(series: Sequence[tuple[str, str, Any, Any, Any]], stem: str | Path, *,
                           styles: Mapping[str, RunStyle] | None = None, title: str | None = None,
                           obj: str | None = None) -> list[Path]:
    """Paper Fig. 5: ‖p_est − p_gt‖ in cm (a) and the rotation angle of ``R_est^T R_gt`` in deg (b).

    Args:
        series: ``(label, stack, t, position_error_m, orientation_error_deg)`` per run.
        obj: the object, when the figure is of one object of several (the plugging base, the carried bar).
    """
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.8), sharex=True)
    pos, ang = [], []
    for k, (label, stack, t, ep, eo) in enumerate(series):
        st = _style(styles, label, stack, k)
        pos.append((label, np.asarray(t, dtype=float), np.asarray(ep, dtype=float) * 100.0, st))
        ang.append((label, np.asarray(t, dtype=float), np.asarray(eo, dtype=float), st))
    draw_curves(axes[0], pos, lw=1.1, legend=True)
    draw_curves(axes[1], ang, lw=1.1)
    axes[0].set_ylabel("position error [cm]")
    axes[1].set_ylabel("orientation error [deg]")
    axes[1].set_xlabel("t [s]")
    for ax, tag in zip(axes, "ab"):
        ax.grid(True, alpha=0.3)
        ax.text(0.005, 0.92, f"({tag})", transform=ax.transAxes, fontsize=9, va="top")
    if series:
        axes[0].legend(loc="upper right", fontsize=8, ncol=min(4, len(series)))
    what = "Object pose estimate vs ground truth" + (f": {obj}" if obj else "")
    fig.suptitle(_title(f"{what} (paper Fig. 5)", title), fontsize=10)
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_error_over_time(series: Sequence[tuple[str, Any, Any, Mapping[str, float]]], stem: str | Path,
                         ylabel: str = "position error [cm]", *, scale: float = 100.0, unit: str = "cm",
                         styles: Mapping[str, RunStyle] | None = None, title: str | None = None) -> list[Path]:
    """Error vs time per run with its rmse / median (evo ``plot raw``).

    Args:
        series: ``(label, t, error, stats)`` per run, error and stats in SI units.
        scale, unit: the plotted values are ``scale * error`` in ``unit`` (default: m -> cm).
    """
    fig, ax = plt.subplots(figsize=(8, 3.8))
    curves = []
    for k, (label, t, err, stats) in enumerate(series):
        st = _style(styles, label, "", k)
        curves.append((f"{label} (rmse {stats['rmse'] * scale:.3g} {unit})", np.asarray(t, dtype=float),
                       np.asarray(err, dtype=float) * scale, st))
        ax.axhline(stats["rmse"] * scale, color=st.color, ls="--", lw=0.8, zorder=2)
        ax.axhline(stats["median"] * scale, color=st.color, ls=":", lw=0.8, zorder=2)
    draw_curves(ax, curves, lw=1.0, legend=True)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    fig.suptitle(_title("Pose error over time (dashed: rmse, dotted: median)", title), fontsize=10)
    if series:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_trajectory_colored_by_error(series: Sequence[tuple[str, Any, Any]], stem: str | Path,
                                     unit: str = "cm", scale: float = 100.0, *,
                                     styles: Mapping[str, RunStyle] | None = None,
                                     title: str | None = None) -> list[Path]:
    """x-y trajectories (m) coloured by their pose error, one subplot per run (evo ``plot map``).

    Only meaningful for an object that moves (the report leaves it out for a static one).

    Args:
        series: ``(label, positions (n, 3) in m, error (n,) in m)`` per run; the colour bar shows
            ``scale * error`` in ``unit``.
    """
    n = max(1, len(series))
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.0 * rows), squeeze=False)
    for k, (label, pos, err) in enumerate(series):
        ax = axes[k // cols][k % cols]
        pos = np.asarray(pos)
        st = _style(styles, label, "", k)
        sc = ax.scatter(pos[:, 0], pos[:, 1], c=np.asarray(err) * scale, s=6, cmap="viridis", rasterized=True)
        ax.plot(pos[:, 0], pos[:, 1], color=st.color, lw=0.6, zorder=0)
        fig.colorbar(sc, ax=ax, label=f"error [{unit}]")
        ax.set_title(label, fontsize=9, color=st.color)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(axis="x", labelrotation=30)
    for k in range(len(series), rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.suptitle(_title("Trajectory coloured by pose error", title), fontsize=10)
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_error_distributions(errors: Mapping[str, Any], stem: str | Path, ylabel: str = "position error [cm]", *,
                             scale: float = 100.0, styles: Mapping[str, RunStyle] | None = None,
                             title: str | None = None) -> list[Path]:
    """Box plot and violin plot of the error of each run side by side (evo_res), each in its run's colour.

    Args:
        errors: label -> errors in SI units; drawn as ``scale * error`` (default m -> cm).
    """
    labels = list(errors)
    data = [np.asarray(errors[k], dtype=float) * scale for k in labels]
    colors = [_style(styles, lab, "", k).color for k, lab in enumerate(labels)]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 4.0), sharey=True)
    if data:
        box = a.boxplot(data, tick_labels=labels, showfliers=True, patch_artist=True)
        for patch, c in zip(box["boxes"], colors):
            patch.set_facecolor(c)
            patch.set_alpha(0.45)
            patch.set_edgecolor(c)
        for med, c in zip(box["medians"], colors):
            med.set_color(c)
        vio = b.violinplot(data, showmedians=True)
        for body, c in zip(vio["bodies"], colors):
            body.set_facecolor(c)
            body.set_edgecolor(c)
            body.set_alpha(0.5)
        b.set_xticks(range(1, len(labels) + 1), labels)
        for ax in (a, b):
            for tick, c in zip(ax.get_xticklabels(), colors):
                tick.set_color(c)
    a.set_ylabel(ylabel)  # the x axes are categorical: one tick per run, named and coloured as the run
    a.set_title("box")
    b.set_title("violin")
    for ax in (a, b):
        ax.grid(True, alpha=0.3)
        ax.tick_params(axis="x", labelrotation=20)
    fig.suptitle(_title("Pose error across runs", title), fontsize=10)
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_stage_latency_histogram(stages: Sequence[tuple[str, Mapping[str, Any]]], budget: float,
                                 stem: str | Path, *, styles: Mapping[str, RunStyle] | None = None,
                                 title: str | None = None) -> list[Path]:
    """Per-stage latency histograms (ms) against the camera-period budget, one subplot per run.

    The stages have one colour each (the same in every subplot); each subplot's title is in its run's colour.

    Args:
        stages: ``(label, {stage: durations_s})`` per run.
        budget: the camera period in s (drawn as a red vertical line).
    """
    n = max(1, len(stages))
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.6 * n + 0.4), squeeze=False)
    names = list(dict.fromkeys(name for _, cols in stages for name in cols))
    for k, (label, cols) in enumerate(stages):
        ax = axes[k][0]
        allv = [np.asarray(v, dtype=float) * 1e3 for v in cols.values()]
        allv = [v[np.isfinite(v) & (v > 0)] for v in allv]
        finite = np.concatenate(allv) if allv else np.array([])
        if finite.size:
            lo = max(finite.min(), 1e-3)
            hi = max(finite.max(), budget * 1e3) * 1.2
            bins = np.geomspace(lo, hi, 40)
            for name, v in zip(cols, allv):
                if v.size:
                    ax.hist(v, bins=bins, histtype="step", lw=1.3, color=_CYCLE[names.index(name) % len(_CYCLE)],
                            label=name)
            ax.set_xscale("log")
        ax.axvline(budget * 1e3, color="red", lw=1.2, label=f"budget {budget * 1e3:.0f} ms")
        ax.set_ylabel("count [frames]")
        ax.set_title(label, fontsize=9, color=_style(styles, label, "", k).color)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=3)
        ax.set_xlabel("stage latency [ms]")
    fig.suptitle(_title("Pipeline stage latency", title), fontsize=10)
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_sampling_regularity(series: Sequence[tuple[str, Any, float]], stem: str | Path,
                             factor: float = 1.5, *, styles: Mapping[str, RunStyle] | None = None,
                             title: str | None = None) -> list[Path]:
    """Δt between samples over time, dropouts (Δt > factor · period) marked by black crosses (Flight Review).

    Args:
        series: ``(label, stamps_s, nominal_period_s)`` per run.
    """
    n = max(1, len(series))
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.3 * n + 0.4), squeeze=False)
    for k, (label, t, period) in enumerate(series):
        ax = axes[k][0]
        st = _style(styles, label, "", k)
        t = np.asarray(t, dtype=float)
        if t.size >= 2:
            dt = np.diff(t) * 1e3
            ax.plot(t[1:], dt, lw=0.9, color=st.color, ls=st.ls)
            bad = dt > factor * period * 1e3
            ax.plot(t[1:][bad], dt[bad], "x", color="black", ms=6, label=f"dropouts ({int(bad.sum())})")
        ax.axhline(period * 1e3, color="0.3", ls="--", lw=0.8, label=f"period {period * 1e3:.1f} ms")
        top = max(2.0 * period, float(np.max(np.diff(t))) * 1.1 if t.size >= 2 else 0.0) * 1e3
        ax.set_ylim(0.0, top)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.set_ylabel("Δt [ms]")
        ax.set_title(label, fontsize=9, color=st.color)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_xlabel("t [s]")
    fig.suptitle(_title("Sampling regularity of the control steps", title), fontsize=10)
    fig.tight_layout()
    return save_figure(fig, stem)
