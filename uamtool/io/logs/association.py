"""Time association of a log's streams with a camera frame: buffers, nearest samples, interpolation.

Each associated stream (base pose, joints, IMU, ground truth, recorded commands, control state)
keeps its decoded samples in a :class:`StreamBuffer`, sorted by time in the chosen base and pruned
from the front, so memory stays bounded. For a frame at t, :class:`Associator` gives:

* pose at t (``"interpolate"``): linear in position, spherical-linear (slerp) in rotation, between
  the samples that bracket t (:func:`interpolate_pose`); joints linearly (:func:`interpolate_vector`);
* ω over a frame: the mean of the gyro samples in the frame interval (t_prev, t], at most
  :data:`IMU_WINDOW_NS` back (the nearest samples, interpolated, when there is none);
* ``"latest"``: the last sample *received* (log time) before the frame (for the IMU: that one sample);
* recorded commands and control states: the nearest sample.

The nearest sample must be within ``t_max_diff`` or the stream has nothing for the frame.
Functions and buffers work on integer nanoseconds.

An :class:`Associator` may start mid-log (``replay --workers``: each worker reads its own range,
from a warm-up window before it): :attr:`Associator.lookback` then fetches, on demand, a stream's
last sample before the window when a frame's bracket needs it; :attr:`Associator.monotonic` sees
every stamp the monotonic check sees, so that the check can be completed across ranges.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from uamtool.errors import LogError
from uamtool.geometry import make_transform, quat_to_matrix
from uamtool.io.logs import messages as M
from uamtool.io.logs.reader import format_time, message_time
from uamtool.io.logs.topicmap import PoseStream, TopicMap

__all__ = ["ASSOCIATIONS", "ASSOCIATION_STREAMS", "IMU_WINDOW_NS", "SIMULATOR_ASSOCIATION", "Associator",
           "PendingFrame", "RunningStats", "StreamBuffer", "association_modes", "backwards_error", "interpolate_pose",
           "interpolate_vector", "slerp"]

ASSOCIATIONS = ("interpolate", "latest")
ASSOCIATION_STREAMS = ("base_pose", "joints", "imu", "groundtruth")

#: What uamtool's simulator does (use with ``time_source="header"``): last mocap/joint sample received,
#: gyro averaged over the frame interval.
SIMULATOR_ASSOCIATION: dict[str, str] = {"base_pose": "latest", "joints": "latest", "imu": "interpolate"}

#: How far back the gyro mean over a frame interval reaches at most (ns): after a gap in the camera
#: stream the mean is over the last 0.5 s, not the whole gap (whose samples the buffers may not keep).
IMU_WINDOW_NS = 500_000_000


def backwards_error(path: Path, time_source: str, key: str, t: int, prev: int) -> LogError:
    """The error for stamps going backwards on ``key``: ``t`` after ``prev`` (ns)."""
    return LogError(f"{path}: {time_source} stamps go backwards on {key} at {format_time(t)} "
                    f"({(prev - t) / 1e6:.3f} ms before the previous message); try --time-source log")


def slerp(q0_wxyz: ArrayLike, q1_wxyz: ArrayLike, u: float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (scalar first), shortest path, u in [0, 1]."""
    q0 = np.asarray(q0_wxyz, dtype=float)
    q1 = np.asarray(q1_wxyz, dtype=float)
    q0 = q0 / np.linalg.norm(q0)
    q1 = q1 / np.linalg.norm(q1)
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    th = math.acos(min(1.0, d))
    s = math.sin(th)
    return (math.sin((1.0 - u) * th) / s) * q0 + (math.sin(u * th) / s) * q1


def _fraction(t: float, t0: float, t1: float) -> float:
    return 0.0 if t1 == t0 else (t - t0) / (t1 - t0)


def interpolate_vector(t: float, t0: float, x0: ArrayLike, t1: float, x1: ArrayLike) -> np.ndarray:
    """Linear interpolation of a vector between (t0, x0) and (t1, x1) (t0 <= t <= t1 expected)."""
    u = _fraction(t, t0, t1)
    a = np.asarray(x0, dtype=float)
    return a + u * (np.asarray(x1, dtype=float) - a)


def interpolate_pose(t: float, t0: float, p0: ArrayLike, q0_wxyz: ArrayLike, t1: float, p1: ArrayLike,
                     q1_wxyz: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Pose at ``t`` between two samples: position linear, rotation slerp. Returns ``(p, q_wxyz)``."""
    u = _fraction(t, t0, t1)
    return interpolate_vector(t, t0, p0, t1, p1), slerp(q0_wxyz, q1_wxyz, u)


def association_modes(association: str | Mapping[str, str]) -> dict[str, str]:
    """Stream → mode for :data:`ASSOCIATION_STREAMS` (missing streams interpolate); recorded commands
    and control states (``"command"``) always take the nearest sample.

    Raises:
        ValueError: an unknown stream or mode.
    """
    modes = ({k: association for k in ASSOCIATION_STREAMS} if isinstance(association, str)
             else {k: association.get(k, "interpolate") for k in ASSOCIATION_STREAMS})
    if isinstance(association, Mapping) and (bad := set(association) - set(ASSOCIATION_STREAMS)):
        raise ValueError(f"association streams are {ASSOCIATION_STREAMS}, got {sorted(bad)}")
    if any(m not in ASSOCIATIONS for m in modes.values()):
        raise ValueError(f"association must be one of {ASSOCIATIONS} (or a mapping of them), got {association!r}")
    return {**modes, "command": "interpolate"}


@dataclass
class RunningStats:
    """Count, mean, min and max of durations in integer nanoseconds, in constant memory.

    The total is an integer, so statistics gathered in parts (``replay --workers``: a range of the
    log each) and :meth:`merge`-d are those of one pass over all the values, bit for bit.
    ``mean``, ``lo`` and ``hi`` are in seconds.
    """

    n: int = 0
    total_ns: int = 0
    lo_ns: int | None = None
    hi_ns: int | None = None

    def add_ns(self, ns: int) -> None:
        self.n += 1
        self.total_ns += ns
        self.lo_ns = ns if self.lo_ns is None or ns < self.lo_ns else self.lo_ns
        self.hi_ns = ns if self.hi_ns is None or ns > self.hi_ns else self.hi_ns

    def merge(self, other: RunningStats) -> None:
        """Add the values ``other`` counted (the result does not depend on the order of the parts)."""
        self.n += other.n
        self.total_ns += other.total_ns
        for ns in (other.lo_ns, other.hi_ns):
            if ns is not None:
                self.lo_ns = ns if self.lo_ns is None or ns < self.lo_ns else self.lo_ns
                self.hi_ns = ns if self.hi_ns is None or ns > self.hi_ns else self.hi_ns

    @property
    def mean(self) -> float:
        return self.total_ns / self.n / 1e9 if self.n else math.nan

    @property
    def lo(self) -> float:
        return math.inf if self.lo_ns is None else self.lo_ns / 1e9

    @property
    def hi(self) -> float:
        return -math.inf if self.hi_ns is None else self.hi_ns / 1e9

    def as_dict(self) -> dict[str, float | int | None]:
        """``{"n", "mean", "min", "max"}`` in seconds; the statistics are None when there were no values."""
        if not self.n:
            return {"n": 0, "mean": None, "min": None, "max": None}
        return {"n": self.n, "mean": self.mean, "min": self.lo, "max": self.hi}


class StreamBuffer:
    """Time-sorted samples of one stream (times in the chosen base, ns), pruned from the front."""

    __slots__ = ("items", "key", "times")

    def __init__(self, key: str) -> None:
        self.key = key
        self.times: deque[int] = deque()
        self.items: deque[Any] = deque()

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
class PendingFrame:
    """A camera message waiting for the samples that bracket its time (ns)."""

    index: int
    t: int
    stamp_ns: int
    log_ns: int
    msg: Any
    msgtype: str
    t_prev: int | None
    latest: dict[str, Any]  # association="latest": the last sample of each stream at arrival


Nearest = tuple[Any, Any, int, int, int]  # sample before, sample after, their times, |Δt| to the nearer


class Associator:
    """The buffers of every associated stream of a topic map, and their samples at a frame's time.

    Args:
        topic_map: which topics are which streams (and the joint order, IMU mounting).
        keys: the buffer keys to keep (``"imu"``, ``"base_pose"``, ``"joints"``, ``"command.twist"``,
            ``"command.array"``, ``"control_state"``, ``"groundtruth.<name>"``).
        modes: stream → association mode, from :func:`association_modes`.
        time_source: ``"header"`` or ``"log"``.
        max_diff_ns: the largest |Δt| to a sample used; ``retention_ns``: how long samples are kept.
        skipped: counts the messages skipped (NaN/inf, invalid poses) by reason.
        latency: log − header time statistics per topic, filled as samples arrive.
    """

    def __init__(self, topic_map: TopicMap, keys: list[str], modes: Mapping[str, str], *, time_source: str,
                 max_diff_ns: int, retention_ns: int, skipped: Counter[str], latency: dict[str, RunningStats],
                 path: Path) -> None:
        self.topic_map = topic_map
        self.association = dict(modes)
        self.time_source = time_source
        self.max_diff_ns = max_diff_ns
        self.retention_ns = retention_ns
        self.skipped = skipped
        self.latency_stats = latency
        self.path = path
        self.buffers: dict[str, StreamBuffer] = {k: StreamBuffer(k) for k in keys}
        self._modes: dict[str, str] = {}
        self._last_t: dict[str, int] = {}
        self._twist_log_stamp: tuple[int, int] | None = None
        self.waited = [b for k, b in self.buffers.items() if self.mode(k) == "interpolate"]
        #: Whether :attr:`skipped` and the latency statistics count the messages now added (a range read
        #: on its own counts only the messages it owns, not its warm-up).
        self.counting = True
        #: ``lookback(key)``: the samples of the stream's last message before the buffers start, for
        #: the keys in :attr:`front_open` (a range read on its own); called once per key when needed.
        self.lookback: Callable[[str], list[tuple[int, Any]]] | None = None
        self.front_open: set[str] = set()
        #: ``monotonic(key, t, first)``: told every stamp the monotonic check accepts, ``first`` when
        #: the key had none before (so nothing to compare it with here).
        self.monotonic: Callable[[str, int, bool], None] | None = None

    def mode(self, key: str) -> str:
        """The association mode of a buffer key (``"groundtruth.target"`` → the ``groundtruth`` mode)."""
        mode = self._modes.get(key)
        if mode is None:
            mode = self._modes[key] = self.association[key.split(".")[0] if key != "control_state" else "command"]
        return mode

    # -- arrival ------------------------------------------------------------------------------
    def check_monotonic(self, key: str, t: int) -> None:
        """Raise a LogError when ``t`` goes back from the previous time seen on ``key``."""
        prev = self._last_t.get(key)
        if prev is not None and t < prev:
            raise backwards_error(self.path, self.time_source, key, t, prev)
        self._last_t[key] = t
        if self.monotonic is not None:
            self.monotonic(key, t, prev is None)

    def latency(self, topic: str, stamp: int | None, log_ns: int) -> None:
        """Count the log − header time of a message (nothing without a header stamp)."""
        if stamp is not None and self.counting:
            self.latency_stats.setdefault(topic, RunningStats()).add_ns(log_ns - stamp)

    def latest(self) -> dict[str, Any]:
        """The last sample of each ``"latest"`` stream (None where there is none yet)."""
        return {k: b.items[-1] if b.items else None for k, b in self.buffers.items() if self.mode(k) == "latest"}

    def _skip(self, why: str) -> None:
        if self.counting:
            self.skipped[why] += 1

    def samples(self, key: str, ps: PoseStream | None, topic: str, msgtype: str, msg: Any,
                log_ns: int) -> list[tuple[int, Any]]:
        """The decoded samples of one message with their times; skipped ones are counted (when :attr:`counting`)."""
        if key == "imu":
            s = M.imu_from_msg(msg, log_ns)
            if not M.is_finite_sample(s.omega_body):
                self._skip(f"{topic}: NaN/inf angular velocity")
                return []
            return [(message_time(msg, log_ns, self.time_source), s)]
        if key == "base_pose" or key.startswith("groundtruth."):
            assert ps is not None
            samples = []
            for p in M.poses_from_msg(msg, msgtype, log_ns):
                if ps.parent is not None and p.parent != ps.parent.lstrip("/"):
                    continue
                if ps.child is not None and p.child != ps.child.lstrip("/"):
                    continue
                if not (M.is_finite_sample(p.position, p.q_wxyz) and M.quat_is_valid(p.q_wxyz)):
                    self._skip(f"{topic}: NaN/inf or invalid pose")
                    continue
                samples.append((p.stamp_ns if self.time_source == "header" else log_ns, p))
            return samples
        if key == "joints":
            j = M.joint_state_from_msg(msg, log_ns)
            if not M.is_finite_sample(j.position):
                self._skip(f"{topic}: NaN/inf joint position")
                return []
            return [(message_time(msg, log_ns, self.time_source), j)]
        if key.startswith("command."):
            c = M.command_from_msg(msg, msgtype, log_ns)
            t_c = c.stamp_ns if self.time_source == "header" else log_ns
            if key == "command.twist":
                self._twist_log_stamp = (log_ns, t_c)
            elif self._twist_log_stamp is not None and self._twist_log_stamp[0] == log_ns:
                t_c = self._twist_log_stamp[1]  # McapRecorder.command(): the array goes with the twist's stamp
            return [(t_c, c)]
        if key == "control_state":
            return [(log_ns, str(msg.data))]
        raise AssertionError(key)  # pragma: no cover - every key is handled above

    def add(self, key: str, ps: PoseStream | None, topic: str, msgtype: str, msg: Any, log_ns: int) -> None:
        """Decode one message of stream ``key`` into its buffer."""
        buf = self.buffers[key]
        where = f"{topic} ({ps.parent}->{ps.child})" if ps is not None and ps.child else topic
        for t, s in self.samples(key, ps, topic, msgtype, msg, log_ns):
            self.check_monotonic(where, t)
            if key != "control_state" and not key.startswith("command.array"):
                self.latency(topic, getattr(s, "stamp_ns", None), log_ns)
            buf.add(t, s)

    # -- housekeeping ---------------------------------------------------------------------------
    def caught_up(self, t: int) -> bool:
        """Every interpolated stream has a sample at or after ``t``."""
        return all(b.times and b.times[-1] >= t for b in self.waited)

    def prune(self, marks: list[int]) -> None:
        """Drop the samples no frame can use any more: older than the retention window and, with
        ``marks`` (the earliest frame times still to associate), than ``min(marks) - t_max_diff``."""
        for b in self.buffers.values():
            if b.latest_t is None:
                continue
            cutoff = b.latest_t - self.retention_ns
            if marks:
                cutoff = max(cutoff, min(marks) - self.max_diff_ns)
            b.prune(cutoff)

    # -- association ----------------------------------------------------------------------------
    def bracket(self, key: str, t: int) -> tuple[tuple[int, Any] | None, tuple[int, Any] | None]:
        """:meth:`StreamBuffer.bracket`; with no sample at or before ``t`` in a buffer that starts mid-log
        (:attr:`front_open`), the stream's last sample before it is fetched first (:attr:`lookback`)."""
        buf = self.buffers[key]
        b0, b1 = buf.bracket(t)
        if b0 is None and key in self.front_open:
            self.front_open.discard(key)
            assert self.lookback is not None
            for ts, s in reversed(self.lookback(key)):
                buf.times.appendleft(ts)
                buf.items.appendleft(s)
            b0, b1 = buf.bracket(t)
        return b0, b1

    def nearest(self, key: str, t: int) -> Nearest | None:
        """(before, after, t0, t1, |Δt| to the nearest) or None when nothing is within t_max_diff."""
        b0, b1 = self.bracket(key, t)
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

    def nearest_value(self, p: PendingFrame, key: str) -> tuple[Any, int] | None:
        """The sample nearest the frame time and its |Δt|, or None when none is within t_max_diff."""
        b0, b1 = self.bracket(key, p.t)
        best = None
        for b in (b0, b1):
            if b is not None and abs(b[0] - p.t) <= self.max_diff_ns and (best is None or abs(b[0] - p.t) < best[1]):
                best = (b[1], abs(b[0] - p.t))
        return best

    def latest_at(self, p: PendingFrame, key: str) -> tuple[Any, int] | None:
        """The frame's ``"latest"`` sample of ``key`` and its |Δt|, or None (none, or too far)."""
        s = p.latest.get(key)
        if s is None:
            return None
        t = s.stamp_ns if (self.time_source == "header" and hasattr(s, "stamp_ns")) else getattr(s, "log_ns", p.log_ns)
        if abs(p.t - t) > self.max_diff_ns:
            return None
        return s, abs(p.t - t)

    def pose_at(self, p: PendingFrame, key: str) -> tuple[np.ndarray, int] | None:
        """A pose stream's 4x4 pose at the frame time and its |Δt| (ns), or None."""
        if self.mode(key) == "latest":
            got = self.latest_at(p, key)
            return None if got is None else (got[0].T, got[1])
        near = self.nearest(key, p.t)
        if near is None:
            return None
        s0, s1, t0, t1, d = near
        pos, q = interpolate_pose(p.t, t0, s0.position, s0.q_wxyz, t1, s1.position, s1.q_wxyz)
        return make_transform(quat_to_matrix(q), pos), d

    def _order(self, s: M.JointSample) -> tuple[np.ndarray | None, np.ndarray | None]:
        names = self.topic_map.joint_names
        if not names:
            return s.position, (s.velocity if s.velocity.size == s.position.size else None)
        idx = {n: i for i, n in enumerate(s.names)}
        if any(n not in idx for n in names):
            return None, None
        sel = [idx[n] for n in names]
        return s.position[sel], (s.velocity[sel] if s.velocity.size == s.position.size else None)

    def joints_at(self, p: PendingFrame) -> tuple[np.ndarray | None, np.ndarray | None, tuple[str, ...], int] | None:
        """``(q, dq, names, |Δt|)`` at the frame time in the topic map's joint order, or None.

        ``q`` is None when the joint state lacks a joint the topic map names.
        """
        names_out = self.topic_map.joint_names
        if self.mode("joints") == "latest":
            got = self.latest_at(p, "joints")
            if got is None:
                return None
            q, dq = self._order(got[0])
            return q, dq, names_out or got[0].names, got[1]
        near = self.nearest("joints", p.t)
        if near is None:
            return None
        s0, s1, t0, t1, d = near
        q0, dq0 = self._order(s0)
        q1, dq1 = self._order(s1)
        if q0 is None or q1 is None:
            return None, None, (), d
        q = interpolate_vector(p.t, t0, q0, t1, q1) if q0.shape == q1.shape else q0
        dq = (interpolate_vector(p.t, t0, dq0, t1, dq1) if dq0 is not None and dq1 is not None
              and dq0.shape == dq1.shape else dq0)
        return q, dq, names_out or s0.names, d

    def imu_at(self, p: PendingFrame) -> tuple[np.ndarray, int, int, np.ndarray | None] | None:
        """``(ω in the IMU frame, samples averaged, |Δt|, the last sample's attitude q_wxyz or None)``.

        ω is the mean over the frame interval (t_prev, t] (the first frame: ``t_max_diff`` back; at
        most :data:`IMU_WINDOW_NS` back), else the nearest samples interpolated; None when nothing is
        within ``t_max_diff``.
        """
        if self.mode("imu") == "latest":
            got = self.latest_at(p, "imu")
            if got is None:
                return None
            return got[0].omega_body, 1, got[1], got[0].q_wxyz
        t_a = p.t - self.max_diff_ns if p.t_prev is None else max(p.t_prev, p.t - IMU_WINDOW_NS)
        sel = self.buffers["imu"].interval(t_a, p.t)
        if sel:
            last = sel[-1]
            d = p.t - (last.stamp_ns if self.time_source == "header" else last.log_ns)
            return np.mean([s.omega_body for s in sel], axis=0), len(sel), abs(d), last.q_wxyz
        near = self.nearest("imu", p.t)
        if near is None:
            return None
        s0, s1, t0, t1, d = near
        return interpolate_vector(p.t, t0, s0.omega_body, t1, s1.omega_body), 1, d, s0.q_wxyz
