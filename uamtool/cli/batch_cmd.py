"""``uamtool batch``: many replays, simulate sweeps and calibration checks, on a local pool or a Dask cluster."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from uamtool.cli._common import reports_errors


def register(app: typer.Typer) -> None:
    app.command("batch")(batch)


@reports_errors
def batch(
    sources: Annotated[list[str], typer.Argument(help="A batch TOML file, or globs of logs (quote them) to replay "
                                                 "or, with --calib, to check.")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Batch folder (default runs/<batch name>); "
                                             "re-running into it skips the complete jobs.")] = None,
    workers: Annotated[int | None, typer.Option("--workers", "-j", min=1, help="Local worker processes "
                                                "(default: the CPU cores).")] = None,
    scheduler: Annotated[str | None, typer.Option("--scheduler", help="Run on the Dask cluster at tcp://HOST:PORT "
                                                  "(needs uamtool[dask]; shared file system).")] = None,
    scheduler_timeout: Annotated[float, typer.Option("--scheduler-timeout", min=0.1, help="Seconds to wait for the "
                                                     "Dask scheduler to answer.")] = 10.0,
    force: Annotated[bool, typer.Option("--force", help="Run complete jobs again.")] = False,
    check: Annotated[Path | None, typer.Option("--check", help="Thresholds TOML: exit 3 when a job breaks one "
                                               "(or failed); writes JUnit XML.")] = None,
    junit: Annotated[Path | None, typer.Option("--junit", help="JUnit XML path (default <out>/junit.xml with "
                                               "--check).")] = None,
    topics: Annotated[Path | None, typer.Option("--topics", "-t", help="Topic map for the globbed logs (default: "
                                                "topics.toml next to each).")] = None,
    calib: Annotated[Path | None, typer.Option("--calib", help="Check the globbed logs against this stored "
                                               "calibration YAML (as `uamtool calib check`).")] = None,
    pattern: Annotated[str | None, typer.Option("--pattern", help="--calib target: chessboard:COLSxROWS:SQUARE or "
                                                "charuco:...")] = None,
    obj: Annotated[Path | None, typer.Option("--object", help="--calib target: marker layout TOML.")] = None,
    tolerance: Annotated[list[str] | None, typer.Option("--tolerance", help="--calib KEY=VALUE: reproj_px, f_px, "
                                                        "c_px, rot_deg, trans_mm.")] = None,
    name: Annotated[str | None, typer.Option("--name", help="Batch name (default: the batch file's name).")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="List the jobs and exit.")] = False,
) -> None:
    """Run replays, simulate sweeps and calibration checks as independent jobs; write a summary table."""
    from uamtool.batch import evaluate, jobs_from_logs, junit_xml, load_batch, load_thresholds, run_batch
    from uamtool.errors import CheckFailed, InputError, UamtoolError
    from uamtool.io.files import atomic_write

    if scheduler is not None and workers is not None:
        raise InputError("give --workers (local pool) or --scheduler (Dask cluster), not both")
    if scheduler is not None and not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise InputError(f"--scheduler {scheduler!r}: give the scheduler address, e.g. tcp://10.0.0.5:8786")
    thresholds = load_thresholds(check) if check is not None else None
    if len(sources) == 1 and sources[0].endswith(".toml"):
        if calib is not None or topics is not None:
            raise InputError("--calib/--topics apply to log globs; in a batch file use [[calib_check]] / topics = ...")
        spec = load_batch(sources[0])
    elif calib is not None:
        opts: dict[str, object] = {"expected": str(calib)}
        for key, value in (("pattern", pattern), ("object", str(obj) if obj else None),
                           ("topics", str(topics) if topics else None)):
            if value is not None:
                opts[key] = value
        if tolerance:
            from uamtool.vision.calibration import parse_tolerances

            tol = parse_tolerances(tolerance)
            opts["tolerance"] = tol
        spec = jobs_from_logs(sources, kind="calib_check", name=name or "calib", options=opts)
    else:
        opts = {"topics": str(topics)} if topics else {}
        spec = jobs_from_logs(sources, kind="replay", name=name or "batch", options=opts)
    if name:
        spec.name = name
    out = out or Path("runs") / spec.name
    if dry_run:
        for j in spec.jobs:
            print(f"{j.kind:12s} {j.id}")
        print(f"{len(spec.jobs)} jobs -> {out}")
        return

    try:  # SIGINT and SIGTERM (a CI runner's cancel) stop it as every command (uamtool.io.stop): 130 / 143
        result = _run_with_progress(run_batch, spec, out, workers, scheduler, force, scheduler_timeout)
    except KeyboardInterrupt:
        print(f"{out}: interrupted; the finished jobs are kept, re-run the same command to run the rest",
              file=sys.stderr)
        raise
    n = len(spec.jobs)
    print(f"{out}: {result.count('complete')} of {n} jobs complete ({result.skipped} skipped as already complete), "
          f"{result.count('failed')} failed, {result.wall_s:.1f} s; summary: {out / 'summary.md'}")
    for r in result.failed:
        print(f"FAILED {r['job']}: {r['reason']}")
    if thresholds is not None:
        rows = [result.results[j.id]["row"] for j in spec.jobs]
        verdicts = evaluate(rows, thresholds)
        target = junit or out / "junit.xml"
        wall = {j.id: float(result.results[j.id]["row"].get("wall_s") or 0.0) for j in spec.jobs}
        with atomic_write(target, encoding="utf-8") as f:
            f.write(junit_xml(spec.name, verdicts, wall))
        bad = [v for v in verdicts if not v.passed]
        for v in bad:
            print(f"CHECK {v.job}: {v.error or '; '.join(v.failures)}")
        print(f"check: {len(verdicts) - len(bad)} of {len(verdicts)} jobs pass {check}; JUnit XML: {target}")
        if bad:
            raise CheckFailed(f"batch check: {len(bad)} of {len(verdicts)} jobs break {check} (see {target})")
    elif result.failed:
        raise UamtoolError(f"batch: {len(result.failed)} of {n} jobs failed (see {out / 'summary.md'})")


def _run_with_progress(fn, spec, out, workers, scheduler, force, scheduler_timeout):  # noqa: ANN001, ANN202
    """Run with one progress line on stderr: jobs done of all, ok / skipped / failed; a line per failed job."""
    import time

    from uamtool.cli._common import ProgressReporter

    kw = dict(workers=workers, scheduler=scheduler, force=force, scheduler_timeout=scheduler_timeout)
    counts = {"ok": 0, "failed": 0, "skipped": 0}
    n = len(spec.jobs)
    t0 = time.perf_counter()
    with ProgressReporter("batch") as bar:
        if not bar.enabled:
            return fn(spec, out, **kw)
        bar.update(spec.name, f"batch {spec.name}: 0 of {n} jobs", completed=0, total=n)

        def progress(job, result) -> None:  # noqa: ANN001
            key = "skipped" if result.get("this_run") == "skipped" else ("ok" if result["status"] == "complete"
                                                                          else "failed")
            counts[key] += 1
            done = sum(counts.values())
            bar.update(spec.name, f"batch {spec.name}: {done} of {n} jobs ({counts['ok']} ok, {counts['skipped']} "
                                  f"skipped, {counts['failed']} failed), {time.perf_counter() - t0:.0f} s",
                       completed=done, total=n)
            if result["status"] == "failed":
                bar.message(f"failed {job.id}: {result['reason']}")

        return fn(spec, out, progress=progress, **kw)
