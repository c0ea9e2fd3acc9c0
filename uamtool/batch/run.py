"""``uamtool batch`` as a library call: run a batch's jobs and write the batch folder.

::

    <out>/
      manifest.json      kind "batch": the jobs with their status, "runs" listing the complete
                         replay/simulate run directories (so `uamtool report <out>` reads them)
      batch.json         the expanded jobs (id, kind, parameters, swept values, spec hash)
      summary.parquet    one row per job (uamtool.batch.summary), also as summary.csv, summary.md
      jobs/<id>/         each job's run directory (docs/design.md) + job.json + summary.json

The batch name must be a plain name (no separator, no ``..``); a second batch writing the same
folder is refused (a lock), and so is a folder that holds another kind of run or foreign files.
Jobs already complete in ``out`` (same spec) are skipped unless ``force``; the rest run on a
local process pool (``workers``) or on the Dask cluster at ``scheduler``. Ctrl-C stops the
batch: the summary and manifest are still written (the jobs that did not finish are
``interrupted``) and :class:`KeyboardInterrupt` is re-raised.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uamtool.batch.executors import run_dask, run_local
from uamtool.batch.job import job_dir, read_result
from uamtool.batch.spec import BatchSpec, Job
from uamtool.batch.summary import failure_row, table, write_table
from uamtool.errors import InputError
from uamtool.io.files import write_json
from uamtool.io.rundir.transaction import FolderLock, plain_name
from uamtool.io.stop import default_workers

__all__ = ["BatchResult", "run_batch"]

Progress = Callable[[Job, dict[str, Any]], None]  # called once per job as it finishes (or is skipped)


@dataclass
class BatchResult:
    """What a batch produced."""

    out: Path
    spec: BatchSpec
    results: dict[str, dict[str, Any]] = field(default_factory=dict)  # job id -> run_job result
    table: Any = None  # pandas.DataFrame, one row per job in batch order
    files: list[Path] = field(default_factory=list)
    interrupted: bool = False
    wall_s: float = 0.0

    def count(self, status: str) -> int:
        return sum(r["status"] == status for r in self.results.values())

    @property
    def skipped(self) -> int:
        return sum(r.get("this_run") == "skipped" for r in self.results.values())

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [self.results[j.id] for j in self.spec.jobs if self.results.get(j.id, {}).get("status") == "failed"]


def run_batch(spec: BatchSpec, out: str | Path, *, workers: int | None = None, scheduler: str | None = None,
              force: bool = False, progress: Progress | None = None, scheduler_timeout: float = 10.0) -> BatchResult:
    """Run the jobs of ``spec`` into the batch folder ``out`` (see the module docstring).

    ``scheduler_timeout`` (s) bounds the wait for the Dask scheduler to answer.
    """
    plain_name(spec.name, f"{spec.source}: batch name")
    out = Path(out).resolve()
    with FolderLock(out):  # one batch at a time writes a batch folder
        held = _manifest_kind(out)
        if held not in (None, "batch"):
            raise InputError(f"{out} holds a {held} run, not a batch folder; choose another --out")
        if out.exists() and held is None and any(p.name != "jobs" for p in out.iterdir()) and \
                not (out / "batch.json").exists():
            raise InputError(f"{out} holds files that are not a uamtool batch; choose another --out")
        return _run_batch(spec, out, workers=workers, scheduler=scheduler, force=force, progress=progress,
                          scheduler_timeout=scheduler_timeout)


def _manifest_kind(out: Path) -> str | None:
    try:
        doc = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return str(doc.get("kind")) if isinstance(doc, dict) else "unknown"


def _run_batch(spec: BatchSpec, out: Path, *, workers: int | None, scheduler: str | None, force: bool,
               progress: Progress | None, scheduler_timeout: float) -> BatchResult:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = BatchResult(out, spec)
    write_json(out / "batch.json", {"name": spec.name, "source": spec.source, "jobs": [j.to_dict() for j in spec.jobs]})
    _write_manifest(res, "running", executor=_executor_doc(workers, scheduler))

    def done(job: Job, result: dict[str, Any]) -> None:
        res.results[job.id] = result
        if progress is not None:
            progress(job, result)

    todo: list[Job] = []
    for job in spec.jobs:
        prior = None if force else read_result(job, out)
        if prior is not None:
            done(job, prior)
        else:
            todo.append(job)
    try:
        if todo:
            if scheduler:
                run_dask(todo, str(out), force=force, scheduler=scheduler, on_result=done, timeout_s=scheduler_timeout)
            else:
                run_local(todo, str(out), force=force, workers=workers or default_workers(), on_result=done)
    except KeyboardInterrupt:
        res.interrupted = True
        raise
    finally:
        for job in spec.jobs:
            if job.id not in res.results and (late := read_result(job, out)) is not None:
                res.results[job.id] = {**late, "this_run": "ran"}  # finished in its worker, result not back yet
            if job.id not in res.results:
                reason = "interrupted before it finished" if res.interrupted else "not run"
                res.results[job.id] = {"job": job.id, "status": "interrupted", "this_run": "ran", "reason": reason,
                                       "row": failure_row(job, reason, float("nan"), status="interrupted")}
        res.wall_s = time.perf_counter() - t0
        rows = []
        for job in spec.jobs:
            row = dict(res.results[job.id]["row"])
            row["this_run"] = res.results[job.id].get("this_run", "ran")
            rows.append(row)
        res.table = table(rows)
        res.files = write_table(res.table, out)
        n_failed, n_int = res.count("failed"), res.count("interrupted")
        if n_int:
            status, reason = "failed", f"interrupted: {n_int} of {len(spec.jobs)} jobs did not finish"
        elif n_failed:
            status, reason = "failed", f"{n_failed} of {len(spec.jobs)} jobs failed (see summary.md)"
        else:
            status, reason = "complete", None
        _write_manifest(res, status, reason, executor=_executor_doc(workers, scheduler))
    return res


def _executor_doc(workers: int | None, scheduler: str | None) -> dict[str, Any]:
    if scheduler:
        return {"type": "dask", "scheduler": scheduler}
    return {"type": "local", "workers": workers or default_workers(), "start_method": "spawn"}


def _write_manifest(res: BatchResult, status: str, reason: str | None = None, **extra: Any) -> None:
    from uamtool.io.rundir.writer import write_group_manifest

    out = res.out
    jobs = []
    runs = []
    for job in res.spec.jobs:
        r = res.results.get(job.id)
        st = r["status"] if r else "pending"
        jobs.append({"id": job.id, "kind": job.kind, "path": str(job_dir(out, job.id).relative_to(out)), "status": st,
                     "reason": r.get("reason") if r else None})
        if st == "complete" and job.kind in ("replay", "simulate"):
            runs.append(job_dir(out, job.id))
    write_group_manifest(out, runs, kind="batch", config={"name": res.spec.name, "source": res.spec.source,
                                                          "n_jobs": len(res.spec.jobs), **extra},
                         status=status, reason=reason,
                         extra={"jobs": jobs, "summary": "summary.parquet", "wall_s": res.wall_s or None})
