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
whatever the length of the log. The pixels go through one shared-memory slot per frame in
flight, the rest (a small job, a small result) through a pipe per worker, written and read by
the main thread alone: no helper threads competing for the interpreter lock of the main
process, whose part is the one that does not shrink with more workers (the workers run at a
lower priority, :data:`WORKER_NICE`, so that it gets a core first). Until the workers have
started (each imports uamtool, about a second) the main process measures the frames itself.

The workers are started with ``spawn`` (a fresh interpreter: no OpenCV or numba threads
inherited from a fork; a script calling :func:`uamtool.replay.run.replay` with workers needs the
usual ``if __name__ == "__main__":`` guard), run OpenCV on one thread, ignore SIGINT (a Ctrl-C
reaches the whole process group; the main process stops at the next frame and stops them) and
exit by themselves when the main process disappears (their pipe closes; a watcher thread sees
their parent change).
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import os
import signal
import time
from collections import deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from types import TracebackType
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from uamtool.errors import UamtoolError
from uamtool.io.logs import LogFrame
from uamtool.io.logs import messages as M
from uamtool.io.logs.emission import EncodedImage
from uamtool.io.stop import check_stop, exit_with_parent, sigint_ignored_by_children
from uamtool.pipeline import Measurement, PoseEstimator, build_estimator, measure
from uamtool.vision import ObjectModel, PinholeCamera

__all__ = ["FRAMES_PER_AUTO_WORKER", "FRAMES_PER_WORKER", "CameraTrack", "FramePool", "Measured", "WorkerLost",
           "auto_workers", "camera_model", "default_workers"]

#: Frames queued or being measured per worker at any time (the bound on memory in flight).
FRAMES_PER_WORKER = 4
#: How much lower the workers' scheduling priority is than the main process's (``os.nice``).
WORKER_NICE = 10
#: Camera frames per worker that :func:`auto_workers` asks for: a worker costs about a second of
#: start-up (a fresh interpreter importing uamtool), a few hundred frames of one process.
FRAMES_PER_AUTO_WORKER = 500


def default_workers() -> int:
    """The usable cores of this process (``os.sched_getaffinity``; ``os.cpu_count`` where there is none)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def auto_workers(camera_frames: int) -> int:
    """The workers for a log of ``camera_frames`` frames when none are asked for: the usable cores,
    but one per :data:`FRAMES_PER_AUTO_WORKER` frames at most (1: one process, no worker)."""
    return max(1, min(default_workers(), camera_frames // FRAMES_PER_AUTO_WORKER))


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
    """One frame for a worker: its camera model (numbered), its image without pixels, and where they are."""

    generation: int
    camera: PinholeCamera
    image: EncodedImage  # ``data`` empty: the pixels are in shared-memory slot ``slot``
    keep_image: bool
    slot: int = -1
    shm_name: str = ""
    nbytes: int = 0


_NO_PIXELS = np.zeros(0, dtype=np.uint8)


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
class _Slots:
    """The worker's view of the main process's shared-memory slots (attached by name, again when replaced)."""

    def __init__(self) -> None:
        self.attached: dict[int, SharedMemory] = {}

    def pixels(self, slot: int, name: str, nbytes: int) -> np.ndarray:
        shm = self.attached.get(slot)
        if shm is None or shm.name != name:
            if shm is not None:
                shm.close()
            shm = self.attached[slot] = SharedMemory(name=name)
        return np.frombuffer(shm.buf, dtype=np.uint8, count=nbytes).copy()  # no view outlives the slot's turn

    def close(self) -> None:
        for shm in self.attached.values():
            shm.close()


def _worker_main(conn: Connection, main_pid: int, obj: ObjectModel, estimator_kwargs: Mapping[str, Any],
                 nice: int) -> None:
    """A worker: jobs from ``conn`` in order, a :class:`Measured` (or the exception) back for each; None ends it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # already, since sigint_ignored_by_children
    exit_with_parent(main_pid)
    cv2.setNumThreads(1)  # N workers on N cores, not N x cores OpenCV threads (the results do not depend on it)
    if nice:
        os.nice(nice)  # the main process's part is the one that does not shrink: it goes first for a core
    estimators: dict[int, PoseEstimator] = {}
    slots = _Slots()
    conn.send(("ready", os.getpid()))
    try:
        while True:
            try:
                job = conn.recv()
            except EOFError:  # the main process is gone
                return
            if job is None:
                return
            try:
                conn.send(("ok", _measure_job(job, slots, estimators, obj, estimator_kwargs)))
            except Exception as exc:  # noqa: BLE001 - raised in the main process at this frame's turn
                try:
                    conn.send(("error", exc))
                except Exception:  # noqa: BLE001 - an exception that does not pickle
                    conn.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))
    finally:
        slots.close()
        conn.close()


def _measure_job(job: _Job, slots: _Slots, estimators: dict[int, PoseEstimator], obj: ObjectModel,
                 estimator_kwargs: Mapping[str, Any]) -> Measured:
    """Decode and measure one frame (raises the decoding's LogError as the main process would)."""
    t0 = time.perf_counter()
    image = dataclasses.replace(job.image, data=slots.pixels(job.slot, job.shm_name, job.nbytes)).decode()
    t1 = time.perf_counter()
    est = estimators.get(job.generation)
    if est is None:  # a new camera model (jobs come in log order: the older models are done with)
        estimators.clear()
        est = estimators[job.generation] = build_estimator(obj, job.camera, **estimator_kwargs)
    m = measure(est, image)
    return Measured(m, image if job.keep_image else None, t1 - t0, time.perf_counter() - t1)


# -- the main side ---------------------------------------------------------------------------------------
class _WorkerHandle:
    """One worker process, the main process's end of its pipe, and how many of its results are due."""

    def __init__(self, ctx: Any, main_pid: int, obj: ObjectModel, estimator_kwargs: Mapping[str, Any],
                 nice: int) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(target=_worker_main, args=(child, main_pid, obj, dict(estimator_kwargs), nice),
                                   daemon=True, name="uamtool-replay-worker")
        with sigint_ignored_by_children():
            self.process.start()
        child.close()
        self.ready = False
        self.outstanding = 0

    def poll_ready(self) -> bool:
        """Whether the worker has started (its first message, ``ready``, consumed here)."""
        if not self.ready and self.conn.poll():
            self._take_ready(self.conn.recv())
        return self.ready

    def _take_ready(self, msg: Any) -> None:
        if msg[0] != "ready":  # pragma: no cover - the protocol's first message
            raise RuntimeError(f"replay worker: unexpected first message {msg[0]!r}")
        self.ready = True

    def send(self, job: _Job) -> None:
        self.conn.send(job)
        self.outstanding += 1

    def receive(self) -> tuple[str, Any]:
        """The worker's next result, ``("ok", Measured)`` or ``("error", exception)``; EOFError if it died."""
        if not self.ready:
            self._take_ready(self.conn.recv())
        msg = self.conn.recv()
        self.outstanding -= 1
        return msg

    def stop(self, timeout: float) -> None:
        """Ask the worker to end (after the frames it holds), terminate it if it does not, close the pipe."""
        with contextlib.suppress(OSError, ValueError):
            self.conn.send(None)
        self.process.join(timeout)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout)
        self.conn.close()


class FramePool:
    """``workers`` processes measuring frames; :meth:`measured` gives them back in log order.

    Use as a context manager: leaving it (normally, on an error or on a signal) stops the workers
    (each finishes the few frames it holds, within a second) and frees the shared memory.

    Args:
        obj: the observed object's markers.
        workers: the number of worker processes (>= 1).
        keep_images: send the decoded images back (for the Rerun scene).
        estimator_kwargs: further keyword arguments of :func:`uamtool.pipeline.build_estimator`.
        measure_while_starting: leave the frames that come before the workers have started to the
            caller (:meth:`measured`); False waits for them (every frame is measured by a worker).
        nice: how much lower the workers' scheduling priority is (``os.nice``; 0: the same).
    """

    def __init__(self, obj: ObjectModel, workers: int, *, keep_images: bool = False,
                 estimator_kwargs: Mapping[str, Any] | None = None, measure_while_starting: bool = True,
                 nice: int = WORKER_NICE) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers, self.keep_images = workers, keep_images
        self.measure_while_starting = measure_while_starting
        #: Frames measured by the workers so far (the others were left to the caller).
        self.frames_measured = 0
        #: Frames in flight at most: :data:`FRAMES_PER_WORKER` per worker, one shared-memory slot each.
        self.capacity = workers * FRAMES_PER_WORKER
        self._slots: list[SharedMemory | None] = [None] * self.capacity
        self._next_slot = 0
        self._handles: list[_WorkerHandle] = []
        ctx = multiprocessing.get_context("spawn")
        try:
            for _ in range(workers):
                self._handles.append(_WorkerHandle(ctx, os.getpid(), obj, estimator_kwargs or {}, nice))
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> FramePool:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Stop the workers and free the shared memory (idempotent)."""
        handles, self._handles = self._handles, []
        for h in handles:
            h.stop(timeout=10.0)
        for i, shm in enumerate(self._slots):
            if shm is not None:
                shm.close()
                shm.unlink()
                self._slots[i] = None

    @property
    def started(self) -> bool:
        """Whether every worker has started (until then :meth:`measured` may leave frames to the caller)."""
        return all(h.poll_ready() for h in self._handles)

    def _submit(self, job: _Job, pixels: np.ndarray) -> _WorkerHandle:
        """Copy the pixels into the next slot (its frame of :attr:`capacity` frames ago is back) and send the job
        to the worker with the fewest frames due."""
        i = self._next_slot
        self._next_slot = (i + 1) % self.capacity
        shm = self._slots[i]
        if shm is None or shm.size < pixels.size:
            if shm is not None:
                shm.close()
                shm.unlink()
            shm = self._slots[i] = SharedMemory(create=True, size=max(int(pixels.size), 1 << 20))
        np.frombuffer(shm.buf, dtype=np.uint8, count=pixels.size)[:] = pixels
        h = min(self._handles, key=lambda w: w.outstanding)
        h.send(dataclasses.replace(job, slot=i, shm_name=shm.name, nbytes=int(pixels.size)))
        return h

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
        flight: deque[tuple[LogFrame, PinholeCamera | None, _WorkerHandle, float]] = deque()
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
                encoded = frame.encoded
                assert encoded is not None and track.camera is not None
                frame.encoded = None
                if not flight and self.measure_while_starting and not self.started:  # measured here meanwhile
                    frame.image = encoded.decode()
                    yield frame, new_camera, None, time.perf_counter() - d0
                    continue
                job = _Job(track.generation, track.camera, dataclasses.replace(encoded, data=_NO_PIXELS),
                           self.keep_images)
                flight.append((frame, new_camera, self._submit(job, encoded.data), time.perf_counter() - d0))
            if not flight:
                break
            frame, new_camera, handle, t_read = flight.popleft()
            try:
                kind, value = handle.receive()
            except (EOFError, OSError):
                check_stop(f"at log time {frame.log_ns * 1e-9:.3f} s")  # killed with the main process: a stop
                raise WorkerLost(f"a replay worker process ended before measuring the frame at log time "
                                 f"{frame.log_ns * 1e-9:.3f} s (killed, or out of memory); run again with "
                                 "--workers 1 to replay in one process") from None
            if kind == "error":
                raise value
            self.frames_measured += 1
            yield frame, new_camera, value, t_read
        if read_error is not None:
            raise read_error
