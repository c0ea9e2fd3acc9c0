"""Where :func:`uamtool.batch.job.run_job` runs: a local process pool or an existing Dask cluster.

Both executors take the same jobs and call ``on_result(result)`` as each finishes (in completion
order). Neither schedules anything itself: the local one is a
:class:`concurrent.futures.ProcessPoolExecutor` with the ``spawn`` start method (MuJoCo's EGL
contexts and OpenCV's threads do not survive ``fork``), the distributed one submits to a
``dask.distributed`` scheduler (``pip install 'uamtool[dask]'``). Workers of that cluster need
uamtool installed and the batch folder and inputs at the same paths (a shared file system).

On Ctrl-C the local pool's pending jobs are cancelled and its workers terminated (they ignore
SIGINT themselves, so the parent decides); a Dask cluster's pending jobs are cancelled. A job
that was running is left incomplete (its manifest never says complete) and runs again next time.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from uamtool.batch.job import run_job
from uamtool.batch.spec import Job
from uamtool.errors import ConfigError, InputError
from uamtool.io.stop import default_workers

__all__ = ["default_workers", "run_dask", "run_local"]

OnResult = Callable[[Job, dict[str, Any]], None]


#: One thread per worker process for the numeric libraries (what dask's nanny does by default): N workers on
#: N cores, not N x cores threads. A variable the user set is kept.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MUJOCO_GL": "egl"}


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    try:
        import cv2

        cv2.setNumThreads(1)
    except ImportError:  # pragma: no cover - opencv is a dependency
        pass


@contextlib.contextmanager
def _child_environment() -> Iterator[None]:
    """Set :data:`WORKER_ENV` (where unset) while worker processes are started; restore it after."""
    added = [k for k in WORKER_ENV if k not in os.environ]
    os.environ.update({k: WORKER_ENV[k] for k in added})
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _lost(job: Job, why: str, out: str) -> dict[str, Any]:
    """The result of a job whose worker was lost: complete if its run finished first, else failed."""
    from uamtool.batch.job import read_result
    from uamtool.batch.summary import failure_row

    done = read_result(job, out)
    if done is not None:
        return {**done, "this_run": "ran"}

    reason = f"the worker running the job was lost ({why}); re-run the batch to retry it"
    return {"job": job.id, "status": "failed", "this_run": "ran", "reason": reason,
            "row": failure_row(job, reason, float("nan"))}


def run_local(jobs: Sequence[Job], out: str, *, force: bool, workers: int, on_result: OnResult,
              start_method: str = "spawn") -> None:
    """Run ``jobs`` on ``workers`` local processes.

    A worker that dies (a crash in a native library) breaks the pool: the jobs it took down with
    it are tried once more in a fresh pool, then recorded as failed.
    """
    if workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    ctx = multiprocessing.get_context(start_method)
    pending = list(jobs)
    tries: dict[str, int] = {}
    with _child_environment():
        while pending:
            pending = _pool_round(pending, out, force, workers, on_result, ctx, tries)


def _pool_round(pending: list[Job], out: str, force: bool, workers: int, on_result: OnResult, ctx: Any,
                tries: dict[str, int]) -> list[Job]:
    """Run ``pending`` on one pool; returns the jobs to retry because the pool broke under them."""
    retry: list[Job] = []
    ex = ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=ctx, initializer=_worker_init)
    futures: dict[Future[Any], Job] = {ex.submit(run_job, j.to_dict(), out, force): j for j in pending}
    try:
        not_done = set(futures)
        while not_done:
            done, not_done = wait(not_done, return_when=FIRST_COMPLETED)
            for f in sorted(done, key=lambda f: futures[f].index):
                job = futures[f]
                exc = f.exception()
                if exc is None:
                    on_result(job, f.result())
                elif isinstance(exc, BrokenProcessPool) and tries.get(job.id, 0) == 0:
                    tries[job.id] = 1
                    retry.append(job)
                else:
                    on_result(job, _lost(job, f"{type(exc).__name__}: {exc}", out))
    except BaseException:
        _stop(ex, futures)
        raise
    ex.shutdown(wait=True)
    return sorted(retry, key=lambda j: j.index)


def _stop(ex: ProcessPoolExecutor, futures: dict[Future[Any], Job]) -> None:
    for f in futures:
        f.cancel()
    procs = list(getattr(ex, "_processes", {}).values())  # the workers running jobs now
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)
    ex.shutdown(wait=False, cancel_futures=True)


def run_dask(jobs: Sequence[Job], out: str, *, force: bool, scheduler: str, on_result: OnResult,
             timeout_s: float = 10.0) -> None:
    """Run ``jobs`` on the Dask cluster whose scheduler is at ``scheduler`` (``tcp://host:port``)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ConfigError("--scheduler needs dask.distributed: pip install 'uamtool[dask]'") from None
    try:
        client = Client(scheduler, timeout=f"{timeout_s}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {scheduler} ({type(exc).__name__}: {exc})") from None
    import uuid

    token = uuid.uuid4().hex[:8]
    futures = []
    try:
        by_key = {}
        for j in jobs:
            f = client.submit(run_job, j.to_dict(), out, force, key=f"uamtool-batch-{j.id}-{token}", pure=False,
                              retries=0)
            futures.append(f)
            by_key[f.key] = j
        for f in as_completed(futures, loop=client.loop):
            job = by_key[f.key]
            if f.status == "finished":
                on_result(job, f.result())
            else:
                exc = f.exception()
                on_result(job, _lost(job, f"{type(exc).__name__}: {exc}", out))
    except BaseException:
        if futures:
            client.cancel(futures)
        raise
    finally:
        client.close()
