"""Streaming log sources: camera frames with every other stream associated, from any ROS log.

``open_log(path, topic_map)`` opens a ROS 1 ``.bag`` (compressed chunks too), a ROS 2 bag folder
(sqlite3 or mcap storage) or a bare ``.mcap``/``.db3`` file with ``rosbags.highlevel.AnyReader``
and returns a :class:`LogSource`. :meth:`LogSource.frames` yields one :class:`LogFrame` per
camera frame, in log order, with the base pose, IMU rate ϖ, joint state, recorded command and
ground truth already associated to the frame time. The log is read once, front to back, with
bounded buffers (never the whole log in memory).

Example (what ``uamtool replay`` does)::

    from uamtool.replay import open_log, load_topic_map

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
interval (t_prev, t] (the nearest sample when there is none), and ϖ = (R_world_body ω_body)[0:2].
The nearest sample must be within ``t_max_diff`` or the frame is dropped (and counted with the
reason). ``association="latest"`` takes the last sample *received* (log time) before the frame
instead (for the IMU: that one sample). ``association`` may also be a mapping per stream
(``"base_pose"``, ``"joints"``, ``"imu"``, ``"groundtruth"``; missing ones interpolate).
Recorded commands and control states are always the nearest within ``t_max_diff``. uamtool's simulator feeds its pipeline the last mocap and joint samples received
and the mean of the gyro samples taken since the previous frame, so its recordings replay
exactly with ``time_source="header"`` and
``association={"base_pose": "latest", "joints": "latest", "imu": "interpolate"}``
(:data:`SIMULATOR_ASSOCIATION`).

Errors: every problem with the input is a :class:`~uamtool.errors.LogError` with one line naming
the file, the topic and the time (truncated or corrupted files, missing topics, a camera without
CameraInfo or calibration, unknown image encodings, stamps going backwards, an empty log). IMU,
pose and joint samples with NaN/inf are skipped and counted, never propagated.
"""

from __future__ import annotations

import bisect
import json
import math
from collections import Counter, deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from uamtool.errors import LogError
from uamtool.geometry import make_transform, quat_to_matrix
from uamtool.replay import messages as M
from uamtool.replay.associate import interpolate_pose, interpolate_vector, varpi_from_gyro
from uamtool.replay.topicmap import PoseStream, TopicMap, load_topic_map, propose_topic_map

__all__ = ["SIMULATOR_ASSOCIATION", "LogFrame", "LogSource", "ReplaySummary", "RunningStats", "open_log",
           "open_reader"]

ASSOCIATIONS = ("interpolate", "latest")
ASSOCIATION_STREAMS = ("base_pose", "joints", "imu", "groundtruth")

#: What uamtool's simulator does (use with ``time_source="header"``): last mocap/joint sample received,
#: gyro averaged over the frame interval.
SIMULATOR_ASSOCIATION: dict[str, str] = {"base_pose": "latest", "joints": "latest", "imu": "interpolate"}


def _fmt_t(ns: int | None) -> str:
    return "?" if ns is None else f"{ns / 1e9:.6f} s"


def open_reader(path: str | Path) -> Any:
    """An opened ``AnyReader`` on ``path`` (``.bag``, bag folder, ``.mcap``, ``.db3``).

    Raises:
        LogError: the path is missing, unreadable, truncated or not a ROS log.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: log not found")
    if p.is_file() and p.stat().st_size == 0:
        raise LogError(f"{p}: the log is empty (0 bytes)")
    try:
        reader = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises several types (AnyReaderError, ReaderError, struct/OS errors)
        why = _why(exc)
        if "Profile is not ros2" in why:
            why += " (an MCAP file with ROS 1 messages: rosbags reads ROS 2 MCAP only; record ROS 1 as .bag)"
        raise LogError(f"{p}: cannot read log: {why}") from None
    return reader


def _why(exc: BaseException) -> str:
    msg = " ".join(str(a) for a in exc.args) if exc.args else type(exc).__name__
    return msg.replace("\n", " ")


@dataclass
class RunningStats:
    """Count, mean, min and max of a stream of numbers in constant memory."""

    n: int = 0
    total: float = 0.0
    lo: float = math.inf
    hi: float = -math.inf

    def add(self, x: float) -> None:
        self.n += 1
        self.total += x
        self.lo = min(self.lo, x)
        self.hi = max(self.hi, x)

    @property
    def mean(self) -> float:
        return self.total / self.n if self.n else math.nan

    def as_dict(self) -> dict[str, float | int | None]:
        """``{"n", "mean", "min", "max"}``; the statistics are None when there were no values."""
        if not self.n:
            return {"n": 0, "mean": None, "min": None, "max": None}
        return {"n": self.n, "mean": self.mean, "min": self.lo, "max": self.hi}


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

    def inputs(self) -> Any:
        """The shared pipeline's :class:`uamtool.pipeline.FrameInputs` for this frame.

        Raises:
            LogError: the topic map gave no base pose, joint or IMU stream (the pipeline needs all three).
        """
        from uamtool.pipeline import FrameInputs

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


class _Buffer:
    """Time-sorted samples of one stream (times in the chosen base, ns), pruned from the front."""

    __slots__ = ("items", "key", "last_log", "times")

    def __init__(self, key: str) -> None:
        self.key = key
        self.times: deque[int] = deque()
        self.items: deque[Any] = deque()
        self.last_log: int | None = None

    def add(self, t: int, item: Any) -> None:
        self.times.append(t)
        self.items.append(item)

    @property
    def latest_t(self) -> int | None:
        return self.times[-1] if self.times else None

    def prune(self, cutoff: int) -> None:
        """Drop samples before ``cutoff`` but keep the last one at or before it (a bracket's left end)."""
        times, items = self.times, self.items
        while len(times) >= 2 and times[1] <= cutoff:
            times.popleft()
            items.popleft()

    def bracket(self, t: int) -> tuple[tuple[int, Any] | None, tuple[int, Any] | None]:
        """The last sample at or before t and the first at or after t."""
        i = bisect.bisect_right(self.times, t)
        before = (self.times[i - 1], self.items[i - 1]) if i > 0 else None
        if before is not None and before[0] == t:
            return before, before
        after = (self.times[i], self.items[i]) if i < len(self.times) else None
        return before, after

    def interval(self, t_a: int, t_b: int) -> list[Any]:
        """Samples with t_a < t <= t_b."""
        i = bisect.bisect_right(self.times, t_a)
        j = bisect.bisect_right(self.times, t_b)
        return [self.items[k] for k in range(i, j)]


@dataclass
class _Pending:
    index: int
    t: int
    stamp_ns: int
    log_ns: int
    msg: Any
    msgtype: str
    t_prev: int | None
    latest: dict[str, Any]  # association="latest": the last sample of each stream at arrival


class LogSource:
    """Camera frames of a log with the other streams associated (see the module docstring).

    Create with :func:`open_log`. Iterate :meth:`frames` once; read :attr:`summary` afterwards.
    ``topics`` maps every topic of the log to ``(msgtype, count)``.
    """

    def __init__(self, path: str | Path, topic_map: TopicMap, *, time_source: str | None = None,
                 t_offset: float | None = None, t_max_diff: float | None = None, start: float | None = None,
                 end: float | None = None, association: str | Mapping[str, str] | None = None,
                 camera_info: M.CameraInfo | None = None, max_latency: float = 1.0) -> None:
        self.path = Path(path)
        self.topic_map = topic_map
        self.time_source = time_source or topic_map.time_source
        if self.time_source not in ("header", "log"):
            raise LogError(f"{self.path}: time source must be 'header' or 'log', got {self.time_source!r}")
        if association is None:
            association = topic_map.association
        modes = ({k: association for k in ASSOCIATION_STREAMS} if isinstance(association, str)
                 else {k: association.get(k, "interpolate") for k in ASSOCIATION_STREAMS})
        if isinstance(association, Mapping) and (bad := set(association) - set(ASSOCIATION_STREAMS)):
            raise ValueError(f"association streams are {ASSOCIATION_STREAMS}, got {sorted(bad)}")
        if any(m not in ASSOCIATIONS for m in modes.values()):
            raise ValueError(f"association must be one of {ASSOCIATIONS} (or a mapping of them), got {association!r}")
        self.association = {**modes, "command": "interpolate"}
        self.t_offset_ns = int(round((topic_map.t_offset if t_offset is None else t_offset) * 1e9))
        self.t_max_diff = float(topic_map.t_max_diff if t_max_diff is None else t_max_diff)
        if not self.t_max_diff > 0:
            raise LogError(f"{self.path}: t_max_diff must be > 0, got {self.t_max_diff}")
        self.max_diff_ns = int(round(self.t_max_diff * 1e9))
        self.wait_ns = int(round(max_latency * 1e9))
        self.retention_ns = self.wait_ns + self.max_diff_ns + 1_000_000_000
        self.calibration = camera_info or topic_map.camera.calibration
        self.reader = open_reader(self.path)
        try:
            self._check(start, end)
        except BaseException:
            self.close()
            raise
        self.summary = ReplaySummary(str(self.path), self.time_source, self.t_max_diff)
        self._iterated = False

    # -- set-up -----------------------------------------------------------------------------
    def _check(self, start: float | None, end: float | None) -> None:
        r = self.reader
        self.topics: dict[str, tuple[str, int]] = {t: (info.msgtype or "?", info.msgcount) for t, info in r.topics.items()}
        if r.message_count == 0:
            raise LogError(f"{self.path}: the log is empty (no messages)")
        tm = self.topic_map
        roles = {
            "camera.image": M.IMAGE_TYPES, "camera.info": M.CAMERA_INFO_TYPES, "imu": M.IMU_TYPES,
            "base_pose": M.POSE_TYPES, "joints": M.JOINT_TYPES, "command.twist": M.TWIST_TYPES,
            "command.array": M.ARRAY_TYPES, "control_state": M.STRING_TYPES,
        }
        for role, topic in tm.topics().items():
            if topic not in self.topics:
                raise LogError(f"{self.path}: topic map {tm.source} names {topic} ({role}), which is not in the log "
                               f"(topics: {', '.join(sorted(self.topics))})")
            msgtype = self.topics[topic][0]
            allowed = M.POSE_TYPES if role.startswith("groundtruth.") else roles[role]
            if msgtype not in allowed:
                raise LogError(f"{self.path}: {topic} ({role}) is {msgtype}; expected {' or '.join(allowed)}")
        for name, ps in [("base_pose", tm.base_pose), *((f"groundtruth.{k}", v) for k, v in tm.groundtruth.items())]:
            if ps is not None and self.topics[ps.topic][0] in M.TF_TYPES and (ps.parent is None or ps.child is None):
                raise LogError(f"{self.path}: {ps.topic} ({name}) is a TF topic; the topic map must name its "
                               "parent and child frames")
        if self.topics[tm.camera.image][1] == 0:
            raise LogError(f"{self.path}: camera topic {tm.camera.image} has no messages")
        if self.calibration is None:
            if tm.camera.info is None:
                raise LogError(f"{self.path}: camera {tm.camera.image} has no CameraInfo topic in the topic map and no "
                               "calibration was given (set [camera] info, or K/D/width/height, or --calibration)")
            if self.topics[tm.camera.info][1] == 0:
                raise LogError(f"{self.path}: CameraInfo topic {tm.camera.info} has no messages and no calibration was "
                               "given")
        self.log_start_ns = int(r.start_time)
        self.log_end_ns = int(r.end_time)
        self.frame_start_ns = self.log_start_ns + (0 if start is None else int(round(start * 1e9)))
        self.frame_end_ns = None if end is None else self.log_start_ns + int(round(end * 1e9))
        if self.frame_end_ns is not None and self.frame_end_ns <= self.frame_start_ns:
            raise LogError(f"{self.path}: --end ({end} s) must be after --start ({start or 0} s)")

    def close(self) -> None:
        """Close the reader (idempotent)."""
        if getattr(self, "reader", None) is not None and self.reader.stack is not None:
            self.reader.close()

    def __enter__(self) -> LogSource:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- iteration ----------------------------------------------------------------------------
    def _time(self, msg: Any, log_ns: int) -> int:
        if self.time_source == "header":
            st = M.header_stamp_ns(msg)
            if st is not None:
                return st
        return log_ns

    def frames(self, *, decode: bool = True) -> Iterator[LogFrame]:
        """Yield one :class:`LogFrame` per used camera frame, in log order (one pass only).

        Args:
            decode: Decode images (False leaves ``image`` None: for timing the rest).

        Raises:
            LogError: unreadable data, unknown image encoding, stamps going backwards, no
                CameraInfo at all.
        """
        if self._iterated:
            raise RuntimeError("LogSource.frames() can be iterated once; open the log again")
        self._iterated = True
        tm = self.topic_map
        r = self.reader
        # topic → list of handler keys
        handlers: dict[str, list[tuple[str, PoseStream | None]]] = {}

        def on(topic: str | None, key: str, ps: PoseStream | None = None) -> None:
            if topic:
                handlers.setdefault(topic, []).append((key, ps))

        on(tm.camera.image, "camera")
        on(tm.camera.info, "info")
        on(tm.imu, "imu")
        if tm.base_pose:
            on(tm.base_pose.topic, "base_pose", tm.base_pose)
        on(tm.joints, "joints")
        on(tm.command_twist, "command.twist")
        on(tm.command_array, "command.array")
        on(tm.control_state, "control_state")
        for name, ps in tm.groundtruth.items():
            on(ps.topic, f"groundtruth.{name}", ps)
        self._buffers: dict[str, _Buffer] = {k: _Buffer(k) for hs in handlers.values() for k, _ in hs
                                             if k not in ("camera", "info")}
        self._last_t: dict[str, int] = {}
        self._modes: dict[str, str] = {}
        self._waited = [b for k, b in self._buffers.items() if self._mode(k) == "interpolate"]
        self._camera_info: M.CameraInfo | None = None
        self._twist_log_stamp: tuple[int, int] | None = None
        self._first_t: int | None = None
        self._emitted_prev: int | None = None
        conns = [c for c in r.connections if c.topic in handlers]
        pad = self.retention_ns
        read_start = max(self.log_start_ns, self.frame_start_ns - pad)
        read_stop = None if self.frame_end_ns is None else self.frame_end_ns + pad
        pending: deque[_Pending] = deque()
        index = 0
        nmsg = 0
        last_cam_t: int | None = None
        last_log: int | None = None
        last_topic = ""
        it = r.messages(connections=conns, start=read_start, stop=read_stop)
        while True:
            try:
                item = next(it)
            except StopIteration:
                break
            except Exception as exc:
                where = f"after {last_topic} at log time {_fmt_t(last_log)}" if last_log is not None else "at its start"
                raise LogError(f"{self.path}: cannot read the log {where}: {_why(exc)}") from None
            conn, log_ns, raw = item
            last_log, last_topic = log_ns, conn.topic
            try:
                msg = r.deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise LogError(f"{self.path}: {conn.topic} at log time {_fmt_t(log_ns)}: cannot decode "
                               f"{conn.msgtype}: {_why(exc)}") from None
            for key, ps in handlers[conn.topic]:
                if key == "camera":
                    if log_ns < self.frame_start_ns or (self.frame_end_ns is not None and log_ns >= self.frame_end_ns):
                        continue
                    t = self._time(msg, log_ns) + self.t_offset_ns
                    stamp = M.header_stamp_ns(msg)
                    self._check_monotonic(conn.topic, t)
                    self._latency(conn.topic, stamp, log_ns)
                    latest = {k: b.items[-1] if b.items else None for k, b in self._buffers.items()
                              if self._mode(k) == "latest"}
                    pending.append(_Pending(index, t, stamp if stamp is not None else log_ns, log_ns, msg,
                                            conn.msgtype, last_cam_t, latest))
                    self.summary.frames_total += 1
                    if last_cam_t is not None:
                        self.summary.frame_interval.add((t - last_cam_t) / 1e9)
                    last_cam_t = t
                    index += 1
                elif key == "info":
                    self._camera_info = M.camera_info_from_msg(msg)
                else:
                    self._add_sample(key, ps, conn.topic, conn.msgtype, msg, log_ns)
            emitted = False
            while pending and self._ready(pending[0], log_ns):
                emitted = True
                f = self._emit(pending.popleft(), decode)
                if f is not None:
                    yield f
            nmsg += 1
            if emitted or not nmsg & 255:
                self._prune(pending)
        while pending:
            f = self._emit(pending.popleft(), decode)
            if f is not None:
                yield f
        self.close()

    def _check_monotonic(self, key: str, t: int) -> None:
        prev = self._last_t.get(key)
        if prev is not None and t < prev:
            raise LogError(f"{self.path}: {self.time_source} stamps go backwards on {key} at {_fmt_t(t)} "
                           f"({(prev - t) / 1e6:.3f} ms before the previous message); "
                           "try --time-source log")
        self._last_t[key] = t

    def _latency(self, topic: str, stamp: int | None, log_ns: int) -> None:
        if stamp is not None:
            self.summary.latency.setdefault(topic, RunningStats()).add((log_ns - stamp) / 1e9)

    def _add_sample(self, key: str, ps: PoseStream | None, topic: str, msgtype: str, msg: Any, log_ns: int) -> None:
        buf = self._buffers[key]
        if key == "imu":
            s = M.imu_from_msg(msg, log_ns)
            if not M.is_finite_sample(s.omega_body):
                self.summary.skipped[f"{topic}: NaN/inf angular velocity"] += 1
                return
            samples: list[tuple[int, Any]] = [(self._time(msg, log_ns), s)]
        elif key == "base_pose" or key.startswith("groundtruth."):
            assert ps is not None
            samples = []
            for p in M.poses_from_msg(msg, msgtype, log_ns):
                if ps.parent is not None and p.parent != ps.parent.lstrip("/"):
                    continue
                if ps.child is not None and p.child != ps.child.lstrip("/"):
                    continue
                if not (M.is_finite_sample(p.position, p.q_wxyz) and M.quat_is_valid(p.q_wxyz)):
                    self.summary.skipped[f"{topic}: NaN/inf or invalid pose"] += 1
                    continue
                t = p.stamp_ns if self.time_source == "header" else log_ns
                samples.append((t, p))
        elif key == "joints":
            j = M.joint_state_from_msg(msg, log_ns)
            if not M.is_finite_sample(j.position):
                self.summary.skipped[f"{topic}: NaN/inf joint position"] += 1
                return
            samples = [(self._time(msg, log_ns), j)]
        elif key.startswith("command."):
            c = M.command_from_msg(msg, msgtype, log_ns)
            t_c = c.stamp_ns if self.time_source == "header" else log_ns
            if key == "command.twist":
                self._twist_log_stamp = (log_ns, t_c)
            elif self._twist_log_stamp is not None and self._twist_log_stamp[0] == log_ns:
                t_c = self._twist_log_stamp[1]  # McapRecorder.command(): the array goes with the twist's stamp
            samples = [(t_c, c)]
        elif key == "control_state":
            samples = [(log_ns, str(msg.data))]
        else:  # pragma: no cover - every key is handled above
            raise AssertionError(key)
        for t, s in samples:
            stamp = getattr(s, "stamp_ns", None) if key != "control_state" else None
            self._check_monotonic(f"{topic} ({ps.parent}->{ps.child})" if ps is not None and ps.child else topic, t)
            if key != "control_state" and not key.startswith("command.array"):
                self._latency(topic, stamp, log_ns)
            buf.add(t, s)

    def _mode(self, key: str) -> str:
        mode = self._modes.get(key)
        if mode is None:
            mode = self._modes[key] = self.association[key.split(".")[0] if key != "control_state" else "command"]
        return mode

    def _ready(self, p: _Pending, log_now: int) -> bool:
        if self._camera_info is None and self.calibration is None:
            return False  # wait for the first CameraInfo (the log was checked to have one)
        if log_now <= p.log_ns:
            return False  # messages logged at the frame's own log time may still come
        if log_now > p.log_ns + self.wait_ns:
            return True
        t = p.t
        for b in self._waited:
            if not b.times or b.times[-1] < t:
                return False
        return True

    def _prune(self, pending: deque[_Pending]) -> None:
        marks = [m for m in (pending[0].t_prev if pending else self._emitted_prev,
                             pending[0].t if pending else None) if m is not None]
        for b in self._buffers.values():
            if b.latest_t is None:
                continue
            cutoff = b.latest_t - self.retention_ns
            if marks:
                cutoff = max(cutoff, min(marks) - self.max_diff_ns)
            b.prune(cutoff)

    def _nearest(self, key: str, t: int) -> tuple[Any, Any, int, int, int] | None:
        """(before, after, t0, t1, |Δt| to the nearest) or None when nothing is within t_max_diff."""
        b0, b1 = self._buffers[key].bracket(t)
        d0 = t - b0[0] if b0 else None
        d1 = b1[0] - t if b1 else None
        dmin = min(d for d in (d0, d1) if d is not None) if (d0 is not None or d1 is not None) else None
        if dmin is None or dmin > self.max_diff_ns:
            return None
        if b0 and b1:
            return b0[1], b1[1], b0[0], b1[0], dmin
        only = b0 or b1
        assert only is not None
        return only[1], only[1], only[0], only[0], dmin

    def _latest(self, p: _Pending, key: str) -> tuple[Any, int] | None:
        s = p.latest.get(key)
        if s is None:
            return None
        t = s.stamp_ns if (self.time_source == "header" and hasattr(s, "stamp_ns")) else getattr(s, "log_ns", p.log_ns)
        if abs(p.t - t) > self.max_diff_ns:
            return None
        return s, abs(p.t - t)

    def _pose_at(self, p: _Pending, key: str) -> tuple[np.ndarray, int] | None:
        if self._mode(key) == "latest":
            got = self._latest(p, key)
            return None if got is None else (got[0].T, got[1])
        got = self._nearest(key, p.t)
        if got is None:
            return None
        s0, s1, t0, t1, d = got
        pos, q = interpolate_pose(p.t, t0, s0.position, s0.q_wxyz, t1, s1.position, s1.q_wxyz)
        return make_transform(quat_to_matrix(q), pos), d

    def _emit(self, p: _Pending, decode: bool) -> LogFrame | None:
        tm = self.topic_map
        summ = self.summary
        dts: dict[str, float] = {}

        def drop(why: str) -> None:
            summ.dropped[why] += 1

        cam = self._camera_info if tm.camera.info and self._camera_info is not None else self.calibration
        if cam is None:
            raise LogError(f"{self.path}: no CameraInfo message on {tm.camera.info} by the end of the log, and no "
                           "calibration given")
        if self._first_t is None:
            self._first_t = p.t
        t_prev = p.t_prev
        self._emitted_prev = p.t
        ms = self.t_max_diff * 1e3
        T_world_body = None
        if tm.base_pose is not None:
            got = self._pose_at(p, "base_pose")
            if got is None:
                drop(f"no base pose ({tm.base_pose.topic}) within {ms:g} ms")
                return None
            T_world_body, d = got
            dts["base_pose"] = d / 1e9
        q = dq = None
        names: tuple[str, ...] = ()
        if tm.joints:
            js = self._joints_at(p)
            if js is None:
                drop(f"no joint state ({tm.joints}) within {ms:g} ms")
                return None
            q, dq, names, d = js
            if q is None:
                drop(f"joint state ({tm.joints}) lacks joints {', '.join(tm.joint_names or ())}")
                return None
            dts["joints"] = d / 1e9
        omega_body = varpi = None
        n_imu = 0
        if tm.imu:
            got_imu = self._imu_at(p, t_prev)
            if got_imu is None:
                drop(f"no IMU sample ({tm.imu}) within {ms:g} ms")
                return None
            omega_imu, n_imu, d, q_imu = got_imu
            omega_body = tm.R_body_imu @ omega_imu
            dts["imu"] = d / 1e9
            R = T_world_body[:3, :3] if T_world_body is not None else (
                quat_to_matrix(q_imu) @ tm.R_body_imu.T if q_imu is not None else None)
            varpi = None if R is None else varpi_from_gyro(R, omega_body)
        gt: dict[str, np.ndarray] = {}
        for name in tm.groundtruth:
            got = self._pose_at(p, f"groundtruth.{name}")
            if got is not None:
                gt[name] = got[0]
                dts[f"groundtruth.{name}"] = got[1] / 1e9
        cmd = None
        labels: tuple[str, ...] = ()
        for key in ("command.array", "command.twist"):
            if key in self._buffers:
                got_c = self._nearest_value(p, key)
                if got_c is not None:
                    c, d = got_c
                    cmd = c.values if key == "command.array" else c.values[[0, 1, 2, 5]]
                    labels = c.labels if key == "command.array" else ("vx", "vy", "vz", "wz")
                    dts["command"] = d / 1e9
                    break
        state = None
        if "control_state" in self._buffers:
            got_s = self._nearest_value(p, "control_state")
            if got_s is not None:
                try:
                    state = json.loads(got_s[0])
                except json.JSONDecodeError:
                    summ.skipped[f"{tm.control_state}: not JSON"] += 1
        image = None
        enc = str(getattr(p.msg, "encoding", "") or getattr(p.msg, "format", ""))
        if decode:
            try:
                image = (M.decode_image(p.msg) if p.msgtype == "sensor_msgs/msg/Image"
                         else M.decode_compressed_image(p.msg))
            except M.UnsupportedEncoding as exc:
                raise LogError(f"{self.path}: {tm.camera.image} at {_fmt_t(p.t)}: {exc}") from None
        for k, v in dts.items():
            summ.dt.setdefault(k, RunningStats()).add(v)
        summ.frames_used += 1
        return LogFrame(index=p.index, t=p.t / 1e9, t_ns=p.t, t_rel=(p.t - self._first_t) / 1e9,
                           stamp_ns=p.stamp_ns, log_ns=p.log_ns, image=image, encoding=enc, camera=cam,
                           T_body_cam=tm.camera.T_body_cam, T_world_body=T_world_body, omega_body=omega_body,
                           varpi=varpi, n_imu=n_imu, q=q, dq=dq, joint_names=names, recorded_command=cmd,
                           recorded_command_labels=labels, recorded_state=state, groundtruth=gt, dt=dts)

    def _nearest_value(self, p: _Pending, key: str) -> tuple[Any, int] | None:
        b0, b1 = self._buffers[key].bracket(p.t)
        best = None
        for b in (b0, b1):
            if b is not None and abs(b[0] - p.t) <= self.max_diff_ns and (best is None or abs(b[0] - p.t) < best[1]):
                best = (b[1], abs(b[0] - p.t))
        return best

    def _order(self, s: M.JointSample) -> tuple[np.ndarray | None, np.ndarray | None]:
        names = self.topic_map.joint_names
        if not names:
            return s.position, (s.velocity if s.velocity.size == s.position.size else None)
        idx = {n: i for i, n in enumerate(s.names)}
        if any(n not in idx for n in names):
            return None, None
        sel = [idx[n] for n in names]
        return s.position[sel], (s.velocity[sel] if s.velocity.size == s.position.size else None)

    def _joints_at(self, p: _Pending) -> tuple[np.ndarray | None, np.ndarray | None, tuple[str, ...], int] | None:
        names_out = self.topic_map.joint_names
        if self._mode("joints") == "latest":
            got = self._latest(p, "joints")
            if got is None:
                return None
            q, dq = self._order(got[0])
            return q, dq, names_out or got[0].names, got[1]
        got2 = self._nearest("joints", p.t)
        if got2 is None:
            return None
        s0, s1, t0, t1, d = got2
        q0, dq0 = self._order(s0)
        q1, dq1 = self._order(s1)
        if q0 is None or q1 is None:
            return None, None, (), d
        q = interpolate_vector(p.t, t0, q0, t1, q1) if q0.shape == q1.shape else q0
        dq = (interpolate_vector(p.t, t0, dq0, t1, dq1) if dq0 is not None and dq1 is not None
              and dq0.shape == dq1.shape else dq0)
        return q, dq, names_out or s0.names, d

    def _imu_at(self, p: _Pending, t_prev: int | None) -> tuple[np.ndarray, int, int, np.ndarray | None] | None:
        if self._mode("imu") == "latest":
            got = self._latest(p, "imu")
            if got is None:
                return None
            return got[0].omega_body, 1, got[1], got[0].q_wxyz
        buf = self._buffers["imu"]
        t_a = p.t - self.max_diff_ns if t_prev is None else t_prev
        sel = buf.interval(t_a, p.t)
        if sel:
            last = sel[-1]
            d = p.t - (last.stamp_ns if self.time_source == "header" else last.log_ns)
            return np.mean([s.omega_body for s in sel], axis=0), len(sel), abs(d), last.q_wxyz
        got = self._nearest("imu", p.t)
        if got is None:
            return None
        s0, s1, t0, t1, d = got
        return interpolate_vector(p.t, t0, s0.omega_body, t1, s1.omega_body), 1, d, s0.q_wxyz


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
            ``camera_info`` (a :class:`~uamtool.replay.messages.CameraInfo` calibration),
            ``max_latency`` (s, how long a frame waits for late samples, in log time).

    Raises:
        LogError: the log cannot be read or does not fit the topic map.
        ConfigError: the topic map file is invalid, or none was given and the proposal is ambiguous.
    """
    from uamtool.errors import ConfigError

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
