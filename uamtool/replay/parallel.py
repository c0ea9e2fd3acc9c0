"""``uamtool replay --workers N``: the stateless half of each frame in worker processes.

The main process reads the log once, front to back, and associates the streams
(:meth:`uamtool.io.logs.LogSource.frames` with ``encoded=True``: the images are left undecoded);
:class:`FramePool` hands each frame's image to one of ``N`` worker processes, which decode it
and measure it (:func:`uamtool.pipeline.measure`: detection, undistortion, multi-marker PnP) with
an estimator of their own, built once per camera model by :func:`uamtool.pipeline.build_estimator`.
The results come back in log order and the main process runs the stateful part on them, as with
one process: the tracking prior, the controller, the recording and the tables
(docs/design.md "Parallel replay"). Since the workers compute exactly what the pipeline would
compute itself (the same function on the same pixels), the tables are the same bit for bit.

At most :data:`FRAMES_PER_WORKER` frames per worker are in flight, so memory stays bounded
whatever the length of the log. The workers are started with ``spawn`` (a fresh interpreter: no
OpenCV or numba threads inherited from a fork), ignore SIGINT (a Ctrl-C reaches the whole process
group; the main process stops at the next frame and shuts them down) and exit by themselves when
the main process disappears (a watcher thread sees their parent change).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Iterator, Mapping
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uamtool.errors import UamtoolError
from uamtool.io.logs import LogFrame
from uamtool.io.logs import messages as M
from uamtool.io.logs.emission import EncodedImage
from uamtool.io.stop import check_stop
from uamtool.pipeline import Measurement, PoseEstimator, build_estimator, measure
from uamtool.vision import ObjectModel, PinholeCamera

__all__ = ["FRAMES_PER_WORKER", "CameraTrack", "FramePool", "Measured", "WorkerLost", "camera_model",
           "default_workers", "exit_with_parent"]

#: Frames queued or being measured per worker at any time (the bound on memory in flight).
FRAMES_PER_WORKER = 4
#: How often a worker checks that the main process is still there (s).
_WATCH_S = 0.5


def default_workers() -> int:
    """The usable cores of this process (``os.sched_getaffinity``; ``os.cpu_count`` where there is none)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def camera_model(info: M.CameraInfo) -> PinholeCamera:
    """The camera model of a log's CameraInfo (the distortion model kept; ROS's empty name is plumb_bob)."""
    return PinholeCamera(K=np.asarray(info.K), distortion=np.asarray(info.D), width=int(info.width),
                         height=int(info.height), distortion_model=info.distortion_model or "plumb_bob")


class CameraTrack:
    """Which camera model each frame of a log is measured with, decided in log order.

    A new model starts when the intrinsics (K, D) change; :meth:`update` returns it then (and for
    the first frame), None while they stay the same. Its ``generation`` numbers the models, so a
    worker builds the estimator of each one once.
    """

    def __init__(self) -> None:
        self.key: bytes | None = None
        self.generation = -1
        self.camera: PinholeCamera | None = None

    def update(self, frame: LogFrame) -> PinholeCamera | None:
        key = np.asarray(frame.camera.K).tobytes() + np.asarray(frame.camera.D).tobytes()
        if key == self.key:
            return None
        self.key, self.generation = key, self.generation + 1
        self.camera = camera_model(frame.camera)
        return self.camera


@dataclass(frozen=True)
class _Job:
    generation: int
    camera: PinholeCamera
    image: EncodedImage
    keep_image: bool


@dataclass(frozen=True)
class Measured:
    """A worker's result for one frame: the measurement, the decoded image when asked for, the times (s)."""

    measurement: Measurement
    image: NDArray[Any] | None
    decode_s: float
    measure_s: float


class WorkerLost(UamtoolError):
    """A worker process ended without its result (killed, out of memory)."""


# -- the worker side -------------------------------------------------------------------------------------
class _Worker:
    """The state of one worker process: the object, its estimator keyword arguments, an estimator per camera."""

    obj: ObjectModel | None = None
    kwargs: dict[str, Any] = {}
    estimators: dict[int, PoseEstimator] = {}


def _watch_parent(ppid: int) -> None:
    while True:
        time.sleep(_WATCH_S)
        if os.getppid() != ppid:
            os._exit(1)


def exit_with_parent(main_pid: int) -> None:
    """In a ``spawn`` worker: exit as soon as the main process ``main_pid`` (its parent) is gone.

    Checked now (the main process may have been killed while this one was importing) and then
    every :data:`_WATCH_S` s by a daemon thread: no orphan outlives a killed main process.
    """
    if os.getppid() != main_pid:
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(main_pid,), daemon=True, name="uamtool-parent-watch").start()


def _init_worker(main_pid: int, obj: ObjectModel, estimator_kwargs: Mapping[str, Any]) -> None:
    """Worker start-up: SIGINT ignored (the main process decides when to stop), the main process watched.

    ``main_pid`` is the pool's creator, this process's parent (``spawn``): compared with
    ``os.getppid()``, so that a main process killed while this one was still importing is seen too.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    exit_with_parent(main_pid)
    _Worker.obj, _Worker.kwargs, _Worker.estimators = obj, dict(estimator_kwargs), {}


def _ready() -> int:
    """A first, empty task: done once a worker has started (imported uamtool, run its initializer)."""
    return os.getpid()


def _measure_job(job: _Job) -> Measured:
    """Decode and measure one frame in a worker (raises the decoding's LogError as the main process would)."""
    t0 = time.perf_counter()
    image = job.image.decode()
    t1 = time.perf_counter()
    est = _Worker.estimators.get(job.generation)
    if est is None:
        assert _Worker.obj is not None
        _Worker.estimators = {job.generation: build_estimator(_Worker.obj, job.camera, **_Worker.kwargs)}
        est = _Worker.estimators[job.generation]
    m = measure(est, image)
    return Measured(m, image if job.keep_image else None, t1 - t0, time.perf_counter() - t1)


# -- the main side ---------------------------------------------------------------------------------------
class FramePool:
    """``workers`` processes measuring frames; :meth:`measured` gives them back in log order.

    Use as a context manager: leaving it (normally, on an error or on a signal) cancels what is
    queued and waits for the workers to exit.

    Args:
        obj: the observed object's markers.
        workers: the number of worker processes (>= 1).
        keep_images: send the decoded images back (for the Rerun scene).
        estimator_kwargs: further keyword arguments of :func:`uamtool.pipeline.build_estimator`.
        measure_while_starting: leave the frames that come before the workers have started to the
            caller (:meth:`measured`); False waits for them (every frame is measured by a worker).
    """

    def __init__(self, obj: ObjectModel, workers: int, *, keep_images: bool = False,
                 estimator_kwargs: Mapping[str, Any] | None = None, measure_while_starting: bool = True) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers, self.keep_images = workers, keep_images
        self.measure_while_starting = measure_while_starting
        #: Frames measured by the workers so far (the others were left to the caller).
        self.frames_measured = 0
        self.capacity = workers * FRAMES_PER_WORKER
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_init_worker,
                                         initargs=(os.getpid(), obj, dict(estimator_kwargs or {})))
        self._starting = [self._pool.submit(_ready) for _ in range(workers)]  # start every worker now

    def __enter__(self) -> FramePool:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Cancel the frames not started and wait for the workers to exit (idempotent)."""
        self._pool.shutdown(wait=True, cancel_futures=True)

    @property
    def started(self) -> bool:
        """Whether every worker has started (until then :meth:`measured` leaves frames to the caller)."""
        if self._starting and all(f.done() for f in self._starting):
            for f in self._starting:
                f.result()  # a worker that could not start raises here
            self._starting = []
        return not self._starting

    def measured(self, frames: Iterator[LogFrame]) -> Iterator[tuple[LogFrame, PinholeCamera | None, Measured | None,
                                                                      float]]:
        """``(frame, new camera model or None, its measurement, read time in s)`` in log order.

        While the workers are starting (a second or so: each imports uamtool) the frames come
        decoded (``frame.image``) with no measurement, for the caller's pipeline to measure itself,
        as with one process; the result is the same either way. Reads ahead at most
        :attr:`capacity` frames. An error reading the log is raised after the frames read before
        it have been given, as a single process would; a signal or an error of the caller stops
        the read-ahead at once.
        """
        track = CameraTrack()
        flight: deque[tuple[LogFrame, PinholeCamera | None, Future[Measured], float]] = deque()
        read_error: Exception | None = None
        done = False
        while True:
            while not done and len(flight) < self.capacity:
                d0 = time.perf_counter()
                try:
                    frame = next(frames, None)
                except Exception as exc:  # noqa: BLE001 - raised once the frames before it are committed
                    read_error, done = exc, True
                    break
                if frame is None:
                    done = True
                    break
                new_camera = track.update(frame)
                assert frame.encoded is not None and track.camera is not None
                if not flight and self.measure_while_starting and not self.started:  # measured here meanwhile
                    frame.image, frame.encoded = frame.encoded.decode(), None
                    t_read = time.perf_counter() - d0
                    yield frame, new_camera, None, t_read
                    continue
                job = _Job(track.generation, track.camera, frame.encoded, self.keep_images)
                frame.encoded = None  # the pixels travel with the job only
                flight.append((frame, new_camera, self._pool.submit(_measure_job, job), time.perf_counter() - d0))
            if not flight:
                break
            frame, new_camera, future, t_read = flight.popleft()
            try:
                result = future.result()
            except BrokenProcessPool:
                check_stop(f"at log time {frame.log_ns * 1e-9:.3f} s")  # killed with the main process: a stop
                raise WorkerLost(f"a replay worker process ended before measuring the frame at log time "
                                 f"{frame.log_ns * 1e-9:.3f} s (killed, or out of memory); run again with "
                                 "--workers 1 to replay in one process") from None
            self.frames_measured += 1
            yield frame, new_camera, result, t_read
        if read_error is not None:
            raise read_error
