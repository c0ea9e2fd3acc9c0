"""The one job function both executors run: a job's run directory from its :class:`~uamtool.batch.spec.Job`.

:func:`run_job` takes and returns plain data (a job dict, the batch folder, ``force``), so a
local process pool and a Dask cluster ship it the same way. It never raises for a job's own
failure: the error is recorded in the job's ``manifest.json`` (``"status": "failed"`` with the
reason) and returned, so one bad log does not stop the others.

A job folder ``<out>/jobs/<id>/`` is the run directory of docs/design.md plus two files:

* ``job.json``: the job (kind, parameters, swept values, ``spec_hash``), written before it runs;
* ``summary.json``: its row of the batch summary table, written after the run is complete.

A job is *complete* when its ``manifest.json`` says ``"status": "complete"`` and ``job.json``
has the same ``spec_hash``; :func:`run_job` then skips it unless ``force``. Anything else
(failed, interrupted, changed) runs again; the new folder is written as a transaction
(:func:`uamtool.io.rundir.output_folder`) and replaces the old one only when it is whole. A
batch replaces only folders it wrote itself (a ``job.json`` and a ``manifest.json``): anything
else at ``jobs/<id>`` is left alone and the job fails saying so. A job stopped by SIGTERM (the
local pool terminating its workers) stops at the next frame and keeps what it computed.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from uamtool.batch.spec import Job
from uamtool.errors import ConfigError, IncompleteInput, InputError
from uamtool.io.rundir.transaction import OutputFolder, output_folder, plain_name
from uamtool.io.rundir.writer import exception_reason
from uamtool.io.stop import shield, signal_guard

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
    t0 = time.perf_counter()
    reason: str | None = None
    try:
        plain_name(job.id, "batch job")
        if run_dir.exists() and not _written_by_a_batch(run_dir, job):
            raise InputError(f"{run_dir}: exists and was not written by a uamtool batch (neither its job.json "
                             "nor its manifest.json names this job); it is left alone: move it away or choose "
                             "another --out")
        # a failed, interrupted or changed run of this job is replaced, once the new one is written
        with signal_guard(), output_folder(run_dir, kind=job.kind, overwrite=True) as work:
            try:
                with shield():  # job.json whole or absent (a stop may land anywhere; _mark_failed writes it then)
                    write_json(work.path / "job.json", job.to_dict())
                _RUNNERS[job.kind](job, work)
            except Exception as exc:  # noqa: BLE001 - a job's failure is data: recorded, returned, the batch goes on
                reason = exception_reason(exc)
                with shield():
                    _mark_failed(work.path, job, reason)
            except KeyboardInterrupt as exc:  # stopped (the pool terminates its workers): say so, then stop
                with shield():
                    _mark_failed(work.path, job, str(exc) or "interrupted", status="interrupted")
                raise
        if reason is None:
            row = summarize_run(run_dir, job, wall_s=time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - the folder could not be written or summarised
        reason = reason or exception_reason(exc)
        if run_dir.is_dir() and _written_by_a_batch(run_dir, job):
            _mark_failed(run_dir, job, reason)
    if reason is not None:
        return {"job": job.id, "status": "failed", "this_run": "ran", "reason": reason,
                "row": failure_row(job, reason, time.perf_counter() - t0)}
    write_json(run_dir / "summary.json", row)
    return {"job": job.id, "status": "complete", "this_run": "ran", "reason": None, "row": row}


def _written_by_a_batch(run_dir: Path, job: Job) -> bool:
    """Whether ``run_dir`` is this job's folder as a batch wrote it, the only folders a batch replaces: its
    ``job.json`` (with a ``spec_hash``) or its ``manifest.json`` names this job (a stop can land after the
    folder got one of them and before the other)."""
    spec = _read_json(run_dir / "job.json")
    manifest = _read_json(run_dir / "manifest.json")
    return ((isinstance(spec, dict) and "spec_hash" in spec and spec.get("id", job.id) == job.id)
            or (isinstance(manifest, dict) and manifest.get("name") == job.id and manifest.get("kind") == job.kind))


def _mark_failed(run_dir: Path, job: Job, reason: str, status: str = "failed") -> None:
    """Make sure the job's folder has its ``job.json`` and a manifest that says ``status`` with ``reason`` (a stop
    or an error may land before either is written), so that a re-run recognises and replaces it."""
    import datetime as dt

    from uamtool.io.files import write_json

    if not isinstance(_read_json(run_dir / "job.json"), dict):
        write_json(run_dir / "job.json", job.to_dict())
    doc = _read_json(run_dir / "manifest.json")
    if isinstance(doc, dict) and doc.get("status") in ("failed", "interrupted", "incomplete"):
        return  # the driver said why itself (and kept what it computed)
    if not isinstance(doc, dict):
        doc = {"name": job.id, "kind": job.kind, "config": job.params, "start": None}
    doc = {k: v for k, v in doc.items() if k not in ("status", "reason")}
    doc["end"] = doc.get("end") or dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
    doc["reason"] = reason
    doc["status"] = status  # always last
    write_json(run_dir / "manifest.json", doc)


# ------------------------------------------------------------------------------------------ kinds
def _replay(job: Job, work: OutputFolder) -> None:
    from uamtool.replay.run import replay

    p = job.params
    log = Path(p["log"])
    if not log.exists():
        raise InputError(f"{log}: no such log")
    result = replay(log, work, topic_map=p.get("topics"), **p.get("options", {}))
    if result.incomplete:  # the job's run folder says "incomplete" and keeps the frames before the damage
        raise IncompleteInput(f"{log}: cannot read log whole, replayed up to the damage ({result.incomplete})")


def _simulate(job: Job, work: OutputFolder) -> None:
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
    simulate(sc, [stack], work, vision=p["vision"], seed=int(p["seed"]), record=bool(p.get("record", True)))


def _calib_check(job: Job, work: OutputFolder) -> None:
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
    with RunWriter(work.path, kind="calib_check", config={**p, "mode": mode}, inputs=inputs, name=work.name) as run:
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
            res = calibrate_intrinsics([("log", log)], pat, topics, int(p["every"]))
            items = check_intrinsics(stored, res, str(log), p["tolerance"])
        run.close(extra={"check": CheckReport(mode, items, []).to_dict()})


_RUNNERS = {"replay": _replay, "simulate": _simulate, "calib_check": _calib_check}
