"""``uamtool report``: one self-contained ``report.html`` (figures inline) for one or more runs.

:func:`build_report` reads run directories (a ``simulate --stack all`` folder expands to its four
stacks), computes the task outcomes, the object pose-error statistics (estimate vs ground truth,
APE without alignment: both are in the world frame) and the timing statistics, draws the
figures of :mod:`uamtool.report.figures` into ``<out>/figures/`` and writes ``<out>/report.html``
with every PNG inlined as base64, so the page opens anywhere without its folder.

A simulated run's true errors (``true_e_p_norm``, ``true_e_o_deg``) are drawn beside the estimated
ones and their final values tabled; a replayed log has none, and the page says so. A run that also
estimated a carried object (``poses/estimate_<obj>.tum`` with ``poses/groundtruth_<obj>.tum``, the bar
of the plugging scenario) gets its own Fig. 5 for that object.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uamtool.errors import InputError
from uamtool.metrics import ape, associate, summarize_task_errors, timing_report
from uamtool.metrics.task_errors import final_value
from uamtool.metrics.pose_error import PoseErrorResult
from uamtool.metrics.trajectory import Trajectory
from uamtool.metrics.timing import normalize_stage_columns
from uamtool.io.files import atomic_write
from uamtool.io.rundir.reader import RunData, expand_runs, find_config, load_run
from uamtool.io.trajectory import read_tum

__all__ = ["PAGE_CSS", "STATIC_OBJECT_M", "Report", "build_report", "carried_trajectories", "describe_runs",
           "figure_html", "final_true_errors", "html_table", "is_static", "object_pose_errors", "run_description"]

#: An object whose ground-truth position stays within this distance (m) of its mean is static: no
#: trajectory coloured by error is drawn for it.
STATIC_OBJECT_M = 0.01


@dataclass
class Report:
    """What :func:`build_report` wrote."""

    html: Path
    figures: list[Path] = field(default_factory=list)
    runs: list[RunData] = field(default_factory=list)
    rerun: list[Path] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)


def object_pose_errors(run: RunData) -> tuple[PoseErrorResult, PoseErrorResult, Trajectory] | None:
    """APE (translation, m; rotation angle, deg) of the object estimate vs ground truth, or None.

    Stamps are associated within half a camera period; no alignment (both are world-frame poses).
    Also returns the associated estimate (for the trajectory plot).
    """
    return _pose_errors(run.estimate, run.groundtruth, run.camera_period)


def _pose_errors(estimate: Trajectory | None, groundtruth: Trajectory | None, period: float
                 ) -> tuple[PoseErrorResult, PoseErrorResult, Trajectory] | None:
    if estimate is None or groundtruth is None or len(estimate) == 0 or len(groundtruth) == 0:
        return None
    gt, est = associate(groundtruth, estimate, max_diff=0.5 * period)
    return ape(gt, est, "trans"), ape(gt, est, "angle_deg"), est


def carried_trajectories(run: RunData) -> dict[str, tuple[Trajectory, Trajectory]]:
    """``{object: (estimate, ground truth)}`` of the other objects a run estimated (``poses/estimate_<obj>.tum``
    beside ``poses/groundtruth_<obj>.tum``, docs/design.md), those with poses in both."""
    out: dict[str, tuple[Trajectory, Trajectory]] = {}
    for est_path in sorted((run.path / "poses").glob("estimate_*.tum")):
        obj = est_path.stem[len("estimate_"):]
        gt_path = est_path.with_name(f"groundtruth_{obj}.tum")
        if not gt_path.is_file():
            continue
        try:
            est, gt = read_tum(est_path), read_tum(gt_path)
        except InputError as exc:
            if "no poses found" not in str(exc):
                run.warnings.append(f"{exc}; the {obj} pose errors skipped")
            continue
        out[obj] = (est, gt)
    return out


def final_true_errors(timeseries: Any) -> tuple[float | None, float | None]:
    """The last finite ``true_e_p_norm`` (m) and ``true_e_o_deg`` (deg) of a run's time series (a DataFrame),
    None where it has none (a replay)."""
    out: list[float | None] = []
    for col in ("true_e_p_norm", "true_e_o_deg"):
        v = final_value(timeseries["t"], timeseries[col]) if col in timeseries.columns else math.nan
        out.append(None if math.isnan(v) else v)
    return out[0], out[1]


def is_static(run: RunData, tol: float = STATIC_OBJECT_M) -> bool:
    """Whether the run's object stays put (ground-truth positions within ``tol`` m of their mean)."""
    if run.groundtruth is None or len(run.groundtruth) == 0:
        return True
    p = np.asarray(run.groundtruth.positions, dtype=float)
    return bool(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1)) <= tol)


def _scenario(run: RunData) -> str:
    cfg = run.manifest.get("config") or {}
    sc = cfg.get("scenario") if isinstance(cfg, dict) else None
    if isinstance(sc, dict):
        sc = sc.get("name")
    if sc:
        return str(sc)
    kind = run.manifest.get("kind")
    inputs = run.manifest.get("inputs") or []
    if kind == "replay" and inputs:
        first = inputs[0].get("path") if isinstance(inputs[0], dict) else inputs[0]
        return f"replay of {Path(str(first)).name}"
    return str(run.manifest.get("name") or run.label)


def run_description(run: RunData) -> str:
    """``scenario <name>, stack <s>, seed <n>`` of one run (for figure titles and captions)."""
    seed = run.manifest.get("seed")
    return f"scenario {_scenario(run)}, stack {run.stack}" + ("" if seed is None else f", seed {seed}")


def describe_runs(runs: list[RunData]) -> str:
    """The scenario(s), stack(s) and seed(s) of several runs in one line."""
    if not runs:
        return ""
    if len(runs) == 1:
        return run_description(runs[0])
    scen = list(dict.fromkeys(_scenario(r) for r in runs))
    stacks = list(dict.fromkeys(r.stack for r in runs))
    seeds = list(dict.fromkeys(str(r.manifest.get("seed")) for r in runs if r.manifest.get("seed") is not None))
    text = ("scenario " if len(scen) == 1 else "scenarios ") + ", ".join(scen)
    text += ("; stack " if len(stacks) == 1 else "; stacks ") + ", ".join(stacks)
    if seeds:
        text += ("; seed " if len(seeds) == 1 else "; seeds ") + ", ".join(seeds)
    return text


def _is_plugging(run: RunData) -> bool:
    ts = run.timeseries
    if "phase" in ts.columns and ts["phase"].astype(str).str.contains("plug").any():
        return True
    cfg = run.manifest.get("config") or {}
    return "plug" in str(cfg.get("scenario", "")).lower() or "plug" in str(cfg.get("mission", "")).lower()


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return "–"
        return f"{v:.{digits}g}"
    return html.escape(str(v))


def html_table(headers: list[str], rows: list[list[Any]], cls: str = "", colors: list[str] | None = None) -> str:
    """A table; ``colors`` (one per row) marks each row's first cell with its run's figure colour."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)

    def first(r: list[Any], k: int) -> str:
        style = f" style='border-left:0.45em solid {colors[k]}'" if colors else ""
        return f"<td{style}>{_fmt(r[0])}</td>" if r else ""

    body = "".join("<tr>" + first(r, k) + "".join(f"<td>{_fmt(c)}</td>" for c in r[1:]) + "</tr>"
                   for k, r in enumerate(rows))
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def figure_html(path: Path, caption: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    name = html.escape(path.stem)
    return (f'<figure id="fig-{name}"><img class="figure" data-name="{name}" alt="{html.escape(caption)}" '
            f'src="data:image/png;base64,{data}"><figcaption>{html.escape(caption)}</figcaption></figure>')


PAGE_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:1.5em auto;max-width:1100px;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.85em}th,td{border:1px solid #ccc;padding:.25em .5em;
text-align:right}th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
figure{margin:1em 0}img.figure{max-width:100%;border:1px solid #eee}figcaption{font-size:.85em;color:#555}
pre{background:#f7f7f7;padding:.6em;overflow:auto;font-size:.8em;max-height:30em}.warn{color:#a60}.note{color:#555}
details{margin:.4em 0}
"""


def build_report(paths: list[str | Path], out_dir: str | Path | None = None, rerun: bool = False) -> Report:
    """Write ``report.html`` and ``figures/`` for the runs at ``paths``.

    Args:
        paths: run directories or multi-run folders.
        out_dir: where to write; default the single path given, else ``./report``.
        rerun: also write a Rerun recording of each run (``scene.rrd``, see :mod:`uamtool.viz`); a
            run's own ``scene.rrd`` (written by ``simulate --rerun``) is kept, not rebuilt.

    Raises:
        InputError: a run directory is missing, incomplete, failed or malformed.
    """
    if not paths:
        raise InputError("give at least one run directory")
    out = Path(out_dir) if out_dir is not None else (Path(paths[0]) if len(paths) == 1 else Path("report"))
    runs = [load_run(p, label) for p, label in _unique_labels(expand_runs([Path(p) for p in paths]))]

    from uamtool.report import figures as F  # matplotlib only once the inputs are known to be good
    styles = F.run_styles([(r.label, r.stack) for r in runs])  # one colour per run in every figure
    desc = describe_runs(runs)
    fig_dir = out / "figures"
    sections: list[str] = []
    figs: list[Path] = []
    summary: dict[str, Any] = {"runs": {}}

    # Task outcomes ----------------------------------------------------------------------
    rows = []
    for r in runs:
        s = summarize_task_errors(r.timeseries)
        true_p, true_o = final_true_errors(r.timeseries)
        summary["runs"][r.label] = {"task": s.as_dict(), "final_true": {"e_p_norm": true_p, "e_o_deg": true_o}}
        rows.append([r.label, r.stack, r.manifest.get("kind", "–"), s.duration, s.final.get("e_p_norm"),
                     s.final.get("e_o_deg"), true_p, true_o, s.final.get("e_s_norm"), s.final.get("e_g_norm"),
                     s.min_joint_limit_distance, s.approach_end, s.time_to_converge.get("e_p_norm"),
                     100.0 * s.vision_ok_fraction if np.isfinite(s.vision_ok_fraction) else None, s.done_at])
    task_table = html_table(["run", "stack", "kind", "duration [s]", "final ‖e_p‖ [m]", "final e_o [deg]",
                             "final true ‖e_p‖ [m]", "final true e_o [deg]",
                             "final ‖e_s‖ [-]", "final ‖e_g‖ [m]", "min joint-limit dist. [-]", "approach end [s]",
                             "‖e_p‖<2 cm from [s]", "vision ok [%]", "done at [s]"], rows, "tasks",
                            [styles[r.label].color for r in runs])
    no_truth = F.no_truth_note(runs)
    if no_truth:
        task_table += ("<p class='note'>No true error (–) for " + html.escape(no_truth.replace("\n", "; "))
                       + ": the true columns come from the simulator's state.</p>")
    act_rows = []
    for r in runs:
        for task, ivs in summary["runs"][r.label]["task"]["activations"].items():
            act_rows.append([r.label, task, len(ivs), sum(b - a for a, b in ivs),
                             "; ".join(f"{a:.2f}–{b:.2f}" for a, b in ivs[:6]) + (" …" if len(ivs) > 6 else "")])
    sections.append("<h2 id='tasks'>Task outcomes</h2>" + task_table
                    + ("<h3>Task activation intervals</h3>"
                       + html_table(["run", "task", "intervals", "active [s]", "intervals [s]"], act_rows, "activations")
                       if act_rows else ""))

    # Paper panels ---------------------------------------------------------------------------
    grasp = [r for r in runs if not _is_plugging(r)]
    plug = [r for r in runs if _is_plugging(r)]
    panel_html = []
    same_note = "; coinciding curves are drawn dashed or dotted with markers and named in the panel"

    def truth_note(group: list[RunData]) -> str:
        text = ""
        if any(F.has_true_errors(r.timeseries) for r in group):
            text += ("; dashed (dash-dotted for a dashed run) in each run's colour on (a) and (b): the true error "
                     "from the simulator's state (true_e_p_norm, true_e_o_deg)")
        missing = F.no_truth_note(group)
        if missing:
            text += "; no true error drawn for " + missing.replace("\n", "; ")
        return text

    if grasp:
        p = F.plot_section6_panel(grasp, fig_dir / "section6_task_errors", styles=styles, title=describe_runs(grasp))
        figs += p
        panel_html.append(figure_html(p[0], f"Section VI panel (paper Fig. 2 a–e), {describe_runs(grasp)}: ‖e_p‖ [m], "
                                     "orientation error [deg], ‖e_s‖ [-] with its activation band, ‖e_g‖ [m], "
                                     "normalised joint-limit distance [-]; dashed vertical: end of the approach phase"
                                     + truth_note(grasp) + same_note))
    if plug:
        p = F.plot_section7_panel(plug, fig_dir / "section7_task_errors", styles=styles, title=describe_runs(plug))
        figs += p
        panel_html.append(figure_html(p[0], f"Section VII panel (paper Fig. 6 a–e), {describe_runs(plug)}: ‖e_p‖ [m], "
                                     "orientation error [deg], ‖e_s‖ [-], ‖e_g‖ [m] with its activation band, "
                                     "normalised joint-limit distance [-]; dotted vertical: end of the approach phase"
                                     + truth_note(plug) + same_note))
    sections.append("<h2 id='panels'>Task errors</h2>" + "".join(panel_html))

    # Object pose estimate vs ground truth ---------------------------------------------------
    pose_rows, fig5, traj_err, traj_map, dist = [], [], [], [], {}
    for r in runs:
        try:
            res = object_pose_errors(r)
        except InputError as exc:
            r.warnings.append(f"pose errors skipped: {exc}")
            res = None
        if res is None:
            continue
        tr, an, est_s = res
        summary["runs"][r.label]["object_pose_error"] = {"translation_m": tr.as_dict(), "angle_deg": an.as_dict()}
        pose_rows.append([r.label, tr.info["n_poses"], *(100.0 * tr.stats[k] for k in ("rmse", "mean", "median", "std",
                                                                                       "min", "max")),
                          *(an.stats[k] for k in ("rmse", "mean", "median", "max"))])
        fig5.append((r.label, r.stack, tr.stamps, tr.error, an.error))
        traj_err.append((r.label, tr.stamps, tr.error, tr.stats))
        if not is_static(r):
            traj_map.append((r.label, est_s.positions, tr.error))
        dist[r.label] = tr.error
    # the other objects a run estimated (the carried bar): table rows now, one Fig. 5 per object below
    carried: dict[str, list[tuple[RunData, PoseErrorResult, PoseErrorResult]]] = {}
    row_colors = [styles[row[0]].color for row in pose_rows]
    for r in runs:
        for obj, (est_c, gt_c) in carried_trajectories(r).items():
            res_c = _pose_errors(est_c, gt_c, r.camera_period)
            if res_c is None:
                continue
            tr, an, _ = res_c
            carried.setdefault(obj, []).append((r, tr, an))
            summary["runs"][r.label].setdefault("carried_pose_error", {})[obj] = {
                "translation_m": tr.as_dict(), "angle_deg": an.as_dict()}
            pose_rows.append([f"{r.label} ({obj})", tr.info["n_poses"],
                              *(100.0 * tr.stats[k] for k in ("rmse", "mean", "median", "std", "min", "max")),
                              *(an.stats[k] for k in ("rmse", "mean", "median", "max"))])
            row_colors.append(styles[r.label].color)
    pose_html = ""
    if pose_rows:
        pose_html += html_table(["run", "pairs", "rmse [cm]", "mean [cm]", "median [cm]", "std [cm]", "min [cm]",
                                 "max [cm]", "rmse [deg]", "mean [deg]", "median [deg]", "max [deg]"], pose_rows, "pose",
                                row_colors)
        pose_desc = describe_runs([r for r in runs if r.label in dist])
        map_desc = describe_runs([r for r in runs if r.label in {m[0] for m in traj_map}])
        plots = [
            ("object_pose_error", F.plot_object_pose_error, fig5, pose_desc,
             "Object position (a, cm) and orientation (b, deg) error of the vision estimate vs ground truth "
             "(paper Fig. 5)"),
            ("pose_error_over_time", F.plot_error_over_time, traj_err, pose_desc,
             "Object position error over time [cm]"),
            ("trajectory_colored_by_error", F.plot_trajectory_colored_by_error, traj_map, map_desc,
             "Estimated object positions [m] coloured by their error [cm]"),
            ("pose_error_distributions", F.plot_error_distributions, dist, pose_desc,
             "Distribution of the object position error across runs [cm] (box, violin)"),
        ]
        observed = {find_config(r.manifest, "object") for r in runs if r.label in dist}
        observed_name = observed.pop() if len(observed) == 1 and carried else None
        for name, fn, data, what, cap in plots:
            if not data:
                continue
            if name == "object_pose_error" and isinstance(observed_name, str):  # named beside the carried one's
                p = fn(data, fig_dir / name, styles=styles, title=what, obj=f"observed {observed_name}")
                cap = cap.replace("the vision estimate", f"the vision estimate of the {observed_name}")
            else:
                p = fn(data, fig_dir / name, styles=styles, title=what)
            figs += p
            pose_html += figure_html(p[0], f"{cap}, {what}")
        for obj, items in carried.items():
            what = describe_runs([r for r, _, _ in items])
            p = F.plot_object_pose_error([(r.label, r.stack, tr.stamps, tr.error, an.error) for r, tr, an in items],
                                         fig_dir / f"object_pose_error_{_safe(obj)}", styles=styles, title=what,
                                         obj=f"carried {obj}")
            figs += p
            pose_html += figure_html(p[0], f"The carried {obj}: position (a, cm) and orientation (b, deg) error of "
                                     f"its vision estimate vs ground truth (paper Fig. 5), {what}")
        static = [r.label for r in runs if r.label in dist and is_static(r)]
        if static:
            pose_html += (f"<p class='note'>No trajectory coloured by error for {html.escape(', '.join(static))}: "
                          f"the object is static (its ground truth moves less than {100 * STATIC_OBJECT_M:g} cm).</p>")
    else:
        pose_html = "<p>No run has both poses/estimate.tum and poses/groundtruth.tum with matching stamps.</p>"
    sections.append("<h2 id='pose'>Object pose estimate vs ground truth</h2>" + pose_html)

    # Timing ---------------------------------------------------------------------------------
    t_rows, s_rows, hist, reg, lat_rows = [], [], [], [], []
    for r in runs:
        timing = {c: r.timing[c].to_numpy() for c in r.timing.columns} if r.timing is not None else None
        ts = {c: r.timeseries[c].to_numpy() for c in ("t", "log_time", "header_time") if c in r.timeseries.columns}
        rep = timing_report(timing, ts, r.camera_period)
        summary["runs"][r.label]["timing"] = rep
        for st in rep.get("stages", []):
            t_rows.append([r.label, st["stage"], st["n"], st["median_s"] * 1e3, st["p95_s"] * 1e3, st["p99_s"] * 1e3,
                           st["max_s"] * 1e3, st["budget_s"] * 1e3, st["deadline_misses"]])
        samp = rep.get("step_sampling") or rep.get("control_sampling")
        if samp:
            s_rows.append([r.label, samp["n"], samp["rate_hz"], samp["jitter_std_s"] * 1e3, samp["jitter_p99_s"] * 1e3,
                           samp["dt_max_s"] * 1e3, samp["dropouts"], samp["missing_samples"]])
        if "latency" in rep:
            la = rep["latency"]
            lat_rows.append([r.label, la["n"], la["median_s"] * 1e3, la["p95_s"] * 1e3, la["p99_s"] * 1e3,
                             la["max_s"] * 1e3])
        if timing is not None:
            norm = normalize_stage_columns(timing)
            hist.append((r.label, {k: v for k, v in norm.items() if k != "t"}))
        stamps = timing["t"] if timing is not None and "t" in timing else ts.get("t")
        if stamps is not None:
            reg.append((r.label, stamps, r.camera_period))
    tim_html = ""
    if t_rows:
        tim_html += html_table(["run", "stage", "n", "median [ms]", "p95 [ms]", "p99 [ms]", "max [ms]", "budget [ms]",
                            "deadline misses"], t_rows, "timing")
    if s_rows:
        tim_html += "<h3>Sampling regularity</h3>" + html_table(
            ["run", "samples", "rate [Hz]", "jitter std [ms]", "jitter p99 [ms]", "max Δt [ms]", "dropouts",
             "missing samples"], s_rows, "sampling")
    if lat_rows:
        tim_html += "<h3>Header-vs-log latency</h3>" + html_table(
            ["run", "n", "median [ms]", "p95 [ms]", "p99 [ms]", "max [ms]"], lat_rows, "latency")
    if hist:
        p = F.plot_stage_latency_histogram(hist, runs[0].camera_period, fig_dir / "stage_latency", styles=styles,
                                           title=describe_runs([r for r in runs if r.label in {h[0] for h in hist}]))
        figs += p
        tim_html += figure_html(p[0], "Pipeline stage latency [ms] against the camera-period budget, "
                                + describe_runs([r for r in runs if r.label in {h[0] for h in hist}]))
    if reg:
        p = F.plot_sampling_regularity(reg, fig_dir / "sampling_regularity", styles=styles,
                                       title=describe_runs([r for r in runs if r.label in {g[0] for g in reg}]))
        figs += p
        tim_html += figure_html(p[0], "Δt between steps [ms]; black crosses: dropouts (Δt > 1.5 periods), "
                                + describe_runs([r for r in runs if r.label in {g[0] for g in reg}]))
    sections.append("<h2 id='timing'>Timing</h2>" + (tim_html or "<p>No timing data.</p>"))

    # Rerun ----------------------------------------------------------------------------------
    rrds: list[Path] = []
    if rerun:
        from uamtool.viz import from_run_dir

        kept = []
        for r in runs:
            target = out / "scene.rrd" if len(runs) == 1 else out / _safe(r.label) / "scene.rrd"
            if target.resolve() == (r.path / "scene.rrd").resolve() and target.is_file():
                # the driver's own recording (camera images, corners) is richer than one rebuilt from files
                kept.append(target)
                rrds.append(target)
                continue
            rrds.append(from_run_dir(r.path, target))
        sections.append("<h2 id='rerun'>Rerun</h2><ul>" + "".join(
            f"<li><code>{html.escape(str(p.relative_to(out) if p.is_relative_to(out) else p))}</code>"
            + (" (the run's own recording, kept)" if p in kept else "") + "</li>"
            for p in rrds) + "</ul><p>Open with <code>rerun FILE</code>.</p>")

    # Manifests ------------------------------------------------------------------------------
    man = []
    for r in runs:
        m = r.manifest
        inputs = m.get("inputs") or []
        man.append(f"<h3>{html.escape(r.label)}</h3><p><code>{html.escape(str(r.path))}</code> — kind "
                   f"{_fmt(m.get('kind'))}, status {_fmt(m.get('status'))}, start {_fmt(m.get('start'))}, end "
                   f"{_fmt(m.get('end'))}, seed {_fmt(m.get('seed'))}</p>"
                   + "".join(f"<p class='warn'>{html.escape(w)}</p>" for w in r.warnings)
                   + _details("config", m.get("config")) + _details("versions", m.get("versions"))
                   + _details(f"inputs ({len(inputs)})", inputs) + _details("command", m.get("command")))
    sections.append("<h2 id='manifest'>Manifests</h2>" + "".join(man))

    title = "uamtool report: " + ", ".join(r.label for r in runs)
    now = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
    page = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<meta name='viewport' content='width=device-width, initial-scale=1'><style>{PAGE_CSS}</style></head><body>"
            f"<h1>{html.escape(title)}</h1><p>{html.escape(desc)}: {len(runs)} run(s), generated {now} by uamtool. Figures are made "
            "from the run files alone.</p>" + "".join(sections) + "</body></html>")
    out.mkdir(parents=True, exist_ok=True)
    target = out / "report.html"
    with atomic_write(target, encoding="utf-8") as f:
        f.write(page)
    summary["figures"] = [str(p) for p in figs]
    return Report(html=target, figures=figs, runs=runs, rerun=rrds, summary=summary)


def _details(name: str, value: Any) -> str:
    if value in (None, {}, []):
        return ""
    text = value if isinstance(value, str) else json.dumps(value, indent=2, default=str)
    return f"<details><summary>{html.escape(name)}</summary><pre>{html.escape(text)}</pre></details>"


def _unique_labels(runs: list[tuple[Path, str]]) -> list[tuple[Path, str]]:
    """Make labels unique (two folders both called ``run``): parent/name, then a counter."""
    labels = [label for _, label in runs]
    out = []
    seen: dict[str, int] = {}
    for path, label in runs:
        if labels.count(label) > 1:
            label = f"{path.parent.name}/{path.name}"
        n = seen.get(label, 0)
        seen[label] = n + 1
        out.append((path, label if n == 0 else f"{label} ({n + 1})"))
    return out


def _safe(label: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in label)
