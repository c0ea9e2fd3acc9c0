"""``uamtool report BATCH_FOLDER``: compare the jobs of a ``uamtool batch`` folder.

A batch folder (``manifest.json`` with ``"kind": "batch"``) lists its complete replay and
simulate runs, which :func:`uamtool.report.html.build_report` reports as usual; this module adds
a *Batch comparison* section built from the batch's ``summary.parquet`` (one row per job):

* a table of the jobs by status, with the reasons of the failed ones;
* :func:`plot_metric_distributions`: box and violin plots of each metric across the seeds of
  each configuration (the jobs that differ only in ``seed``);
* :func:`plot_metric_vs_parameter`: each metric against each numeric swept parameter, every job
  a point and the mean over seeds a line.

The simulated jobs' final true errors (``final_true_e_p_norm``, ``final_true_e_o_deg`` of the
summary: the last ``true_e_*`` of each job's time series, docs/design.md) are compared beside the
estimated ones.

A batch folder without such runs (only calibration checks) gets a page with this section alone.
"""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uamtool.io.files import atomic_write
from uamtool.io.rundir import output_folder

__all__ = ["METRICS", "batch_section", "build_report", "is_batch_folder", "parameter_label",
           "plot_metric_distributions", "plot_metric_vs_parameter"]

#: Summary columns compared across jobs (those with values are drawn), with their axis labels.
METRICS = {
    "final_e_p_norm": "final ‖e_p‖ [m]",
    "final_e_o_deg": "final e_o [deg]",
    "final_true_e_p_norm": "final true ‖e_p‖ [m]",
    "final_true_e_o_deg": "final true e_o [deg]",
    "t_converge_s": "‖e_p‖ < 2 cm from [s]",
    "pose_rmse_m": "object pose RMSE [m]",
    "pose_rmse_deg": "object pose RMSE [deg]",
    "timing_total_p95_ms": "pipeline p95 [ms]",
    "calib_rot_deg": "calibration rotation [deg]",
    "calib_trans_mm": "calibration translation [mm]",
    "calib_reproj_px": "reprojection with stored [px]",
}


#: Name endings of swept parameters and their units (a parameter without one is labelled as the batch file gives it).
_SUFFIX_UNITS = {"_px": "px", "_m": "m", "_mm": "mm", "_cm": "cm", "_deg": "deg", "_rad": "rad", "_s": "s",
                 "_ms": "ms", "_hz": "Hz", "_kg": "kg"}


def parameter_label(param: str) -> str:
    """Axis label of a swept parameter: its name, with the unit its name ends in (``noise_px`` -> ``[px]``),
    else ``[as in the batch file]``."""
    name = param.removeprefix("param.")
    for suffix, unit in _SUFFIX_UNITS.items():
        if name.lower().endswith(suffix):
            return f"{name} [{unit}]"
    return f"{name} [as in the batch file]"


def is_batch_folder(path: str | Path) -> bool:
    """Whether ``path`` is a ``uamtool batch`` output folder."""
    mp = Path(path) / "manifest.json"
    try:
        doc = json.loads(mp.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return False
    return isinstance(doc, dict) and doc.get("kind") == "batch"


def _config_label(row: Any, params: Sequence[str]) -> str:
    parts = [f"{p.removeprefix('param.').rsplit('.', 1)[-1]}={_short(row[p])}" for p in params
             if p in row and not _na(row[p])]
    return ", ".join(parts) or str(row["kind"])


def _short(v: Any) -> str:
    return f"{v:g}" if isinstance(v, (float, np.floating)) else str(v)


def _na(v: Any) -> bool:
    try:
        import pandas as pd

        return bool(pd.isna(v))
    except (TypeError, ValueError):
        return False


def _metrics(df: Any) -> list[str]:
    return [m for m in METRICS if m in df.columns and df[m].notna().any()]


def plot_metric_distributions(df: Any, stem: str | Path) -> list[Path]:
    """Box (left) and violin (right) plots of each metric per configuration, across its seeds."""
    import matplotlib.pyplot as plt

    from uamtool.report.figures import save_figure

    params = [c for c in df.columns if c.startswith("param.") and c != "param.seed"]
    ok = df[df["status"] == "complete"].copy()
    ok["_config"] = [_config_label(r, params) for _, r in ok.iterrows()]
    configs = list(dict.fromkeys(ok["_config"]))
    metrics = _metrics(ok)
    fig, axes = plt.subplots(max(len(metrics), 1), 2, figsize=(10, 2.6 * max(len(metrics), 1) + 0.6), squeeze=False)
    for row, m in zip(axes, metrics):
        data = [ok.loc[ok["_config"] == c, m].dropna().to_numpy(dtype=float) for c in configs]
        keep = [(c, d) for c, d in zip(configs, data) if d.size]
        labels, data = [c for c, _ in keep], [d for _, d in keep]
        if data:
            row[0].boxplot(data, tick_labels=labels, showfliers=True)
            row[1].violinplot(data, showmedians=True)
            row[1].set_xticks(range(1, len(labels) + 1), labels)
        row[0].set_ylabel(METRICS[m])
        for ax in row:
            ax.grid(True, alpha=0.3)
            ax.tick_params(axis="x", labelrotation=20, labelsize=7)
    axes[0][0].set_title("box")
    axes[0][1].set_title("violin")
    n_seeds = ok.groupby("_config").size().max() if len(ok) else 0
    fig.suptitle(f"Metrics across seeds ({len(configs)} configuration(s), up to {n_seeds} job(s) each)")
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_metric_vs_parameter(df: Any, param: str, stem: str | Path) -> list[Path]:
    """Each metric against the swept parameter ``param``: the jobs as points, the mean over seeds as a line."""
    import matplotlib.pyplot as plt

    from uamtool.report.figures import save_figure

    ok = df[(df["status"] == "complete") & df[param].notna()]
    metrics = _metrics(ok)
    fig, axes = plt.subplots(1, max(len(metrics), 1), figsize=(3.4 * max(len(metrics), 1) + 0.6, 3.2), squeeze=False)
    x = ok[param].to_numpy(dtype=float)
    for ax, m in zip(axes[0], metrics):
        y = ok[m].to_numpy(dtype=float)
        ax.plot(x, y, "o", alpha=0.5, ms=4, label="jobs")
        xs = np.unique(x[np.isfinite(x)])
        means = [np.nanmean(y[x == v]) if np.isfinite(y[x == v]).any() else np.nan for v in xs]
        ax.plot(xs, means, "-", lw=1.8, label="mean over seeds")
        ax.set_xlabel(parameter_label(param))
        ax.set_ylabel(METRICS[m])
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"Metrics vs {param.removeprefix('param.')}")
    fig.tight_layout()
    return save_figure(fig, stem)


def batch_section(batch_dir: str | Path, fig_dir: str | Path) -> tuple[str, list[Path], dict[str, Any]]:
    """The HTML of the batch comparison of ``batch_dir``, its figures and a summary document."""
    import pandas as pd

    from uamtool.errors import InputError
    from uamtool.report.html import figure_html, html_table

    batch_dir, fig_dir = Path(batch_dir), Path(fig_dir)
    path = batch_dir / "summary.parquet"
    try:
        df = pd.read_parquet(path)
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise InputError(f"{path}: cannot read the batch summary ({type(exc).__name__}: {exc}); "
                         "re-run the batch to rewrite it") from None
    name = batch_dir.name
    counts = df["status"].value_counts().to_dict()
    parts = [f"<h2 id='batch-{html.escape(name)}'>Batch comparison: {html.escape(name)}</h2>",
             f"<p>{len(df)} jobs: " + ", ".join(f"{n} {html.escape(str(k))}" for k, n in sorted(counts.items()))
             + f" (<code>{html.escape(str(path))}</code>)</p>"]
    params = [c for c in df.columns if c.startswith("param.")]
    metrics = _metrics(df)
    rows = [[r["job"], r["kind"], r["status"], *(r[p] for p in params), *(r[m] for m in metrics),
             r["reason"] if isinstance(r["reason"], str) else None] for _, r in df.iterrows()]
    parts.append(html_table(["job", "kind", "status", *(p.removeprefix("param.") for p in params),
                         *(METRICS[m] for m in metrics), "reason"], rows, "batch"))
    figs: list[Path] = []
    if metrics and (df["status"] == "complete").any():
        p = plot_metric_distributions(df, fig_dir / f"batch_{name}_distributions")
        figs += p
        parts.append(figure_html(p[0], "Metrics of the jobs per configuration across seeds (box, violin)"))
        for param in params:
            if param == "param.seed" or not pd.api.types.is_numeric_dtype(df[param]):
                continue
            if df[param].nunique() < 2:
                continue
            p = plot_metric_vs_parameter(df, param, fig_dir / f"batch_{name}_vs_{param.removeprefix('param.')}")
            figs += p
            parts.append(figure_html(p[0], f"Metrics against the swept {param.removeprefix('param.')} (points: jobs; "
                                    "line: mean over seeds)"))
    summary = {"jobs": len(df), "status": counts, "figures": [str(f) for f in figs]}
    return "".join(parts), figs, summary


def build_report(paths: list[str | Path], out_dir: str | Path | None = None, rerun: bool = False) -> Any:
    """:func:`uamtool.report.html.build_report`, plus a batch comparison for each batch folder in ``paths``.

    The output folder (default: the single path given, else ``./report``) is written as a transaction
    (:func:`uamtool.io.rundir.output_folder`: a hidden sibling renamed at the end, a second writer refused,
    an earlier report replaced, a folder of other files refused), except when it is a run folder itself:
    there the report's files are added one by one, each written atomically.
    """
    out = Path(out_dir) if out_dir is not None else (Path(paths[0]) if len(paths) == 1 else Path("report"))
    if (out / "manifest.json").exists():
        return _build_report(paths, out, rerun)
    with output_folder(out, kind="report", overwrite=True, marker="report.html") as work:
        rep = _build_report(paths, work.path, rerun)

    def moved(p: Path) -> Path:
        return work.target / Path(p).relative_to(work.path)

    rep.html = moved(rep.html)
    rep.figures = [moved(f) for f in rep.figures]
    rep.rerun = [moved(f) for f in rep.rerun]
    return rep


def _build_report(paths: list[str | Path], out: Path, rerun: bool) -> Any:
    from uamtool.report.html import PAGE_CSS, Report
    from uamtool.report.html import build_report as build_runs_report

    batches = [Path(p) for p in paths if is_batch_folder(p)]
    if not batches:
        return build_runs_report(paths, out, rerun=rerun)
    with_runs = [p for p in paths if Path(p) not in batches or _listed_runs(Path(p))]
    sections, figs, summary = [], [], {}
    for b in batches:
        h, f, s = batch_section(b, out / "figures")
        sections.append(h)
        figs += f
        summary[b.name] = s
    if with_runs:
        rep = build_runs_report(with_runs, out, rerun=rerun)
        page = rep.html.read_text(encoding="utf-8")
        marker = "<h2 id='tasks'>"
        page = page.replace(marker, "".join(sections) + marker, 1) if marker in page else \
            page.replace("</body>", "".join(sections) + "</body>", 1)
    else:
        rep = Report(html=out / "report.html")
        title = "uamtool report: " + ", ".join(b.name for b in batches)
        page = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
                f"<style>{PAGE_CSS}</style></head><body><h1>{html.escape(title)}</h1>" + "".join(sections)
                + "</body></html>")
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(rep.html, encoding="utf-8") as f:
        f.write(page)
    rep.figures = list(rep.figures) + figs
    rep.summary = {**rep.summary, "batches": summary}
    return rep


def _listed_runs(batch: Path) -> bool:
    try:
        doc = json.loads((batch / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return False
    return bool(doc.get("runs"))
