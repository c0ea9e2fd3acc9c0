"""``uamtool replay --workers N``: each worker reads, associates and measures its own range of the log.

The main process cuts the replayed span into consecutive chunks of about :data:`FRAMES_PER_CHUNK`
camera frames (equal log-time spans, :meth:`uamtool.io.logs.LogSource.chunks`) and hands them out
in order to ``N`` worker processes, at most :data:`CHUNKS_PER_WORKER` each at a time (the one with
the fewest gets the next). A worker opens the log itself and reads its chunk on its own
(:meth:`~uamtool.io.logs.LogSource.chunk_events`: from a warm-up window before the chunk, on until
its last frame is out, looking up in the log what is needed from before the window), decodes and
measures each frame (:func:`uamtool.pipeline.measure`: detection, undistortion, multi-marker PnP)
with an estimator of its own per camera model (:func:`uamtool.pipeline.build_estimator`), and
sends back each frame (without its pixels, unless asked for) with its measurement, in batches.
The main process takes the chunks strictly in order, frame by frame as they arrive, and does
what carries across chunks: the frame index and ``t_rel`` offsets, the monotonic-stamp check
against the chunks before, the summaries merged (exact: integer sums), the camera model changes
(:class:`CameraTrack`), and the stateful part of each frame, as with one process: the tracking
prior, the controller, the recording and the tables (docs/design.md "Parallel replay"). Each
worker computes what one process computes for those frames, so the tables are the same bit for
bit. An error in a chunk is raised after the frames before it, where one process raises it;
where the log is damaged, the frames before the damage are kept, as with one process.

Memory stays bounded: at most :data:`CHUNKS_PER_WORKER` chunks per worker are in flight (fewer
frames each when the decoded images come back for Rerun, :data:`FRAMES_PER_CHUNK_WITH_IMAGES`).
The pipes are read by the main thread alone, between frames. While no worker has started (each
imports uamtool, about a second, and loads numba's cache at its first frame) the main process
reads and measures the next chunk itself; chunks are handed to the workers once they have started.

The workers are started with ``spawn`` (a fresh interpreter: no OpenCV or numba threads
inherited from a fork; a script calling :func:`uamtool.replay.run.replay` with workers needs the
usual ``if __name__ == "__main__":`` guard), run OpenCV on one thread at a lower priority
(:data:`WORKER_NICE`: the main process's part, the one that does not shrink, gets a core first),
ignore SIGINT (a Ctrl-C reaches the whole process group; the main process stops at the next frame
and stops them) and exit by themselves when the main process disappears (their pipe closes; a
watcher thread sees their parent change).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import signal
import time
from collections import deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from uamtool.errors import UamtoolError
from uamtool.io.logs import LogFrame, LogSource, TopicMap, open_log
from uamtool.io.logs import messages as M
from uamtool.io.logs.emission import Chunk, ChunkCamera, ChunkCheck, ChunkJoin
from uamtool.io.stop import check_stop, default_workers, exit_with_parent, sigint_ignored_by_children
from uamtool.pipeline import Measurement, PoseEstimator, build_estimator, measure
from uamtool.vision import ObjectModel, PinholeCamera

__all__ = ["CHUNKS_PER_WORKER", "FRAMES_PER_AUTO_WORKER", "FRAMES_PER_CHUNK", "FRAMES_PER_CHUNK_WITH_IMAGES",
           "CameraTrack", "FramePool", "LogSpec", "Measured", "WorkerLost", "auto_workers", "camera_model",
           "default_workers"]

#: Camera frames per chunk (16 s at 25 frames/s): long enough that the warm-up read before each chunk
#: (about 1 s) costs little; the last chunks are four times shorter, so that the workers finish together.
FRAMES_PER_CHUNK = 400
#: Camera frames per chunk when the decoded images come back (for the Rerun scene): memory in flight.
FRAMES_PER_CHUNK_WITH_IMAGES = 16
#: Chunks handed to a worker at a time (the one it reads and the next): the bound on memory in flight.
CHUNKS_PER_WORKER = 2
#: How much lower the workers' scheduling priority is than the main process's (``os.nice``).
WORKER_NICE = 10
#: Camera frames per worker that :func:`auto_workers` asks for: a worker costs about a second of
#: start-up (a fresh interpreter importing uamtool), a few hundred frames of one process.
FRAMES_PER_AUTO_WORKER = 500
#: A worker sends its results when it has this many, or after :data:`_BATCH_S` s.
_BATCH = 32
_BATCH_S = 0.05


def auto_workers(camera_frames: int) -> int:
    """The workers for a log of ``camera_frames`` frames when none are asked for: the usable cores,
    but one per :data:`FRAMES_PER_AUTO_WORKER` frames at most (1: one process, no worker)."""
    return max(1, min(default_workers(), camera_frames // FRAMES_PER_AUTO_WORKER))


def camera_model(info: M.CameraInfo) -> PinholeCamera:
    """The camera model of a log's CameraInfo (the distortion model kept; ROS's empty name is plumb_bob)."""
    return PinholeCamera(K=np.asarray(info.K), distortion=np.asarray(info.D), width=int(info.width),
                         height=int(info.height), distortion_model=info.distortion_model or "plumb_bob")


def _camera_key(info: M.CameraInfo) -> bytes:
    """What makes a camera model: the intrinsics, the distortion, the image size and the distortion model."""
    return (np.asarray(info.K, dtype=float).tobytes() + np.asarray(info.D, dtype=float).tobytes()
            + f"{int(info.width)}x{int(info.height)}:{info.distortion_model or 'plumb_bob'}".encode())


class CameraTrack:
    """Which camera model each frame of a log is measured with, decided in log order.

    A new model starts when the CameraInfo's intrinsics, distortion, image size or distortion model
    change; :meth:`update` returns it then (and for the first frame), None while they stay the same.
    The model of a frame depends on its CameraInfo alone, so a worker measuring a chunk uses the
    model the main process's pipeline switches to.
    """

    def __init__(self) -> None:
        self.key: bytes | None = None
        self.generation = -1
        self.camera: PinholeCamera | None = None

    def update(self, frame: LogFrame) -> PinholeCamera | None:
        key = _camera_key(frame.camera)
        if key == self.key:
            return None
        self.key, self.generation = key, self.generation + 1
        self.camera = camera_model(frame.camera)
        return self.camera


@dataclass(frozen=True)
class LogSpec:
    """What a worker needs to open the log as the main process did (:func:`uamtool.io.logs.open_log`)."""

    path: Path
    topic_map: TopicMap
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Measured:
    """A worker's result for one frame: the measurement, the decoded image when asked for, the times (s)
    (``decode_s``: reading, associating and decoding it)."""

    measurement: Measurement
    image: NDArray[Any] | None
    decode_s: float
    measure_s: float


class WorkerLost(UamtoolError):
    """A worker process ended without its result (killed, out of memory)."""


class _Measurer:
    """Decode and measure frames with an estimator per camera model (built once each)."""

    def __init__(self, obj: ObjectModel, estimator_kwargs: Mapping[str, Any], keep_images: bool) -> None:
        self.obj, self.kwargs, self.keep_images = obj, dict(estimator_kwargs), keep_images
        self.estimators: dict[bytes, PoseEstimator] = {}

    def __call__(self, frame: LogFrame, read_s: float) -> Measured:
        encoded = frame.encoded
        assert encoded is not None
        frame.encoded = None
        t0 = time.perf_counter()
        image = encoded.decode()
        t1 = time.perf_counter()
        key = _camera_key(frame.camera)
        est = self.estimators.get(key)
        if est is None:
            if len(self.estimators) > 4:
                self.estimators.clear()
            est = self.estimators[key] = build_estimator(self.obj, camera_model(frame.camera), **self.kwargs)
        m = measure(est, image)
        return Measured(m, image if self.keep_images else None, read_s + t1 - t0, time.perf_counter() - t1)


def _chunk_results(src: LogSource, chunk: Chunk, measurer: _Measurer) -> Iterator[Any]:
    """The events of one chunk: its frames measured, the checks and first camera time in order with them,
    then ``("end", report)``."""
    t0 = time.perf_counter()
    for ev in src.chunk_events(chunk, encoded=True):
        if isinstance(ev, LogFrame):
            yield ("frame", ev, measurer(ev, time.perf_counter() - t0))
            t0 = time.perf_counter()
        else:
            yield ev
    assert src.chunk_report is not None
    yield ("end", src.chunk_report)


# -- the worker side -------------------------------------------------------------------------------------
def _picklable(exc: Exception) -> Exception:
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001 - an exception that does not pickle
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def _worker_main(conn: Connection, main_pid: int, spec: LogSpec, obj: ObjectModel,
                 estimator_kwargs: Mapping[str, Any], keep_images: bool, nice: int) -> None:
    """A worker: chunks from ``conn`` in order, their events back in batches (or the exception); None ends it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # already, since sigint_ignored_by_children
    exit_with_parent(main_pid)
    cv2.setNumThreads(1)  # N workers on N cores, not N x cores OpenCV threads (the results do not depend on it)
    if nice:
        os.nice(nice)  # the main process's part is the one that does not shrink: it goes first for a core
    measurer = _Measurer(obj, estimator_kwargs, keep_images)
    src: LogSource | None = None
    conn.send(("ready", os.getpid()))
    try:
        while True:
            try:
                chunk = conn.recv()
            except EOFError:  # the main process is gone
                return
            if chunk is None:
                return
            batch: list[Any] = []
            sent = time.perf_counter()
            try:
                if src is None:
                    src = open_log(spec.path, spec.topic_map, **spec.options)
                for ev in _chunk_results(src, chunk, measurer):
                    if isinstance(ev, tuple) and ev[0] == "end":
                        if batch:
                            conn.send(("events", chunk.index, batch))
                        conn.send(("end", chunk.index, ev[1]))
                        break
                    batch.append(ev)
                    if len(batch) >= _BATCH or time.perf_counter() - sent > _BATCH_S:
                        conn.send(("events", chunk.index, batch))
                        batch, sent = [], time.perf_counter()
            except Exception as exc:  # noqa: BLE001 - raised in the main process at this point of the chunk
                conn.send(("events", chunk.index, batch))
                conn.send(("error", chunk.index, _picklable(exc)))
    finally:
        if src is not None:
            src.close()
        conn.close()


# -- the main side ---------------------------------------------------------------------------------------
class _WorkerHandle:
    """One worker process, the main process's end of its pipe, and the chunks it holds."""

    def __init__(self, ctx: Any, main_pid: int, spec: LogSpec, obj: ObjectModel, estimator_kwargs: Mapping[str, Any],
                 keep_images: bool, nice: int) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(target=_worker_main,
                                   args=(child, main_pid, spec, obj, dict(estimator_kwargs), keep_images, nice),
                                   daemon=True, name="uamtool-replay-worker")
        with sigint_ignored_by_children():
            self.process.start()
        child.close()
        self.ready = False
        self.lost = False
        self.chunks: list[int] = []

    def send(self, chunk: Chunk) -> None:
        self.conn.send(chunk)
        self.chunks.append(chunk.index)

    def stop(self, timeout: float) -> None:
        """Ask the worker to end, terminate it if it does not at once (it may be inside a chunk), close the pipe."""
        with contextlib.suppress(OSError, ValueError):
            self.conn.send(None)
        self.process.join(0.2 if self.chunks else timeout)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout)
        self.conn.close()


class FramePool:
    """``workers`` processes reading and measuring chunks of a log; :meth:`measured` gives the frames in log order.

    Use as a context manager: leaving it (normally, on an error or on a signal) stops the workers.

    Args:
        obj: the observed object's markers.
        workers: the number of worker processes (>= 1).
        spec: how to open the log (the path, the topic map, the options of :func:`~uamtool.io.logs.open_log`).
        keep_images: send the decoded images back (for the Rerun scene).
        estimator_kwargs: further keyword arguments of :func:`uamtool.pipeline.build_estimator`.
        measure_while_starting: the main process reads and measures the next chunk itself while no
            worker has started (the chunks go to started workers only); False leaves every chunk to
            the workers.
        nice: how much lower the workers' scheduling priority is (``os.nice``; 0: the same).
        chunk_frames: camera frames per chunk (default :data:`FRAMES_PER_CHUNK`, or
            :data:`FRAMES_PER_CHUNK_WITH_IMAGES` with ``keep_images``).
    """

    def __init__(self, obj: ObjectModel, workers: int, *, spec: LogSpec | None = None, keep_images: bool = False,
                 estimator_kwargs: Mapping[str, Any] | None = None, measure_while_starting: bool = True,
                 nice: int = WORKER_NICE, chunk_frames: float | None = None) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if spec is None:
            raise ValueError("FramePool needs the log's spec (LogSpec)")
        self.workers, self.keep_images = workers, keep_images
        self.measure_while_starting = measure_while_starting
        self.chunk_frames = chunk_frames or (FRAMES_PER_CHUNK_WITH_IMAGES if keep_images else FRAMES_PER_CHUNK)
        #: Frames measured by the workers so far (the others by the main process).
        self.frames_measured = 0
        self._local = _Measurer(obj, estimator_kwargs or {}, keep_images)
        self._handles: list[_WorkerHandle] = []
        self._events: dict[int, deque[Any]] = {}
        self._chunks: list[Chunk] = []
        self._next = 0
        self._last_log: int | None = None
        ctx = multiprocessing.get_context("spawn")
        try:
            for _ in range(workers):
                self._handles.append(_WorkerHandle(ctx, os.getpid(), spec, obj, estimator_kwargs or {}, keep_images,
                                                   nice))
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> FramePool:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Stop the workers (idempotent)."""
        handles, self._handles = self._handles, []
        for h in handles:
            h.stop(timeout=10.0)

    @property
    def started(self) -> bool:
        """Whether every worker has started."""
        self._pump(0.0)
        return all(h.ready for h in self._handles)

    # -- the pipes -------------------------------------------------------------------------------------------
    def _dispatch(self) -> None:
        """Hand out the next chunks, in order, to the workers holding the fewest (at most CHUNKS_PER_WORKER);
        with ``measure_while_starting``, only to the workers that have started."""
        while self._next < len(self._chunks):
            live = [h for h in self._handles if not h.lost and (h.ready or not self.measure_while_starting)]
            if not live:
                return
            h = min(live, key=lambda w: len(w.chunks))
            if len(h.chunks) >= CHUNKS_PER_WORKER:
                return
            chunk = self._chunks[self._next]
            self._events[chunk.index] = deque()
            h.send(chunk)
            self._next += 1

    def _pump(self, timeout: float) -> None:
        """Read every message the workers have sent (waiting up to ``timeout`` s for one) into the chunks' queues."""
        conns = {h.conn: h for h in self._handles if not h.lost}
        if not conns:
            return
        for conn in wait(list(conns), timeout):
            h = conns[conn]  # type: ignore[index]
            try:
                while conn.poll():  # type: ignore[union-attr]
                    self._take(h, conn.recv())  # type: ignore[union-attr]
            except (EOFError, OSError):
                h.lost = True
                for k in h.chunks:
                    self._events[k].append(("lost",))
                h.chunks.clear()
        self._dispatch()

    def _take(self, h: _WorkerHandle, msg: tuple[Any, ...]) -> None:
        kind = msg[0]
        if kind == "ready":
            h.ready = True
        elif kind == "events":
            self._events[msg[1]].extend(msg[2])
        else:  # "end" or "error": the chunk is done
            self._events[msg[1]].append(("end", msg[2]) if kind == "end" else ("error", msg[2]))
            h.chunks.remove(msg[1])

    def _chunk_events(self, k: int) -> Iterator[Any]:
        """Chunk ``k``'s events in order, as they arrive."""
        while k not in self._events:  # not handed out yet: a worker is busy with the chunks before
            if all(h.lost for h in self._handles):
                self._lost()
            self._wait()
        q = self._events[k]
        while True:
            while not q:
                self._wait()
            ev = q.popleft()
            if isinstance(ev, tuple) and ev[0] == "lost":
                self._lost()
            yield ev
            if isinstance(ev, tuple) and ev[0] in ("end", "error"):
                del self._events[k]
                return

    def _wait(self) -> None:
        check_stop(None if self._last_log is None else f"at log time {self._last_log * 1e-9:.3f} s")
        self._pump(0.1)

    def _lost(self) -> None:
        check_stop(f"at log time {(self._last_log or 0) * 1e-9:.3f} s")  # killed with the main process: a stop
        raise WorkerLost("a replay worker process ended before sending its frames (killed, or out of memory); "
                         "run again with --workers 1 to replay in one process")

    # -- the frames --------------------------------------------------------------------------------------------
    def measured(self, src: LogSource) -> Iterator[tuple[LogFrame, PinholeCamera | None, Measured, float]]:
        """``(frame, new camera model or None, its measurement, wait time in s)`` in log order, for ``src``'s span.

        ``src`` is the main process's open log (not iterated): its :attr:`~uamtool.io.logs.LogSource.summary`
        receives the chunks' summaries, its reader the damage where the log stops being readable.
        An error in a chunk is raised after the frames before it; a signal or an error of the caller
        stops the workers (leave the context).
        """
        self._chunks = src.chunks(self.chunk_frames, taper=self.workers)
        self._next = 0
        self._pump(0.0)
        track = CameraTrack()
        join = ChunkJoin(src)
        for chunk in self._chunks:
            here = self._next == chunk.index and self.measure_while_starting  # no worker has started: read it here
            self._next += here
            events = _chunk_results(src, chunk, self._local) if here else self._chunk_events(chunk.index)
            t0 = time.perf_counter()
            for ev in events:
                if isinstance(ev, ChunkCheck):
                    join.check(ev)
                elif isinstance(ev, ChunkCamera):
                    join.camera(ev)
                elif ev[0] == "frame":
                    frame = join.frame(ev[1])
                    self.frames_measured += not here
                    self._last_log = frame.log_ns
                    yield frame, track.update(frame), ev[2], time.perf_counter() - t0
                    if here:
                        self._pump(0.0)  # the workers' first results, so that they go on
                    t0 = time.perf_counter()
                elif ev[0] == "error":
                    raise ev[1]
                elif join.end(chunk, ev[1]):  # "end": the log stops being readable in this chunk
                    return
