"""The one job function both executors run: a job's run directory from its :class:`~uamtool.batch.spec.Job`.

:func:`run_job` takes and returns plain data (a job dict, the batch folder, ``force``), so a
local process pool and a Dask cluster ship it the same way. It never raises for a job's own
failure: the error is recorded in the job's ``manifest.json`` (``"status": "failed"`` with the
reason) and returned, so one bad log does not stop the others.

A job folder ``<out>/jobs/<id>/`` is the run directory of DESIGN.md plus two files:

* ``job.json``: the job (kind, parameters, swept values, ``spec_hash``), written before it runs;
* ``summary.json``: its row of the batch summary table, written after the run is complete.

A job is *complete* when its ``manifest.json`` says ``"status": "complete"`` and ``job.json``
has the same ``spec_hash``; :func:`run_job` then skips it unless ``force``. Anything else
(failed, interrupted, changed) is cleared and run again.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

from uamtool.batch.spec import Job
from uamtool.errors import ConfigError, InputError, UamtoolError

__all__ = ["is_complete", "job_dir", "read_result", "run_job"]


def job_dir(out: str | Path, job_id: str) -> Path:
    """The run directory of a job in the batch folder ``out``."""
    return Path(out) / "jobs" / job_id


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None


def is_complete(run_dir: Path, spec_hash: str) -> bool:
    """Whether ``run_dir`` holds a complete run of the job with ``spec_hash``."""
    manifest = _read_json(run_dir / "manifest.json")
    spec = _read_json(run_dir / "job.json")
    return (isinstance(manifest, dict) and manifest.get("status") == "complete" and isinstance(spec, dict)
            and spec.get("spec_hash") == spec_hash)


def read_result(job: Job, out: str | Path) -> dict[str, Any] | None:
    """The result of an already complete job (its summary row re-read or recomputed), or None."""
    from uamtool.batch.summary import summarize_run

    run_dir = job_dir(out, job.id)
    if not is_complete(run_dir, job.spec_hash):
        return None
    row = _read_json(run_dir / "summary.json")
    if not isinstance(row, dict) or row.get("job") != job.id:
        row = summarize_run(run_dir, job, wall_s=float("nan"))
    return {"job": job.id, "status": "complete", "this_run": "skipped", "reason": None, "row": row}


def run_job(job_doc: dict[str, Any], out: str, force: bool = False) -> dict[str, Any]:
    """Run one job into ``<out>/jobs/<id>/`` (skipped when already complete, unless ``force``).

    Returns:
        ``{"job", "status": "complete"|"failed", "this_run": "ran"|"skipped", "reason", "row"}``
        where ``row`` is the job's line of the summary table.
    """
    from uamtool.batch.summary import failure_row, summarize_run
    from uamtool.io.files import write_json

    job = Job.from_dict(job_doc)
    if not force and (done := read_result(job, out)) is not None:
        return done
    run_dir = job_dir(out, job.id)
    if run_dir.exists():
        shutil.rmtree(run_dir)  # a failed, interrupted or changed run of this job: start clean
    run_dir.mkdir(parents=True)
    write_json(run_dir / "job.json", job.to_dict())
    t0 = time.perf_counter()
    try:
        _RUNNERS[job.kind](job, run_dir)
        row = summarize_run(run_dir, job, wall_s=time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - a job's failure is data: recorded, returned, the batch goes on
        reason = _reason(exc)
        _mark_failed(run_dir, job, reason)
        return {"job": job.id, "status": "failed", "this_run": "ran", "reason": reason,
                "row": failure_row(job, reason, time.perf_counter() - t0)}
    write_json(run_dir / "summary.json", row)
    return {"job": job.id, "status": "complete", "this_run": "ran", "reason": None, "row": row}


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    if isinstance(exc, UamtoolError):
        return msg or type(exc).__name__
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def _mark_failed(run_dir: Path, job: Job, reason: str) -> None:
    """Make sure the job's manifest says failed with ``reason`` (the driver may have failed before writing one)."""
    import datetime as dt

    from uamtool.io.files import write_json

    doc = _read_json(run_dir / "manifest.json")
    if not isinstance(doc, dict):
        doc = {"name": run_dir.name, "kind": job.kind, "config": job.params, "start": None}
    doc = {k: v for k, v in doc.items() if k not in ("status", "reason")}
    doc["end"] = doc.get("end") or dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
    doc["reason"] = reason
    doc["status"] = "failed"  # always last
    write_json(run_dir / "manifest.json", doc)


# ------------------------------------------------------------------------------------------ kinds
def _replay(job: Job, run_dir: Path) -> None:
    from uamtool.replay.run import replay

    p = job.params
    log = Path(p["log"])
    if not log.exists():
        raise InputError(f"{log}: no such log")
    replay(log, run_dir, topic_map=p.get("topics"), **p.get("options", {}))


def _simulate(job: Job, run_dir: Path) -> None:
    from uamtool.sim.run import simulate
    from uamtool.sim.scenario import load_scenario

    p = job.params
    sc = load_scenario(p["scenario"])
    overrides = dict(p.get("overrides", {}))
    if p.get("order") is not None:
        overrides["stacks"] = {"custom": list(p["order"])}
    if overrides:
        sc = sc.with_overrides(overrides)
    stack = str(p["stack"])
    if stack not in sc.stacks:
        raise ConfigError(f"stack {stack!r}: scenario {sc.name!r} defines stacks {', '.join(sc.stacks)}")
    simulate(sc, [stack], run_dir, vision=p["vision"], seed=int(p["seed"]), record=bool(p.get("record", True)))


def _calib_check(job: Job, run_dir: Path) -> None:
    """What ``uamtool calib check`` does for one log (the same helpers), kept as a run directory."""
    from uamtool.replay.calibration import calibrate_extrinsics, calibrate_intrinsics, parse_target
    from uamtool.io.rundir.writer import RunWriter
    from uamtool.vision import PinholeCamera
    from uamtool.vision.calibration import (
        CalibrationPattern,
        CheckReport,
        check_extrinsics,
        check_intrinsics,
        extrinsics_from_yaml,
    )

    p = job.params
    log, expected = Path(p["log"]), Path(p["expected"])
    if not log.exists():
        raise InputError(f"{log}: no such log")
    text = expected.read_text(encoding="utf-8")
    mode = "extrinsics" if "T_body_cam" in text else "intrinsics"
    topics = Path(p["topics"]) if p.get("topics") else None
    inputs = [log, expected] + [Path(p[k]) for k in ("object", "topics", "camera") if p.get(k)]
    with RunWriter(run_dir, kind="calib_check", config={**p, "mode": mode}, inputs=inputs) as run:
        if mode == "extrinsics":
            T_expected = extrinsics_from_yaml(text, str(expected))
            target = parse_target(p.get("pattern"), p.get("object"))
            camera = Path(p["camera"]) if p.get("camera") else None
            res, _ = calibrate_extrinsics(log, topics, target, camera, "auto", 5.0, int(p["every"]), "target")
            items = check_extrinsics(T_expected, res, str(log), p["tolerance"])
        else:
            if not p.get("pattern"):
                raise ConfigError(f"{expected}: an intrinsics check needs pattern = \"chessboard:COLSxROWS:SQUARE\"")
            stored = PinholeCamera.from_yaml(text, str(expected))
            pat = CalibrationPattern.parse(p["pattern"])
            res = calibrate_intrinsics([("log", log)], pat, topics, int(p["every"]), False, False)
            items = check_intrinsics(stored, res, str(log), p["tolerance"])
        run.close(extra={"check": CheckReport(mode, items, []).to_dict()})


_RUNNERS = {"replay": _replay, "simulate": _simulate, "calib_check": _calib_check}
