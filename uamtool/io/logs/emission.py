"""Emission: camera frames of a ROS log with every other stream associated (:class:`LogFrame`).

``open_log(path, topic_map)`` opens a ROS 1 ``.bag`` (compressed chunks too), a ROS 2 bag folder
(sqlite3 or mcap storage) or a bare ``.mcap``/``.db3`` file with ``rosbags.highlevel.AnyReader``
and returns a :class:`LogSource`. :meth:`LogSource.frames` yields one :class:`LogFrame` per
camera frame, in log order, with the base pose, IMU rate ϖ, joint state, recorded command and
ground truth already associated to the frame time. The log is read once, front to back, with
bounded buffers (never the whole log in memory). :meth:`LogSource.chunk_events` reads one
range (:class:`Chunk`) of the frames on its own instead, and :class:`ChunkJoin` joins the
ranges, taken in order, into what one pass gives (``replay --workers``, :mod:`uamtool.replay.parallel`).

Example (what ``uamtool replay`` does)::

    from uamtool.io.logs import open_log, load_topic_map

    with open_log("flight.bag", load_topic_map("flight.toml"), t_max_diff=0.02) as src:
        for f in src.frames():
            step = pipeline.step(f.inputs())      # uamtool.pipeline.Pipeline
            ...
        print(src.summary.text())          # "N of M frames used, Δt statistics, drops and why"

Each :class:`LogFrame` converts to the shared pipeline's input with :meth:`LogFrame.inputs`
(``uamtool.pipeline.FrameInputs``: t, T_world_body, q, omega_body, image).

Time: each message has a header stamp and a log (receive) time; both are kept. The time base
(``time_source``) is ``"header"`` (default; messages without a header use log time) or ``"log"``.
``t_offset`` (s) is added to camera times before association. ``start``/``end`` (s) are measured
from the log's first message (log time) and select the camera frames replayed.

Association (``association="interpolate"``, the default): for a frame at t, the base pose and
the ground-truth poses are interpolated between the samples that bracket t (linear position,
slerp rotation), the joints linearly; ω_body is the mean of the gyro samples in the frame
interval (t_prev, t], 0.5 s back at most (the nearest sample when there is none), and ϖ = (R_world_body ω_body)[0:2]
(:func:`uamtool.pipeline.varpi_from_gyro`, the pipeline's own conversion).
The nearest sample must be within ``t_max_diff`` or the frame is dropped (and counted with the
reason). ``association="latest"`` takes the last sample *received* (log time) before the frame
instead (for the IMU: that one sample). ``association`` may also be a mapping per stream
(``"base_pose"``, ``"joints"``, ``"imu"``, ``"groundtruth"``; missing ones interpolate).
Recorded commands and control states are always the nearest within ``t_max_diff``.
uamtool's simulator feeds its pipeline the last mocap and joint samples received and the mean of
the gyro samples taken since the previous frame, so its recordings replay exactly with ``time_source="header"`` and
``association={"base_pose": "latest", "joints": "latest", "imu": "interpolate"}``
(:data:`~uamtool.io.logs.association.SIMULATOR_ASSOCIATION`). The buffers and the association
are :mod:`uamtool.io.logs.association`; opening and reading the log :mod:`uamtool.io.logs.reader`.

Errors: every problem with the input is a :class:`~uamtool.errors.LogError` with one line naming
the file, the topic and the time (missing topics, a camera without CameraInfo or calibration,
unknown image encodings, images over ``max_pixels``, stamps going backwards, an empty log). A
CameraInfo published once, before ``start``, still counts (it is looked up in the log). A
truncated or partly corrupt log is read up to the damage (:mod:`uamtool.io.logs.salvage`):
the frames before it are yielded and :attr:`LogSource.damage` says where it stopped. IMU, pose
and joint samples with NaN/inf are skipped and counted, never propagated.
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter, deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from uamtool.errors import ConfigError, LogError
from uamtool.geometry import quat_to_matrix
from uamtool.io.inputs import check_image_size
from uamtool.io.logs import messages as M
from uamtool.io.logs.association import (IMU_WINDOW_NS, Associator, PendingFrame, RunningStats, association_modes,
                                         backwards_error)
from uamtool.io.logs.reader import (Damage, LogReader, check_log, format_time, message_time, open_reader,
                                    read_messages)
from uamtool.io.logs.topicmap import PoseStream, TopicMap, load_topic_map, propose_topic_map
from uamtool.pipeline import FrameInputs, varpi_from_gyro

__all__ = ["Chunk", "ChunkCamera", "ChunkCheck", "ChunkJoin", "ChunkReport", "EncodedImage", "LogFrame", "LogSource",
           "ReplaySummary", "open_log", "read_in_chunks"]


@dataclass
class EncodedImage:
    """A camera message's pixels before decoding: what :meth:`decode` needs, and it pickles.

    :meth:`LogSource.frames` with ``encoded=True`` leaves this in :attr:`LogFrame.encoded` instead
    of decoding, so that another process can decode it (``uamtool replay --workers``); decoding
    here or there is the same call and raises the same :class:`~uamtool.errors.LogError`.

    Attributes:
        msgtype: ``sensor_msgs/msg/Image`` or ``sensor_msgs/msg/CompressedImage``.
        data: the message's byte buffer (uint8).
        height, width, step, encoding, is_bigendian: the ``Image`` fields (unused for a compressed image).
        format: the ``CompressedImage`` format (empty for a raw image).
        max_pixels: images larger than this are refused (None: :data:`uamtool.io.inputs.MAX_PIXELS`).
        where: ``"<log>: <topic> at log time <t>"`` for a size refusal; ``bad_encoding``: the
            prefix of an undecodable image's error.
    """

    msgtype: str
    data: np.ndarray
    height: int = 0
    width: int = 0
    step: int = 0
    encoding: str = ""
    is_bigendian: int = 0
    format: str = ""
    max_pixels: int | None = None
    where: str = ""
    bad_encoding: str = ""

    @classmethod
    def from_message(cls, msg: Any, msgtype: str, *, max_pixels: int | None, where: str,
                     bad_encoding: str) -> EncodedImage:
        """The pixels of a deserialised image message; a raw ``Image`` over ``max_pixels`` is refused here,
        before its pixels are touched."""
        data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
        if msgtype == "sensor_msgs/msg/Image":
            check_image_size((int(msg.height), int(msg.width)), max_pixels, where)
            return cls(msgtype, data, int(msg.height), int(msg.width), int(msg.step), str(msg.encoding),
                       int(msg.is_bigendian), max_pixels=max_pixels, where=where, bad_encoding=bad_encoding)
        return cls(msgtype, data, format=str(msg.format), max_pixels=max_pixels, where=where,
                   bad_encoding=bad_encoding)

    def decode(self) -> np.ndarray:
        """The image as an OpenCV array (:func:`~uamtool.io.logs.messages.decode_image` or
        :func:`~uamtool.io.logs.messages.decode_compressed_image`).

        Raises:
            LogError: an unsupported encoding, or an image larger than ``max_pixels``.
        """
        try:
            img = M.decode_image(self) if self.msgtype == "sensor_msgs/msg/Image" else M.decode_compressed_image(self)
        except M.UnsupportedEncoding as exc:
            raise LogError(f"{self.bad_encoding}: {exc}") from None
        check_image_size(img.shape, self.max_pixels, self.where)
        return img


@dataclass
class LogFrame:
    """Everything the pipeline needs for one camera frame, associated to the frame time.

    Attributes:
        index: Camera message index among the frames in [start, end) (dropped ones included).
        t: Frame time in s in the chosen time base, ``t_offset`` included; ``t_ns`` the same in ns.
        t_rel: ``t`` minus the first frame's ``t`` (s).
        stamp_ns: The image's ``header.stamp``; ``log_ns``: its log (receive) time.
        image: (H, W) gray or (H, W, 3) BGR array (uint8; uint16/float32 for depth-like encodings).
        encoding: The message's encoding (``"mono8"``, ``"bayer_rggb8"``, ``"jpeg"``...).
        encoded: The undecoded pixels (:class:`EncodedImage`) when :meth:`LogSource.frames` was asked
            for ``encoded=True`` (``image`` is then None), else None.
        camera: Intrinsics (from the CameraInfo topic, else the calibration given).
        T_body_cam: Camera extrinsics from the topic map (None when the map has none).
        T_world_body: Base pose (4x4) or None when the map has no base pose stream.
        omega_body: Gyro ω in B (rad/s), averaged over the frame interval; None without IMU.
        varpi: ϖ = [ω_x, ω_y] of ω_world = R_world_body ω_body (None without IMU or attitude).
        n_imu: IMU samples averaged for ``omega_body``.
        q, dq: Arm joint positions / velocities (rad, rad/s) in the topic map's name order.
        joint_names: Their names.
        recorded_command: The recorded v* when present: the Float64MultiArray values (uamtool:
            ``[vx, vy, vz, wz, dq1..dqN]``) or, without one, ``[vx, vy, vz, wz]`` of the TwistStamped.
        recorded_command_labels: Component names of ``recorded_command``.
        recorded_state: The recorded per-step JSON (``/uam/control/state``) nearest the frame.
        groundtruth: name → 4x4 ground-truth pose (e.g. ``"base"``, ``"target"``).
        dt: stream → |Δt| (s) between the frame and the nearest sample used.
    """

    index: int
    t: float
    t_ns: int
    t_rel: float
    stamp_ns: int
    log_ns: int
    image: np.ndarray | None
    encoding: str
    camera: M.CameraInfo
    T_body_cam: np.ndarray | None = None
    T_world_body: np.ndarray | None = None
    omega_body: np.ndarray | None = None
    varpi: np.ndarray | None = None
    n_imu: int = 0
    q: np.ndarray | None = None
    dq: np.ndarray | None = None
    joint_names: tuple[str, ...] = ()
    recorded_command: np.ndarray | None = None
    recorded_command_labels: tuple[str, ...] = ()
    recorded_state: dict[str, Any] | None = None
    groundtruth: dict[str, np.ndarray] = field(default_factory=dict)
    dt: dict[str, float] = field(default_factory=dict)
    encoded: EncodedImage | None = None

    def inputs(self) -> FrameInputs:
        """The shared pipeline's :class:`uamtool.pipeline.FrameInputs` for this frame.

        Raises:
            LogError: the topic map gave no base pose, joint or IMU stream (the pipeline needs all three).
        """
        missing = [n for n, v in (("base pose", self.T_world_body), ("joint state", self.q),
                                  ("IMU", self.omega_body)) if v is None]
        if missing:
            raise LogError(f"frame at {self.t:.6f} s has no {', '.join(missing)}: the topic map must name those streams")
        return FrameInputs(t=self.t, T_world_body=self.T_world_body, q=self.q, omega_body=self.omega_body,
                           image=self.image)


@dataclass
class ReplaySummary:
    """What happened to the frames of a log (filled while :meth:`LogSource.frames` runs)."""

    path: str
    time_source: str
    t_max_diff: float
    frames_total: int = 0
    frames_used: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    skipped: Counter[str] = field(default_factory=Counter)
    dt: dict[str, RunningStats] = field(default_factory=dict)
    frame_interval: RunningStats = field(default_factory=RunningStats)
    latency: dict[str, RunningStats] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"path": self.path, "time_source": self.time_source, "t_max_diff": self.t_max_diff,
                "frames_total": self.frames_total, "frames_used": self.frames_used,
                "dropped": dict(self.dropped), "skipped": dict(self.skipped),
                "dt_s": {k: v.as_dict() for k, v in self.dt.items()},
                "frame_interval_s": self.frame_interval.as_dict(),
                "latency_s": {k: v.as_dict() for k, v in self.latency.items()}}

    def merge(self, other: ReplaySummary) -> None:
        """Add what ``other`` counted (the next range of the same log): the summary of one pass over both."""
        self.frames_total += other.frames_total
        self.frames_used += other.frames_used
        self.dropped.update(other.dropped)
        self.skipped.update(other.skipped)
        for mine, theirs in ((self.dt, other.dt), (self.latency, other.latency)):
            for k, v in theirs.items():
                mine.setdefault(k, RunningStats()).merge(v)
        self.frame_interval.merge(other.frame_interval)

    def text(self) -> str:
        """A few lines: "N of M frames used", Δt per stream, drops and skips with their reasons."""
        fi = self.frame_interval
        lines = [f"{self.frames_used} of {self.frames_total} frames used ({self.time_source} time, "
                 f"t_max_diff {self.t_max_diff * 1e3:.1f} ms)"]
        if fi.n:
            lines.append(f"  frame interval: mean {fi.mean * 1e3:.2f} ms, min {fi.lo * 1e3:.2f}, max {fi.hi * 1e3:.2f}")
        for k, s in self.dt.items():
            lines.append(f"  Δt {k}: mean {s.mean * 1e3:.3f} ms, max {s.hi * 1e3:.3f} ms over {s.n} frames")
        for k, s in self.latency.items():
            lines.append(f"  latency log-header {k}: mean {s.mean * 1e3:.3f} ms, min {s.lo * 1e3:.3f}, "
                         f"max {s.hi * 1e3:.3f}")
        for why, n in self.dropped.most_common():
            lines.append(f"  dropped {n}: {why}")
        for why, n in self.skipped.most_common():
            lines.append(f"  skipped {n} messages: {why}")
        return "\n".join(lines)


@dataclass(frozen=True)
class Chunk:
    """A range of the replayed camera frames that can be read on its own (:meth:`LogSource.chunk_events`).

    The camera frames with log time in [``start_ns``, ``end_ns``) (None: to the end); chunk 0 starts
    at the first frame replayed and owns the warm-up before it. Each chunk owns the messages logged in
    its range: the summary counts them in the chunk that owns them.
    """

    index: int
    start_ns: int
    end_ns: int | None


@dataclass(frozen=True)
class ChunkCheck:
    """The first stamp ``t`` (ns) a chunk read on monotonic-checked ``key``: the previous one is before its window,
    so the caller compares it with the last one of the chunks before."""

    key: str
    t: int


@dataclass(frozen=True)
class ChunkCamera:
    """The time (ns) of a chunk's first camera message (the caller's ``t_rel`` counts from the first chunk's)."""

    t: int


@dataclass
class ChunkReport:
    """What a chunk found besides its frames.

    Attributes:
        summary: what happened to the frames and messages the chunk owns.
        last_t: the last stamp of each monotonic-checked key before the next chunk's window.
        messages: the messages read before the next chunk's window (from this chunk's own).
        reached_end: whether a message past the chunk's end was read (else the log ended in it).
        damage: where the log stopped being readable in this chunk's read, its message count
            counted from the chunk's window (None: no damage met).
    """

    summary: ReplaySummary
    last_t: dict[str, int]
    messages: int
    reached_end: bool
    damage: Damage | None


class ChunkJoin:
    """Joins the chunks of a :class:`LogSource`, read on their own and taken in order, into one pass.

    Feed it each chunk's events in order (:meth:`LogSource.chunk_events`); :meth:`frame` gives each
    frame as one pass gives it (the index and ``t_rel`` offset), :meth:`check` raises the stamps going
    backwards across chunks, :meth:`end` adds the chunk's summary to ``src.summary`` and says whether
    the log ends there (damage), recording it on ``src``'s reader (its message count from the read start).
    """

    def __init__(self, src: LogSource) -> None:
        self.src = src
        self.last_t: dict[str, int] = {}  # each checked key's last stamp before the current chunk's window
        self.first_t: int | None = None
        self.index0 = 0
        self.messages = 0

    def check(self, ev: ChunkCheck) -> None:
        prev = self.last_t.get(ev.key)
        if prev is not None and ev.t < prev:
            raise backwards_error(self.src.path, self.src.time_source, ev.key, ev.t, prev)

    def camera(self, ev: ChunkCamera) -> None:
        if self.first_t is None:
            self.first_t = ev.t

    def frame(self, frame: LogFrame) -> LogFrame:
        assert self.first_t is not None
        frame.index += self.index0
        frame.t_rel = (frame.t_ns - self.first_t) / 1e9
        return frame

    def end(self, chunk: Chunk, report: ChunkReport) -> bool:
        """Take the chunk's report; True when the log stops being readable in it (no chunk after it counts)."""
        self.src.summary.merge(report.summary)
        self.index0 += report.summary.frames_total
        self.last_t.update(report.last_t)
        if report.damage is not None and not report.reached_end:
            damage = report.damage
            if chunk.index > 0:  # counted from the chunk's window: from the read start
                damage = dataclasses.replace(damage, messages=self.messages + damage.messages)
            self.src.reader.damage = damage
            return True
        self.messages += report.messages
        return False

    def take(self, chunk: Chunk, events: Iterator[Any]) -> Iterator[LogFrame]:
        """The frames of one chunk's events (the report at the end from ``src.chunk_report``)."""
        for ev in events:
            if isinstance(ev, ChunkCheck):
                self.check(ev)
            elif isinstance(ev, ChunkCamera):
                self.camera(ev)
            else:
                yield self.frame(ev)


def read_in_chunks(src: LogSource, chunks: list[Chunk], *, decode: bool = False) -> Iterator[LogFrame]:
    """The frames of ``src`` read chunk by chunk in this process (:class:`ChunkJoin`): what one pass gives
    (:meth:`LogSource.frames` with ``decode=False``, images left encoded unless ``decode``); for tests."""
    join = ChunkJoin(src)
    for chunk in chunks:
        for frame in join.take(chunk, src.chunk_events(chunk, encoded=True)):
            if decode:
                assert frame.encoded is not None
                frame.image = frame.encoded.decode()
            frame.encoded = None
            yield frame
        assert src.chunk_report is not None
        if join.end(chunk, src.chunk_report):
            return


class LogSource:
    """Camera frames of a log with the other streams associated (see the module docstring).

    Create with :func:`open_log`. Iterate :meth:`frames` once; read :attr:`summary` afterwards.
    ``topics`` maps every topic of the log to ``(msgtype, count)``.
    """

    def __init__(self, path: str | Path, topic_map: TopicMap, *, time_source: str | None = None,
                 t_offset: float | None = None, t_max_diff: float | None = None, start: float | None = None,
                 end: float | None = None, association: str | Mapping[str, str] | None = None,
                 camera_info: M.CameraInfo | None = None, max_latency: float = 1.0,
                 max_pixels: int | None = None) -> None:
        self.path = Path(path)
        self.max_pixels = max_pixels
        self.topic_map = topic_map
        self.time_source = time_source or topic_map.time_source
        if self.time_source not in ("header", "log"):
            raise LogError(f"{self.path}: time source must be 'header' or 'log', got {self.time_source!r}")
        self.association = association_modes(topic_map.association if association is None else association)
        self.t_offset_ns = int(round((topic_map.t_offset if t_offset is None else t_offset) * 1e9))
        self.t_max_diff = float(topic_map.t_max_diff if t_max_diff is None else t_max_diff)
        if not self.t_max_diff > 0:
            raise LogError(f"{self.path}: t_max_diff must be > 0, got {self.t_max_diff}")
        self.max_diff_ns = int(round(self.t_max_diff * 1e9))
        self.wait_ns = int(round(max_latency * 1e9))
        self.retention_ns = self.wait_ns + self.max_diff_ns + 1_000_000_000
        #: How far before its start a chunk reads (:meth:`chunk_events`): the gyro window and
        #: ``t_max_diff``, with 0.5 s to spare for streams logged later than stamped.
        self.warmup_ns = IMU_WINDOW_NS + self.max_diff_ns + 500_000_000
        self.calibration = camera_info or topic_map.camera.calibration
        self.reader = open_reader(self.path)
        try:
            span = check_log(self.reader, topic_map, self.path, self.calibration)
            self.topics: dict[str, tuple[str, int]] = span.topics
            self.log_start_ns, self.log_end_ns = span.start_ns, span.end_ns
            self.frame_start_ns = self.log_start_ns + (0 if start is None else int(round(start * 1e9)))
            self.frame_end_ns = None if end is None else self.log_start_ns + int(round(end * 1e9))
            if self.frame_end_ns is not None and self.frame_end_ns <= self.frame_start_ns:
                raise LogError(f"{self.path}: --end ({end} s) must be after --start ({start or 0} s)")
        except BaseException:
            self.close()
            raise
        self.summary = ReplaySummary(str(self.path), self.time_source, self.t_max_diff)
        self._iterated = False
        self._lookback_reader: LogReader | None = None
        #: What the last :meth:`chunk_events` found besides its frames (once it is over).
        self.chunk_report: ChunkReport | None = None

    def close(self) -> None:
        """Close the reader (idempotent)."""
        if getattr(self, "reader", None) is not None:
            self.reader.close()
        if getattr(self, "_lookback_reader", None) is not None:
            self._lookback_reader.close()

    @property
    def damage(self) -> Damage | None:
        """Where the log stopped being readable (a truncated or corrupt log), or None for an intact one.

        Known from the start when the log had to be salvaged, else once :meth:`frames` reached it.
        Damage after the messages the frames in [start, end) need does not count.
        """
        damage = self.reader.damage
        if damage is not None and self.frame_end_ns is not None and damage.log_ns is not None and \
                damage.log_ns >= self.frame_end_ns + self.retention_ns:
            return None  # the replayed span was read whole
        return damage

    def __enter__(self) -> LogSource:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- iteration ----------------------------------------------------------------------------
    def _handlers(self) -> dict[str, list[tuple[str, PoseStream | None]]]:
        """Topic → the stream keys it feeds (``"camera"``, ``"info"``, or an :class:`Associator` key)."""
        tm = self.topic_map
        handlers: dict[str, list[tuple[str, PoseStream | None]]] = {}
        streams: list[tuple[str | None, str, PoseStream | None]] = [
            (tm.camera.image, "camera", None), (tm.camera.info, "info", None), (tm.imu, "imu", None),
            (tm.base_pose.topic if tm.base_pose else None, "base_pose", tm.base_pose), (tm.joints, "joints", None),
            (tm.command_twist, "command.twist", None), (tm.command_array, "command.array", None),
            (tm.control_state, "control_state", None),
            *((ps.topic, f"groundtruth.{name}", ps) for name, ps in tm.groundtruth.items())]
        for topic, key, ps in streams:
            if topic:
                handlers.setdefault(topic, []).append((key, ps))
        return handlers

    def frames(self, *, decode: bool = True, encoded: bool = False) -> Iterator[LogFrame]:
        """Yield one :class:`LogFrame` per used camera frame, in log order (one pass only).

        Args:
            decode: Decode images (False leaves ``image`` None: for timing the rest).
            encoded: Leave each image undecoded in :attr:`LogFrame.encoded` instead (``image`` None),
                for decoding elsewhere with :meth:`EncodedImage.decode`; the frames are otherwise the same.

        Raises:
            LogError: unreadable data, unknown image encoding, stamps going backwards, no
                CameraInfo at all.
        """
        if self._iterated:
            raise RuntimeError("LogSource.frames() can be iterated once; open the log again")
        self._iterated = True
        yield from self._run(None, decode, encoded, self.summary)  # type: ignore[misc]  # frames only
        self.close()

    # -- ranges read on their own ------------------------------------------------------------------
    @property
    def read_start_ns(self) -> int:
        """Where reading starts: ``retention_ns`` before the first frame replayed (the warm-up), or the log start."""
        return max(self.log_start_ns, self.frame_start_ns - self.retention_ns)

    def chunks(self, frames_per_chunk: float, taper: int = 0) -> list[Chunk]:
        """The replayed span cut into consecutive :class:`Chunk` of about ``frames_per_chunk`` camera frames
        each (equal log-time spans at the log's mean camera rate); the last one runs to the end.

        ``taper``: the last ``taper`` chunks' worth of the span is cut four times finer (so that
        ``taper`` workers finish about together)."""
        n_cam = max(1, self.topics[self.topic_map.camera.image][1])
        step = max(1, int((self.log_end_ns - self.log_start_ns + 1) * frames_per_chunk / n_cam))
        end = self.log_end_ns + 1 if self.frame_end_ns is None else self.frame_end_ns
        fine = max(self.frame_start_ns + step, end - taper * step) if taper else end
        starts = [self.frame_start_ns, *range(self.frame_start_ns + step, fine, step),
                  *range(fine, end, max(1, step // 4))]
        return [Chunk(i, s, starts[i + 1] if i + 1 < len(starts) else None) for i, s in enumerate(starts)]

    def chunk_events(self, chunk: Chunk, *, encoded: bool = True) -> Iterator[LogFrame | ChunkCheck | ChunkCamera]:
        """The frames of one :class:`Chunk`, read on its own (``replay --workers``; may be called for several).

        Yields the chunk's :class:`LogFrame` (``index`` counted from the chunk's first camera message,
        ``t_rel`` from its first frame: the caller, which knows the chunks before, adds its offsets),
        and, in order with them, a :class:`ChunkCamera` with the time of its first camera message and a
        :class:`ChunkCheck` for each stamp the monotonic check could not compare (the key's previous
        message is before the chunk's window). The chunk reads from a warm-up window of
        :attr:`warmup_ns` before its start, and on past its end until its last frame is out; what is
        needed from before the window (the CameraInfo in effect, the previous camera frame, a stream's
        last sample before a gap) is looked up in the log on demand. The summary, skipped messages
        and latencies count only the messages the chunk owns. :attr:`chunk_report` holds the rest
        once the iteration is over (also after a damage).

        Raises:
            LogError: as :meth:`frames`, at the same point of the chunk's frames.
        """
        self.chunk_report = None
        self.reader.damage = None  # a reader reused for several chunks (salvaged logs are not read in chunks)
        summary = ReplaySummary(str(self.path), self.time_source, self.t_max_diff)
        yield from self._run(chunk, False, encoded, summary)

    # -- iteration ------------------------------------------------------------------------------
    def _run(self, chunk: Chunk | None, decode: bool, encoded: bool,
             summary: ReplaySummary) -> Iterator[LogFrame | ChunkCheck | ChunkCamera]:
        """One pass: the whole span (``chunk`` None: frames only), or one chunk with its events and report."""
        handlers = self._handlers()
        self._handlers_now = handlers
        keys = [k for hs in handlers.values() for k, _ in hs if k not in ("camera", "info")]
        self._sum = summary
        self._chunk = chunk
        self._assoc = Associator(self.topic_map, keys, self.association, time_source=self.time_source,
                                 max_diff_ns=self.max_diff_ns, retention_ns=self.retention_ns,
                                 skipped=summary.skipped, latency=summary.latency, path=self.path)
        self._camera_info: M.CameraInfo | None = None
        self._first_t: int | None = None
        self._emitted_prev: int | None = None
        self._last_cam_t: int | None = None
        g_start = self.read_start_ns
        read_stop = None if self.frame_end_ns is None else self.frame_end_ns + self.retention_ns
        first = chunk is None or chunk.index == 0
        read_start = g_start if first else max(g_start, chunk.start_ns - self.warmup_ns)  # type: ignore[union-attr]
        own_lo = None if first else chunk.start_ns  # type: ignore[union-attr]  # owned messages: [own_lo, own_hi)
        own_hi = None if chunk is None else chunk.end_ns
        q_lo = self.frame_start_ns if first else chunk.start_ns  # type: ignore[union-attr]  # frames queued
        q_hi = self.frame_end_ns if own_hi is None else (own_hi if self.frame_end_ns is None
                                                         else min(own_hi, self.frame_end_ns))
        self._queued = (q_lo, q_hi)
        self._window = (g_start, read_start)
        self._front_open = read_start > g_start  # state from before the window is looked up when needed
        self._looked: set[str] = set()
        events: list[ChunkCheck | ChunkCamera] = []
        self._events = events
        last_t: dict[str, int] = {}
        next_read = None if own_hi is None else max(g_start, own_hi - self.warmup_ns)
        counted = 0
        self._log_now = read_start
        if chunk is not None:
            def seen(key: str, t: int, first_seen: bool) -> None:
                if first_seen and self._front_open:
                    events.append(ChunkCheck(key, t))
                if next_read is None or self._log_now < next_read:
                    last_t[key] = t

            self._assoc.monotonic = seen
            if self._front_open:
                self._assoc.front_open = set(keys)
                self._assoc.lookback = self._lookback_samples
        reached_end = own_hi is None
        pending: deque[PendingFrame] = deque()
        messages = read_messages(self.reader, handlers, self.path, start=read_start, stop=read_stop)
        for nmsg, (topic, msgtype, log_ns, msg) in enumerate(messages, start=1):
            if chunk is not None:
                self._log_now = log_ns
                counted += next_read is None or log_ns < next_read
                self._assoc.counting = (own_lo is None or log_ns >= own_lo) and (own_hi is None or log_ns < own_hi)
            for key, ps in handlers[topic]:
                if key == "camera":
                    self._on_camera(pending, topic, msgtype, log_ns, msg)
                elif key == "info":
                    self._camera_info = M.camera_info_from_msg(msg)
                else:
                    self._assoc.add(key, ps, topic, msgtype, msg, log_ns)
            if events:
                yield from events
                events.clear()
            emitted = False
            while pending and self._ready(pending[0], log_ns):
                emitted = True
                if (f := self._emit(pending.popleft(), decode, encoded)) is not None:
                    yield f
            if emitted or not nmsg & 255:
                self._prune(pending)
            if own_hi is not None and log_ns >= own_hi:
                reached_end = True
                if not pending:
                    break
        while pending:
            if (f := self._emit(pending.popleft(), decode, encoded)) is not None:
                yield f
        if chunk is not None:
            self.chunk_report = ChunkReport(summary, last_t, counted, reached_end, self.reader.damage)

    def _scan_back(self, topics: list[str], accept: Any, lo: int | None = None) -> Any:
        """The last non-None ``accept(topic, msgtype, log_ns, msg)`` of the messages of ``topics`` before the
        window (from ``lo``, default the read start of the whole span), or None: windows of growing length
        read backwards, on a reader of its own (rare: a gap longer than the warm-up before the window)."""
        g_start, hi = self._window
        lo = g_start if lo is None else lo
        if self._lookback_reader is None:
            self._lookback_reader = open_reader(self.path)
        span = self.retention_ns
        while hi > lo:
            a = max(lo, hi - span)
            found = None
            for topic, msgtype, log_ns, msg in read_messages(self._lookback_reader, topics, self.path, start=a,
                                                              stop=hi):
                got = accept(topic, msgtype, log_ns, msg)
                found = got if got is not None else found
            if found is not None:
                return found
            hi, span = a, 2 * span
        return None

    def _lookback_samples(self, key: str) -> list[tuple[int, Any]]:
        """The samples of stream ``key``'s last message before the window (none counted as skipped)."""
        a = self._assoc
        topics = [t for t, hs in self._handlers_now.items() if any(k == key or (key == "command.array" and
                                                                                  k == "command.twist") for k, _ in hs)]
        saved = a.counting, a._twist_log_stamp

        def accept(topic: str, msgtype: str, log_ns: int, msg: Any) -> list[tuple[int, Any]] | None:
            got = None
            for k, ps in self._handlers_now[topic]:
                if k == key or k == "command.twist":
                    samples = a.samples(k, ps, topic, msgtype, msg, log_ns)  # the twist: for the array's stamp
                    got = samples if (k == key and samples) else got
            return got

        a.counting = False
        try:
            return self._scan_back(topics, accept) or []
        finally:
            a.counting, a._twist_log_stamp = saved

    def _info_now(self) -> M.CameraInfo | None:
        """The CameraInfo in effect: the last one read, else the last one logged before the window (from the log
        start: a CameraInfo published once, before ``start`` or before a chunk, still counts)."""
        if self._camera_info is None and self._window[1] > self.log_start_ns and "info" not in self._looked \
                and self.topic_map.camera.info:
            self._looked.add("info")
            msg = self._scan_back([self.topic_map.camera.info], lambda _t, _m, _l, msg: msg, lo=self.log_start_ns)
            if msg is not None and self._camera_info is None:
                self._camera_info = M.camera_info_from_msg(msg)
        return self._camera_info

    def _on_camera(self, pending: deque[PendingFrame], topic: str, msgtype: str, log_ns: int, msg: Any) -> None:
        """Queue a camera message in [start, end) until its streams have caught up (a chunk: those it owns)."""
        if log_ns < self.frame_start_ns or (self.frame_end_ns is not None and log_ns >= self.frame_end_ns):
            return
        t = message_time(msg, log_ns, self.time_source) + self.t_offset_ns
        self._assoc.check_monotonic(topic, t)
        q_lo, q_hi = self._queued
        if log_ns < q_lo or (q_hi is not None and log_ns >= q_hi):
            self._last_cam_t = t  # another chunk's frame
            return
        stamp = M.header_stamp_ns(msg)
        self._assoc.latency(topic, stamp, log_ns)
        if self._last_cam_t is None and self._front_open and "camera" not in self._looked:
            self._looked.add("camera")  # the previous camera frame is before the window (or there is none)
            self._last_cam_t = self._scan_back([topic], self._camera_t, lo=self.frame_start_ns)
        if self._sum.frames_total == 0 and self._chunk is not None:
            self._events.append(ChunkCamera(t))
        pending.append(PendingFrame(self._sum.frames_total, t, stamp if stamp is not None else log_ns, log_ns, msg,
                                    msgtype, self._last_cam_t, self._assoc.latest()))
        self._sum.frames_total += 1
        if self._last_cam_t is not None:
            self._sum.frame_interval.add_ns(t - self._last_cam_t)
        self._last_cam_t = t

    def _camera_t(self, _topic: str, _msgtype: str, log_ns: int, msg: Any) -> int | None:
        """A camera message's time in the time base (None outside the replayed span)."""
        if log_ns < self.frame_start_ns or (self.frame_end_ns is not None and log_ns >= self.frame_end_ns):
            return None
        return message_time(msg, log_ns, self.time_source) + self.t_offset_ns

    def _ready(self, p: PendingFrame, log_now: int) -> bool:
        if self.calibration is None and self._info_now() is None:
            return False  # wait for the first CameraInfo (the log was checked to have one)
        if log_now <= p.log_ns:
            return False  # messages logged at the frame's own log time may still come
        return log_now > p.log_ns + self.wait_ns or self._assoc.caught_up(p.t)

    def _prune(self, pending: deque[PendingFrame]) -> None:
        marks = [m for m in (pending[0].t_prev if pending else self._emitted_prev,
                             pending[0].t if pending else None) if m is not None]
        self._assoc.prune(marks)

    # -- emission -------------------------------------------------------------------------------
    def _emit(self, p: PendingFrame, decode: bool, encoded: bool = False) -> LogFrame | None:
        """The :class:`LogFrame` of a pending camera message, or None when a stream it needs has no
        sample within ``t_max_diff`` (the drop is counted with its reason)."""
        tm = self.topic_map
        info = self._info_now() if tm.camera.info else None
        cam = info if info is not None else self.calibration
        if cam is None:
            raise LogError(f"{self.path}: no CameraInfo message on {tm.camera.info} by the end of the log, and no "
                           "calibration given")
        if self._first_t is None:
            self._first_t = p.t
        self._emitted_prev = p.t
        encoding = str(getattr(p.msg, "encoding", "") or getattr(p.msg, "format", ""))
        frame = LogFrame(index=p.index, t=p.t / 1e9, t_ns=p.t, t_rel=(p.t - self._first_t) / 1e9, stamp_ns=p.stamp_ns,
                         log_ns=p.log_ns, image=None, encoding=encoding, camera=cam, T_body_cam=tm.camera.T_body_cam)
        dt_ns: dict[str, int] = {}
        why = self._vehicle_state(p, frame, dt_ns)
        if why is not None:
            self._sum.dropped[why] += 1
            return None
        self._recorded(p, frame, dt_ns)
        if encoded:
            frame.encoded = self._encoded(p)
        elif decode:
            frame.image = self._encoded(p).decode()
        for k, v in dt_ns.items():
            frame.dt[k] = v / 1e9
            self._sum.dt.setdefault(k, RunningStats()).add_ns(v)
        self._sum.frames_used += 1
        return frame

    def _vehicle_state(self, p: PendingFrame, frame: LogFrame, dt_ns: dict[str, int]) -> str | None:
        """Fill the base pose, joints and IMU rates of ``frame``; the reason to drop it, or None."""
        tm, a = self.topic_map, self._assoc
        ms = self.t_max_diff * 1e3
        if tm.base_pose is not None:
            got = a.pose_at(p, "base_pose")
            if got is None:
                return f"no base pose ({tm.base_pose.topic}) within {ms:g} ms"
            frame.T_world_body = got[0]
            dt_ns["base_pose"] = got[1]
        if tm.joints:
            js = a.joints_at(p)
            if js is None:
                return f"no joint state ({tm.joints}) within {ms:g} ms"
            if js[0] is None:
                return f"joint state ({tm.joints}) lacks joints {', '.join(tm.joint_names or ())}"
            frame.q, frame.dq, frame.joint_names = js[0], js[1], js[2]
            dt_ns["joints"] = js[3]
        if tm.imu:
            got_imu = a.imu_at(p)
            if got_imu is None:
                return f"no IMU sample ({tm.imu}) within {ms:g} ms"
            omega_imu, frame.n_imu, d, q_imu = got_imu
            frame.omega_body = tm.R_body_imu @ omega_imu
            dt_ns["imu"] = d
            R = frame.T_world_body[:3, :3] if frame.T_world_body is not None else (
                quat_to_matrix(q_imu) @ tm.R_body_imu.T if q_imu is not None else None)
            frame.varpi = None if R is None else varpi_from_gyro(R, frame.omega_body)
        return None

    def _recorded(self, p: PendingFrame, frame: LogFrame, dt_ns: dict[str, int]) -> None:
        """Fill the ground truth, the recorded command and the recorded control state of ``frame``."""
        a = self._assoc
        for name in self.topic_map.groundtruth:
            got = a.pose_at(p, f"groundtruth.{name}")
            if got is not None:
                frame.groundtruth[name] = got[0]
                dt_ns[f"groundtruth.{name}"] = got[1]
        for key in ("command.array", "command.twist"):
            got_c = a.nearest_value(p, key) if key in a.buffers else None
            if got_c is not None:
                c, d = got_c
                frame.recorded_command = c.values if key == "command.array" else c.values[[0, 1, 2, 5]]
                frame.recorded_command_labels = c.labels if key == "command.array" else ("vx", "vy", "vz", "wz")
                dt_ns["command"] = d
                break
        got_s = a.nearest_value(p, "control_state") if "control_state" in a.buffers else None
        if got_s is not None:
            try:
                frame.recorded_state = json.loads(got_s[0])
            except json.JSONDecodeError:
                self._sum.skipped[f"{self.topic_map.control_state}: not JSON"] += 1

    def _encoded(self, p: PendingFrame) -> EncodedImage:
        where = f"{self.path}: {self.topic_map.camera.image} at log time {format_time(p.log_ns)}"
        return EncodedImage.from_message(p.msg, p.msgtype, max_pixels=self.max_pixels, where=where,
                                         bad_encoding=f"{self.path}: {self.topic_map.camera.image} at "
                                                      f"{format_time(p.t)}")


def open_log(path: str | Path, topic_map: TopicMap | str | Path | None = None, **options: Any) -> LogSource:
    """Open a log for replay: a :class:`LogSource` whose :meth:`~LogSource.frames` yields :class:`LogFrame`.

    Args:
        path: ``.bag``, ``.mcap``, ``.db3`` or a ROS 2 bag folder.
        topic_map: A :class:`TopicMap`, a TOML path, or None to propose one from the log
            (used only when unambiguous).
        **options: ``time_source`` ("header"|"log"), ``t_offset`` (s), ``t_max_diff`` (s),
            ``start``/``end`` (s from the log start), ``association`` ("interpolate"|"latest", or a
            mapping per stream, e.g. :data:`SIMULATOR_ASSOCIATION`; default: the topic map's
            ``[time] association``),
            ``camera_info`` (a :class:`~uamtool.io.logs.messages.CameraInfo` calibration),
            ``max_latency`` (s, how long a frame waits for late samples, in log time),
            ``max_pixels`` (images larger than this are refused; default
            :data:`uamtool.io.inputs.MAX_PIXELS`).

    Raises:
        LogError: the log cannot be read or does not fit the topic map.
        ConfigError: the topic map file is invalid, or none was given and the proposal is ambiguous.
    """
    if topic_map is None:
        reader = open_reader(path)
        try:
            types = {t: i.msgtype or "?" for t, i in reader.topics.items()}
            if reader.message_count == 0:
                raise LogError(f"{path}: the log is empty (no messages)")
        finally:
            reader.close()
        prop = propose_topic_map(types)
        if prop.topic_map is None:
            raise LogError(f"{path}: no camera topic (sensor_msgs/Image or CompressedImage) in the log")
        if not prop.unambiguous:
            raise ConfigError(f"{path}: the proposed topic map is ambiguous ({'; '.join(prop.ambiguous)}); "
                              "write a topic map (uamtool info LOG prints a proposal) and pass it")
        tm = prop.topic_map
    elif isinstance(topic_map, TopicMap):
        tm = topic_map
    else:
        tm = load_topic_map(topic_map)
    return LogSource(path, tm, **options)
