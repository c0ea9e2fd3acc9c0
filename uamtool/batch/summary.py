"""The batch summary table: one row per job, from its run directory, as parquet, CSV and markdown.

Columns (NaN or empty where a job kind has no such value):

* identity: ``job``, ``kind``, ``status`` (complete/failed/interrupted), ``reason``, ``this_run``
  (ran/skipped in the invocation that wrote the table), ``run_dir`` (relative to the batch
  folder), ``source`` (log or scenario), ``stack``, ``seed``, and ``param.<key>`` for each swept key;
* task outcome (:func:`uamtool.metrics.summarize_task_errors`): ``n_steps``, ``duration_s``,
  ``final_e_p_norm`` (m), ``final_e_o_deg``, ``final_e_s_norm``, ``final_e_g_norm`` (m),
  ``final_true_e_p_norm`` (m), ``final_true_e_o_deg`` (the simulator's true errors; NaN for a replay),
  ``max_e_p_norm``, ``min_joint_limit_distance``, ``approach_end_s``, ``t_converge_s``
  (‖e_p‖ < 2 cm from), ``t_converge_o_s`` (e_o < 2 deg from), ``vision_ok_fraction``, ``done``,
  ``done_at_s``, ``cmd_diff_max`` (replay: computed vs recorded command);
* object pose estimate vs ground truth (APE, no alignment, as in the report): ``pose_n``,
  ``pose_rmse_m``, ``pose_mean_m``, ``pose_max_m``, ``pose_rmse_deg``, ``pose_max_deg``;
* calibration check: ``calib_mode``, ``calib_passed``, ``calib_rot_deg``, ``calib_trans_mm``,
  ``calib_reproj_px``, ``calib_f_px``, ``calib_c_px`` (deviations from the stored calibration);
* wall-clock (differ between runs of the same job): ``wall_s`` and ``timing_*``: the total
  pipeline stage latency p50/p95/p99/max (ms), the deadline misses against the camera period
  and their rate.

:func:`comparable` drops the wall-clock columns and ``this_run``: what is left is the same
whichever executor ran the jobs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uamtool.batch.spec import Job

__all__ = ["COLUMNS", "NUMERIC_COLUMNS", "comparable", "failure_row", "summarize_run", "to_markdown", "write_table"]

IDENTITY = ("job", "kind", "status", "reason", "this_run", "run_dir", "source", "stack", "seed")
NUMERIC_COLUMNS = (
    "n_steps", "duration_s", "final_e_p_norm", "final_e_o_deg", "final_e_s_norm", "final_e_g_norm",
    "final_true_e_p_norm", "final_true_e_o_deg", "max_e_p_norm", "min_joint_limit_distance", "approach_end_s", "t_converge_s", "t_converge_o_s", "vision_ok_fraction",
    "done_at_s", "cmd_diff_max",
    "pose_n", "pose_rmse_m", "pose_mean_m", "pose_max_m", "pose_rmse_deg", "pose_max_deg",
    "calib_rot_deg", "calib_trans_mm", "calib_reproj_px", "calib_f_px", "calib_c_px",
    "wall_s", "timing_total_p50_ms", "timing_total_p95_ms", "timing_total_p99_ms", "timing_total_max_ms",
    "timing_deadline_misses", "timing_deadline_miss_rate",
)
BOOL_COLUMNS = ("done", "calib_passed")
TEXT_COLUMNS = ("calib_mode",)
#: Every fixed column, in table order (``param.*`` columns follow the identity columns).
_LATE = ("calib_", "wall", "timing_")
COLUMNS = (IDENTITY + ("done",) + tuple(c for c in NUMERIC_COLUMNS if not c.startswith(_LATE))
           + ("calib_mode", "calib_passed") + tuple(c for c in NUMERIC_COLUMNS if c.startswith(_LATE)))
WALL_CLOCK = ("this_run", "wall_s")

NAN = float("nan")


def _f(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return NAN
    return v


def _base_row(job: Job) -> dict[str, Any]:
    p = job.params
    source = p.get("log") if job.kind in ("replay", "calib_check") else p.get("scenario")
    row: dict[str, Any] = {c: NAN for c in NUMERIC_COLUMNS}
    row.update({c: None for c in BOOL_COLUMNS + TEXT_COLUMNS})
    row.update({"job": job.id, "kind": job.kind, "status": None, "reason": None, "this_run": "ran",
                "run_dir": f"jobs/{job.id}", "source": source, "stack": p.get("stack"), "seed": p.get("seed")})
    for k, v in job.swept.items():
        row[f"param.{k}"] = v
    return row


def failure_row(job: Job, reason: str, wall_s: float, status: str = "failed") -> dict[str, Any]:
    """The row of a job that failed (or was interrupted) with ``reason``."""
    row = _base_row(job)
    row.update(status=status, reason=reason, wall_s=wall_s)
    return row


def summarize_run(run_dir: str | Path, job: Job, wall_s: float) -> dict[str, Any]:
    """The summary row of a complete job from its run directory (see the module docstring)."""
    import json

    run_dir = Path(run_dir)
    row = _base_row(job)
    row.update(status="complete", wall_s=wall_s)
    manifest = json.loads((run_dir / "manifest.json").read_text(encoding="utf-8"))
    if job.kind == "calib_check":
        _calib(row, manifest.get("check") or {})
        return row
    from uamtool.io.rundir.reader import load_run

    run = load_run(run_dir)
    if job.kind == "replay" and row["stack"] is None:
        row["stack"] = run.stack
    _task(row, run.timeseries)
    _pose(row, run)
    _timing(row, run)
    return row


def _task(row: dict[str, Any], ts: Any) -> None:
    from uamtool.metrics import summarize_task_errors

    if len(ts) == 0:
        row["n_steps"] = 0
        return
    s = summarize_task_errors(ts)
    row.update(n_steps=s.n_steps, duration_s=s.duration, min_joint_limit_distance=s.min_joint_limit_distance,
               approach_end_s=s.approach_end, vision_ok_fraction=s.vision_ok_fraction,
               t_converge_s=s.time_to_converge.get("e_p_norm", NAN),
               t_converge_o_s=s.time_to_converge.get("e_o_deg", NAN), max_e_p_norm=s.max.get("e_p_norm", NAN))
    for name in ("e_p_norm", "e_o_deg", "e_s_norm", "e_g_norm", "true_e_p_norm", "true_e_o_deg"):
        row[f"final_{name}"] = s.final.get(name, NAN)
    t = ts["t"].to_numpy(dtype=float)
    done = None
    if "done" in ts.columns:
        flags = ts["done"].fillna(False).to_numpy(dtype=bool)
        done = bool(flags.any())
    elif "phase" in ts.columns:
        flags = (ts["phase"].astype(str) == "done").to_numpy()
        done = bool(flags.any())
    if done is not None:
        row["done"] = done
        row["done_at_s"] = float(t[np.argmax(flags)]) if done else NAN
    if "cmd_diff_norm" in ts.columns:
        d = ts["cmd_diff_norm"].to_numpy(dtype=float)
        row["cmd_diff_max"] = float(np.nanmax(d)) if np.isfinite(d).any() else NAN


def _pose(row: dict[str, Any], run: Any) -> None:
    from uamtool.errors import InputError
    from uamtool.metrics import ape, associate

    if run.estimate is None or run.groundtruth is None or not len(run.estimate) or not len(run.groundtruth):
        return
    try:
        gt, est = associate(run.groundtruth, run.estimate, max_diff=0.5 * run.camera_period)
    except InputError:  # no stamps within half a camera period
        row["pose_n"] = 0
        return
    tr, an = ape(gt, est, "trans"), ape(gt, est, "angle_deg")
    row.update(pose_n=len(gt), pose_rmse_m=tr.stats["rmse"], pose_mean_m=tr.stats["mean"], pose_max_m=tr.stats["max"],
               pose_rmse_deg=an.stats["rmse"], pose_max_deg=an.stats["max"])


def _timing(row: dict[str, Any], run: Any) -> None:
    from uamtool.metrics import timing_report

    if run.timing is None or "t" not in run.timing.columns or not len(run.timing):
        return
    rep = timing_report({c: run.timing[c].to_numpy() for c in run.timing.columns}, None, run.camera_period)
    total = next((s for s in rep.get("stages", []) if s["stage"] == "total"), None)
    if total is None:
        return
    row.update(timing_total_p50_ms=1e3 * total["median_s"], timing_total_p95_ms=1e3 * total["p95_s"],
               timing_total_p99_ms=1e3 * total["p99_s"], timing_total_max_ms=1e3 * total["max_s"],
               timing_deadline_misses=total["deadline_misses"], timing_deadline_miss_rate=total["miss_fraction"])


def _calib(row: dict[str, Any], check: dict[str, Any]) -> None:
    items = {i["case"]: i for i in check.get("items", [])}
    row["calib_mode"] = check.get("name")
    row["calib_passed"] = bool(check.get("passed"))

    def val(case: str) -> float:
        v = items.get(case, {}).get("value")
        return NAN if v is None and case in items else (_f(v) if case in items else NAN)

    if check.get("name") == "extrinsics":
        row["calib_rot_deg"] = val("T_body_cam_rotation")
        row["calib_trans_mm"] = val("T_body_cam_translation")
    else:
        row["calib_reproj_px"] = val("reprojection_rms_with_stored")
        row["calib_f_px"] = max(val("fx"), val("fy"))
        row["calib_c_px"] = max(val("cx"), val("cy"))
    failed = [i["case"] for i in check.get("items", []) if not i.get("passed")]
    if failed:
        row["reason"] = "out of tolerance: " + ", ".join(
            f"{i['case']} = {_fmt(items[i['case']].get('value'))} {i.get('unit', '')} > {i['tolerance']:g}".rstrip()
            for i in check["items"] if i["case"] in failed)


# ------------------------------------------------------------------------------------------ tables
def table(rows: Sequence[dict[str, Any]]) -> Any:
    """The rows as a pandas DataFrame with the columns in :data:`COLUMNS` order (``param.*`` after identity)."""
    import pandas as pd

    params: list[str] = []
    for r in rows:
        params += [k for k in r if k.startswith("param.") and k not in params]
    cols = list(IDENTITY) + params + [c for c in COLUMNS if c not in IDENTITY]
    df = pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)
    for c in NUMERIC_COLUMNS:
        df[c] = pd.to_numeric(df[c], errors="coerce").astype(float)
    for c in params:  # lists (a stack order) as text; parquet needs one type per column
        if df[c].map(lambda v: isinstance(v, (list, dict))).any():
            df[c] = df[c].map(lambda v: "+".join(map(str, v)) if isinstance(v, list) else v)
        kinds = {type(v) for v in df[c] if v is not None and not (isinstance(v, float) and math.isnan(v))}
        if len(kinds - {int, float}) and len(kinds) > 1:  # e.g. [1, "auto"]: all as text
            df[c] = df[c].map(lambda v: None if v is None or (isinstance(v, float) and math.isnan(v)) else str(v))
    for c in ("seed",):
        df[c] = pd.to_numeric(df[c], errors="coerce").astype("Int64")
    for c in ("stack",):
        df[c] = df[c].astype("string")
    for c in BOOL_COLUMNS:
        df[c] = df[c].astype("boolean")
    return df


def comparable(df: Any) -> Any:
    """The table without the wall-clock columns (``wall_s``, ``timing_*``, ``this_run``)."""
    drop = [c for c in df.columns if c in WALL_CLOCK or c.startswith("timing_")]
    return df.drop(columns=drop)


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        if math.isnan(v):
            return ""
        return f"{v:.4g}"
    try:
        import pandas as pd

        if v is pd.NA:
            return ""
    except ImportError:  # pragma: no cover
        pass
    return str(v).replace("|", "\\|").replace("\n", " ")


MARKDOWN_COLUMNS = ("job", "kind", "status", "final_e_p_norm", "final_e_o_deg", "t_converge_s", "pose_rmse_m",
                    "calib_rot_deg", "calib_trans_mm", "calib_reproj_px", "timing_total_p95_ms",
                    "timing_deadline_miss_rate", "wall_s", "reason")


def to_markdown(df: Any) -> str:
    """A GitHub-flavoured markdown table of the main columns (the ones with any value), swept params included."""
    params = [c for c in df.columns if c.startswith("param.")]
    cols = [c for c in MARKDOWN_COLUMNS[:3]] + params + [c for c in MARKDOWN_COLUMNS[3:]
                                                          if c in df.columns and df[c].notna().any()]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(_fmt(r[c]) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def write_table(df: Any, out: str | Path, stem: str = "summary") -> list[Path]:
    """Write ``<stem>.parquet``, ``<stem>.csv`` and ``<stem>.md`` into ``out`` (each atomically)."""
    from uamtool.io.files import atomic_path, atomic_write

    out = Path(out)
    paths = [out / f"{stem}.parquet", out / f"{stem}.csv", out / f"{stem}.md"]
    with atomic_path(paths[0]) as tmp:
        df.to_parquet(tmp, index=False)
    with atomic_write(paths[1], encoding="utf-8", newline="") as f:
        df.to_csv(f, index=False)
    counts = df["status"].value_counts().to_dict() if len(df) else {}
    head = f"# Batch summary\n\n{len(df)} jobs: " + ", ".join(f"{n} {k}" for k, n in sorted(counts.items())) + "\n\n"
    with atomic_write(paths[2], encoding="utf-8") as f:
        f.write(head + to_markdown(df))
    return paths
