"""Opening a ROS log, checking it against a topic map, and its message stream.

``open_reader(path)`` opens a ROS 1 ``.bag`` (compressed chunks too), a ROS 2 bag folder (sqlite3
or mcap storage) or a bare ``.mcap``/``.db3`` file with ``rosbags.highlevel.AnyReader``.
:func:`check_log` validates a topic map against the log's topics and :func:`read_messages` yields
the deserialised messages of the topics asked for, in log order. Every problem is a
:class:`~uamtool.errors.LogError` with one line naming the file, the topic and the time.

A damaged log is read up to the damage, not refused whole: one that ``rosbags`` cannot open (a
truncated file, no summary or index, a sqlite3 database shorter than its header says) through
:class:`~uamtool.io.logs.salvage.SalvageReader`, one that fails mid-way (a corrupt chunk or
database page) up to the failing chunk or page. :attr:`LogReader.damage` then
says where it stopped, in one line (``recording.mcap: truncated at byte 3,412,001 (log time
12.40 s): 9,047 messages readable``).
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from uamtool.errors import LogError
from uamtool.io.logs import messages as M
from uamtool.io.logs.salvage import Damage, SalvageReader
from uamtool.io.logs.topicmap import TopicMap

__all__ = ["Damage", "LogReader", "LogSpan", "check_log", "exception_text", "format_time", "message_time", "open_reader",
           "read_messages"]

#: The message types each role of a topic map accepts (ground truth: :data:`~M.POSE_TYPES`).
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "camera.image": M.IMAGE_TYPES, "camera.info": M.CAMERA_INFO_TYPES, "imu": M.IMU_TYPES,
    "base_pose": M.POSE_TYPES, "joints": M.JOINT_TYPES, "command.twist": M.TWIST_TYPES,
    "command.array": M.ARRAY_TYPES, "control_state": M.STRING_TYPES,
}


def format_time(ns: int | None) -> str:
    """``"12.345678 s"`` for a time in ns (``"?"`` for None), as the error messages write it."""
    return "?" if ns is None else f"{ns / 1e9:.6f} s"


def exception_text(exc: BaseException) -> str:
    """An exception's message on one line (its type name when it has none)."""
    msg = " ".join(str(a) for a in exc.args) if exc.args else type(exc).__name__
    return msg.replace("\n", " ")


def message_time(msg: Any, log_ns: int, time_source: str) -> int:
    """The time of a message in the chosen base: its header stamp (``"header"``; log time for a
    message without a header) or its log time (``"log"``), in ns."""
    if time_source == "header":
        st = M.header_stamp_ns(msg)
        if st is not None:
            return st
    return log_ns


class LogReader:
    """An open log: ``rosbags``' ``AnyReader`` on an intact log, a :class:`SalvageReader` on a damaged one.

    Offers the subset of ``AnyReader`` the readers use (``connections``, ``topics``,
    ``message_count``, ``start_time``, ``end_time``, ``is2``, ``typestore``, :meth:`deserialize`,
    :meth:`messages`, :meth:`close`) and :attr:`damage`: where the log stops being readable, found
    when opening (no summary or index) or while reading (a corrupt chunk in the middle); the
    messages before it are read, the iteration ends there instead of raising.
    """

    def __init__(self, path: Path, backend: Any, damage: Damage | None = None) -> None:
        self.path, self.backend, self.damage = path, backend, damage
        self.closed = False

    @property
    def connections(self) -> list[Any]:
        return list(self.backend.connections)

    @property
    def topics(self) -> dict[str, Any]:
        return dict(self.backend.topics)

    @property
    def message_count(self) -> int:
        return int(self.backend.message_count)

    @property
    def start_time(self) -> int:
        return int(self.backend.start_time)

    @property
    def end_time(self) -> int:
        return int(self.backend.end_time)

    @property
    def is2(self) -> bool:
        return bool(self.backend.is2)

    @property
    def typestore(self) -> Any:
        return self.backend.typestore

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self.backend.deserialize(raw, msgtype)

    def messages(self, connections: Collection[Any] = (), start: int | None = None,
                 stop: int | None = None) -> Iterator[tuple[Any, int, bytes]]:
        """``(connection, log_ns, raw)`` in log order up to the first damage (recorded in :attr:`damage`)."""
        it = self.backend.messages(connections=list(connections), start=start, stop=stop)
        n = 0
        last: int | None = None
        while True:
            try:
                conn, log_ns, raw = next(it)
            except StopIteration:
                return
            except Exception:  # noqa: BLE001 - rosbags raises several types for a damaged chunk or page
                self.mark_damaged("corrupt", last, n, detail=_unreadable(self.path))
                return
            n += 1
            last = log_ns
            yield conn, log_ns, raw

    def mark_damaged(self, kind: str, log_ns: int | None, messages: int, *, topic: str | None = None,
                     detail: str = "") -> None:
        """Record that the log stops being readable here (the first damage found is kept)."""
        if self.damage is None:
            self.damage = Damage(self.path, kind, None, log_ns, messages, topic=topic, detail=detail)

    def close(self) -> None:
        """Close the log (idempotent)."""
        if not self.closed:
            self.closed = True
            self.backend.close()


def _unreadable(p: Path) -> str:
    """What failed when a log stops mid-way: a database page (ROS 2 sqlite3) or a chunk (MCAP, ROS 1 bag)."""
    if p.suffix == ".db3" or (p.is_dir() and any(p.glob("*.db3"))):
        return "a database page after it cannot be read"
    return "a chunk after it cannot be read or decompressed"


def _salvage(p: Path) -> tuple[SalvageReader | None, str | None]:
    """A :class:`SalvageReader` on a damaged ``.mcap``/``.bag``/``.db3`` (or the one MCAP or sqlite3 file of a
    ROS 2 bag folder), or None with why it cannot be read (None when salvage does not apply)."""
    target = p
    if p.is_dir():
        files = sorted([*p.glob("*.mcap"), *p.glob("*.db3")])
        if len(files) != 1:
            return None, None
        target = files[0]
    if target.suffix not in (".mcap", ".bag", ".db3"):
        return None, None
    try:
        sal = SalvageReader(target)
    except LogError as exc:
        return None, str(exc).split(": ", 1)[-1]
    if sal.message_count == 0:
        return None, (sal.damage.what() if sal.damage is not None else "no messages")
    return sal, None


def open_reader(path: str | Path) -> LogReader:
    """An opened :class:`LogReader` on ``path`` (``.bag``, bag folder, ``.mcap``, ``.db3``).

    A log ``rosbags`` cannot open (a truncated file, a damaged summary or index) is read up to its
    damage by :class:`~uamtool.io.logs.salvage.SalvageReader`; :attr:`LogReader.damage` says where.

    Raises:
        LogError: the path is missing, not a ROS log, or damaged before its first message.
    """
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: log not found")
    if p.is_file() and p.stat().st_size == 0:
        raise LogError(f"{p}: the log is empty (0 bytes)")
    try:
        reader = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises several types (AnyReaderError, ReaderError, struct/OS errors)
        why = exception_text(exc)
        if "Profile is not ros2" in why:
            why += " (an MCAP file with ROS 1 messages: rosbags reads ROS 2 MCAP only; record ROS 1 as .bag)"
        sal, reason = _salvage(p) if "Profile is not ros2" not in why else (None, None)
        if sal is not None:
            return LogReader(p, sal, sal.damage)
        raise LogError(f"{p}: cannot read log: {reason or why}") from None
    return LogReader(p, reader)


@dataclass(frozen=True)
class LogSpan:
    """What :func:`check_log` found: every topic as ``(msgtype, count)`` and the log's time span (ns)."""

    topics: dict[str, tuple[str, int]]
    start_ns: int
    end_ns: int


def check_log(reader: Any, topic_map: TopicMap, path: Path, calibration: M.CameraInfo | None) -> LogSpan:
    """Check that the log has every topic of ``topic_map``, with a fitting type, and a camera model.

    Raises:
        LogError: an empty log, a missing topic, a topic of the wrong type, a TF topic without its
            frame pair, an empty camera topic, or no CameraInfo and no ``calibration``.
    """
    topics = {t: (info.msgtype or "?", info.msgcount) for t, info in reader.topics.items()}
    if reader.message_count == 0:
        raise LogError(f"{path}: the log is empty (no messages)")
    tm = topic_map
    for role, topic in tm.topics().items():
        if topic not in topics:
            raise LogError(f"{path}: topic map {tm.source} names {topic} ({role}), which is not in the log "
                           f"(topics: {', '.join(sorted(topics))})")
        msgtype = topics[topic][0]
        allowed = M.POSE_TYPES if role.startswith("groundtruth.") else ROLE_TYPES[role]
        if msgtype not in allowed:
            raise LogError(f"{path}: {topic} ({role}) is {msgtype}; expected {' or '.join(allowed)}")
    for name, ps in [("base_pose", tm.base_pose), *((f"groundtruth.{k}", v) for k, v in tm.groundtruth.items())]:
        if ps is not None and topics[ps.topic][0] in M.TF_TYPES and (ps.parent is None or ps.child is None):
            raise LogError(f"{path}: {ps.topic} ({name}) is a TF topic; the topic map must name its "
                           "parent and child frames")
    if topics[tm.camera.image][1] == 0:
        raise LogError(f"{path}: camera topic {tm.camera.image} has no messages")
    if calibration is None:
        if tm.camera.info is None:
            raise LogError(f"{path}: camera {tm.camera.image} has no CameraInfo topic in the topic map and no "
                           "calibration was given (set [camera] info, or K/D/width/height, or --calibration)")
        if topics[tm.camera.info][1] == 0:
            raise LogError(f"{path}: CameraInfo topic {tm.camera.info} has no messages and no calibration was "
                           "given")
    return LogSpan(topics, int(reader.start_time), int(reader.end_time))


def read_messages(reader: LogReader, topics: Collection[str], path: Path, *, start: int | None = None,
                  stop: int | None = None) -> Iterator[tuple[str, str, int, Any]]:
    """``(topic, msgtype, log_ns, message)`` of ``topics`` in log order, from ``start`` to ``stop`` (log ns).

    A log that cannot be read further, or a message that cannot be decoded, ends the stream there:
    :attr:`LogReader.damage` then says where (file, topic, time) and how many messages were read.
    """
    conns = [c for c in reader.connections if c.topic in topics]
    n = 0
    for conn, log_ns, raw in reader.messages(connections=conns, start=start, stop=stop):
        try:
            msg = reader.deserialize(raw, conn.msgtype)
        except Exception:  # noqa: BLE001 - rosbags raises several types for a damaged message
            reader.mark_damaged("corrupt", log_ns, n, topic=conn.topic,
                                detail=f"a {conn.msgtype} message does not decode")
            return
        n += 1
        yield conn.topic, conn.msgtype, log_ns, msg
