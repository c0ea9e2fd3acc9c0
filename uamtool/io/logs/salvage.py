"""Reading the intact part of a damaged log: a truncated or partly corrupt MCAP, ROS 1 bag or ROS 2 sqlite3 bag.

A log whose summary or index is missing or damaged (a recorder killed mid-write, a copy cut
short, a flipped byte) cannot be opened by ``rosbags``' indexed readers. :class:`SalvageReader`
reads it front to back, record by record, up to the first damage:

* **MCAP**: the ``mcap`` library's :class:`~mcap.stream_reader.StreamReader` (no summary needed,
  chunk CRCs checked), messages decoded with a ``rosbags`` typestore (the ROS 2 Humble types, plus
  the schemas in the file);
* **ROS 1 bag** (format 2.0): chunk by chunk (``none``, ``bz2`` and ``lz4`` compression), the
  connection records inside the chunks give topics and message definitions;
* **ROS 2 sqlite3** (``.db3``): the standard library's :mod:`sqlite3` on a read-only connection, the
  ``topics`` and ``message_definitions`` tables, then the ``messages`` table row by row in its own
  (insertion, i.e. recording) order up to the first page that cannot be read; the messages are
  decoded with the same ``rosbags`` typestore as MCAP. The table's own b-tree is walked rather than
  the ``timestamp`` index, so a damaged index page loses nothing and a truncated copy keeps every
  row whose pages it still holds.

What could not be read is a :class:`Damage`: where (byte offset, log time), why, and how many
messages are readable, in one line (``recording.mcap: truncated at byte 3,412,001 (log time
12.40 s): 9,047 messages readable``). Messages are yielded in log-time order within a window of
:data:`REORDER_WINDOW_NS` (a recorder writes sensor samples when taken, stamped when received).
Memory is bounded by one chunk plus that window.
"""

from __future__ import annotations

import bz2
import heapq
import io
import sqlite3
import struct
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import lz4.frame
from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded, UnsupportedCompressionError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from uamtool.errors import LogError

__all__ = ["REORDER_WINDOW_NS", "Damage", "SalvageReader"]

#: Messages out of log-time order by more than this (ns) in the file are yielded in file order.
REORDER_WINDOW_NS = 5_000_000_000

ROSBAG_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


@dataclass(frozen=True)
class Damage:
    """Where a log stops being readable.

    Attributes:
        path: the log file.
        kind: ``"truncated"`` (the file ends inside a record) or ``"corrupt"`` (a record fails its
            checks or cannot be decoded).
        byte: offset of the first unreadable record (None when the reader cannot tell).
        log_ns: log time of the last readable message (None when there is none).
        messages: messages readable before the damage.
        topic: the topic of the message that could not be decoded, when that is the damage.
        detail: what was wrong, in words.
    """

    path: Path
    kind: str
    byte: int | None
    log_ns: int | None
    messages: int
    topic: str | None = None
    detail: str = ""

    def text(self) -> str:
        """One line: ``recording.mcap: truncated at byte 3,412,001 (log time 12.40 s): 9,047 messages readable``."""
        return f"{self.path}: {self.what()}"

    def what(self) -> str:
        """:meth:`text` without the file name in front."""
        where = f" at byte {self.byte:,}" if self.byte is not None else ""
        if self.topic is not None:
            where += f" on {self.topic}"
        when = f" (log time {self.log_ns / 1e9:.2f} s)" if self.log_ns is not None else ""
        why = f", {self.detail}" if self.detail else ""
        return f"{self.kind}{where}{when}{why}: {self.messages:,} messages readable"


@dataclass
class SalvagedConnection:
    """A topic's connection in a salvaged log (what the readers need of ``rosbags``' ``Connection``)."""

    id: int
    topic: str
    msgtype: str


@dataclass
class SalvagedTopic:
    """``msgtype`` and ``msgcount`` of a topic (as ``rosbags``' ``TopicInfo``)."""

    msgtype: str
    msgcount: int = 0


@dataclass
class _Scan:
    connections: dict[int, SalvagedConnection] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    start: int | None = None
    end: int | None = None
    n: int = 0
    damage: Damage | None = None


class _Bounded(io.RawIOBase):
    """A file whose reads never ask for more than what is left (a corrupt length allocates nothing)."""

    def __init__(self, f: IO[bytes], size: int) -> None:
        self.f, self.size = f, size

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        n = min(len(b), max(0, self.size - self.f.tell()))
        data = self.f.read(n)
        b[: len(data)] = data
        return len(data)

    def tell(self) -> int:
        return self.f.tell()


class _Truncated(Exception):
    pass


class _Corrupt(Exception):
    pass


def _normalize(msgtype: str) -> str:
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else msgtype


class SalvageReader:
    """The readable part of a damaged ``.mcap``, ROS 1 ``.bag`` or ROS 2 ``.db3`` (see the module docstring).

    Offers what :class:`uamtool.io.logs.reader.LogReader` needs of ``rosbags``' ``AnyReader``:
    ``connections``, ``topics``, ``message_count``, ``start_time``, ``end_time``, ``is2``,
    ``typestore``, :meth:`deserialize` and :meth:`messages`; :attr:`damage` says where it stops.

    Raises:
        LogError: the file is none of these (no MCAP, ROS 1 bag or SQLite magic).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            head = f.read(len(SQLITE_MAGIC))
        self.format = ("mcap" if head.startswith(b"\x89MCAP") else "bag" if head.startswith(ROSBAG_MAGIC)
                       else "sqlite3" if head == SQLITE_MAGIC else "")
        if not self.format:
            raise LogError(f"{self.path}: not an MCAP file, a ROS 1 bag or a ROS 2 sqlite3 database "
                           "(no magic bytes at its start)")
        self.is2 = self.format != "bag"
        self.typestore = get_typestore(Stores.ROS2_HUMBLE if self.is2 else Stores.EMPTY)
        scan = _Scan()
        for _ in self._records(scan, registering=True):
            pass
        self._scan = scan
        self.damage = scan.damage
        self.connections = list(scan.connections.values())

    # -- what AnyReader offers -----------------------------------------------------------------
    @property
    def topics(self) -> dict[str, SalvagedTopic]:
        out: dict[str, SalvagedTopic] = {}
        for c in self.connections:
            t = out.setdefault(c.topic, SalvagedTopic(c.msgtype))
            t.msgcount += self._scan.counts.get(c.id, 0)
        return out

    @property
    def message_count(self) -> int:
        return self._scan.n

    @property
    def start_time(self) -> int:
        return self._scan.start or 0

    @property
    def end_time(self) -> int:
        return (self._scan.end or 0) + 1

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self.typestore.deserialize_cdr(raw, msgtype) if self.is2 else self.typestore.deserialize_ros1(raw,
                                                                                                           msgtype)

    def messages(self, connections: Collection[SalvagedConnection] = (), start: int | None = None,
                 stop: int | None = None) -> Iterator[tuple[SalvagedConnection, int, bytes]]:
        """``(connection, log_ns, raw)`` up to the damage, in log-time order (within :data:`REORDER_WINDOW_NS`)."""
        ids = {c.id for c in connections} if connections else None
        heap: list[tuple[int, int, int, bytes]] = []
        seq = 0
        newest = None
        for cid, log_ns, raw in self._records(_Scan(), registering=False):
            if ids is not None and cid not in ids:
                continue
            if (start is not None and log_ns < start) or (stop is not None and log_ns >= stop):
                continue
            heapq.heappush(heap, (log_ns, seq, cid, raw))
            seq += 1
            newest = log_ns if newest is None else max(newest, log_ns)
            while heap and heap[0][0] < newest - REORDER_WINDOW_NS:
                t, _, c, r = heapq.heappop(heap)
                yield self._scan.connections[c], t, r
        while heap:
            t, _, c, r = heapq.heappop(heap)
            yield self._scan.connections[c], t, r

    def close(self) -> None:
        """Nothing stays open between reads."""

    # -- the record scan -------------------------------------------------------------------------
    def _records(self, scan: _Scan, *, registering: bool) -> Iterator[tuple[int, int, bytes]]:
        """``(connection id, log_ns, raw)`` of every readable message in file order; fills ``scan``."""
        limit = self._scan.n if not registering else None  # the second pass stops where the first did
        reader = {"mcap": self._mcap_records, "bag": self._bag_records, "sqlite3": self._sqlite_records}[self.format]
        with open(self.path, "rb") as f:
            try:
                for _, cid, log_ns, raw in reader(f, scan, registering):
                    if limit is not None and scan.n >= limit:
                        return
                    scan.n += 1
                    scan.counts[cid] = scan.counts.get(cid, 0) + 1
                    scan.start = log_ns if scan.start is None else min(scan.start, log_ns)
                    scan.end = log_ns if scan.end is None else max(scan.end, log_ns)
                    yield cid, log_ns, raw
            except _Truncated as exc:
                scan.damage = Damage(self.path, "truncated", int(exc.args[0]), scan.end, scan.n,
                                     detail=str(exc.args[1]) if len(exc.args) > 1 else "")
            except _Corrupt as exc:
                byte = None if exc.args[0] is None else int(exc.args[0])
                scan.damage = Damage(self.path, "corrupt", byte, scan.end, scan.n, detail=str(exc.args[1]))

    def _mcap_records(self, f: IO[bytes], scan: _Scan, registering: bool) -> Iterator[tuple[int, int, int, bytes]]:
        buffered = io.BufferedReader(_Bounded(f, self.size), buffer_size=1 << 16)
        stream = StreamReader(buffered, validate_crcs=True, record_size_limit=self.size)
        schemas: dict[int, Schema] = {}
        records = stream.records
        last = 0  # end of the last complete record (the buffered reader may have read further)
        while True:
            try:
                rec = next(records)
            except StopIteration:
                return
            except Exception as exc:  # noqa: BLE001 - the mcap library's errors: EOF, CRC, length, bad opcode...
                if f.tell() >= self.size or isinstance(exc, RecordLengthLimitExceeded):  # the file ends inside it
                    raise _Truncated(last) from None
                raise _Corrupt(last, _mcap_problem(exc)) from None
            last = buffered.tell()
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                if registering and rec.id not in scan.connections:
                    schema = schemas.get(rec.schema_id)
                    msgtype = schema.name if schema is not None else "?"
                    if schema is not None and schema.encoding == "ros2msg":
                        self._register(schema.data.decode("utf-8", "replace"), msgtype)
                    scan.connections[rec.id] = SalvagedConnection(rec.id, rec.topic, msgtype)
            elif isinstance(rec, Message):
                if rec.channel_id in self._known(scan, registering):
                    yield last, rec.channel_id, int(rec.log_time), bytes(rec.data)

    def _known(self, scan: _Scan, registering: bool) -> dict[int, SalvagedConnection]:
        return scan.connections if registering else self._scan.connections

    def _register(self, msgdef: str, msgtype: str) -> None:
        try:
            self.typestore.register(get_types_from_msg(msgdef, msgtype))
        except Exception:  # noqa: BLE001 - a schema that differs from the built-in type: keep the built-in one
            pass

    def _bag_records(self, f: IO[bytes], scan: _Scan, registering: bool) -> Iterator[tuple[int, int, int, bytes]]:
        f.seek(len(ROSBAG_MAGIC))
        while True:
            start = f.tell()
            if start >= self.size:
                return  # the end of a whole file (an index-less bag ends after its last chunk)
            fields, data = _bag_record(f, self.size, start)
            op = fields.get("op", b"\0")[:1]
            if op == b"\x05":  # chunk
                comp = fields.get("compression", b"none").decode("ascii", "replace")
                try:
                    if comp == "none":
                        body = data
                    elif comp == "bz2":
                        body = bz2.decompress(data)
                    elif comp == "lz4":
                        body = lz4.frame.decompress(data)
                    else:
                        raise _Corrupt(start, f"unknown chunk compression {comp!r}")
                except (OSError, ValueError, RuntimeError, EOFError):
                    raise _Corrupt(start, f"a {comp} chunk does not decompress") from None
                inner = io.BytesIO(body)
                msgs: list[tuple[int, int, int, bytes]] = []
                while inner.tell() < len(body):
                    try:
                        ifields, idata = _bag_record(inner, len(body), inner.tell())
                    except (_Truncated, _Corrupt):
                        raise _Corrupt(start, "a record inside the chunk is damaged") from None
                    iop = ifields.get("op", b"\0")[:1]
                    if iop == b"\x07":
                        self._bag_connection(ifields, idata, scan, registering, start)
                    elif iop == b"\x02":
                        msgs.append(self._bag_message(ifields, idata, scan, registering, start))
                end = f.tell()
                for _, cid, t, raw in msgs:
                    yield end, cid, t, raw
            elif op == b"\x07":
                self._bag_connection(fields, data, scan, registering, start)
            elif op == b"\x02":
                yield (f.tell(), *self._bag_message(fields, data, scan, registering, start)[1:])
            elif op not in (b"\x03", b"\x04", b"\x06"):
                raise _Corrupt(start, f"unknown record op {op.hex()}")

    def _sqlite_records(self, f: IO[bytes], scan: _Scan,
                        registering: bool) -> Iterator[tuple[int | None, int, int, bytes]]:
        """The ``messages`` rows of a ROS 2 sqlite3 bag, in table order, up to the first unreadable page.

        ``f`` (the open file) is only used to read the database header when the damage is located.
        """
        try:
            con = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True)
        except sqlite3.Error as exc:
            raise self._sqlite_damage(f, exc) from None
        try:
            # A truncated copy is shorter than its header says; SQLite refuses such a file unless told
            # to trust the file size (a flag of this read-only connection: nothing is written).
            con.execute("PRAGMA writable_schema=ON")
            if registering:
                self._sqlite_definitions(con)
                for tid, name, msgtype in con.execute("SELECT id, name, type FROM topics ORDER BY id"):
                    scan.connections[int(tid)] = SalvagedConnection(int(tid), str(name), str(msgtype))
            known = self._known(scan, registering)
            for tid, log_ns, data in con.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id"):
                if tid not in known:
                    raise _Corrupt(None, f"a message of topic id {tid}, which the topics table does not define")
                yield None, int(tid), int(log_ns), bytes(data)
        except sqlite3.Error as exc:
            raise self._sqlite_damage(f, exc) from None
        finally:
            con.close()
        end = _sqlite_missing_page(f, self.size)
        if end is not None:  # every row was read, yet pages are missing (of the index or free pages)
            raise _Truncated(*end)

    def _sqlite_definitions(self, con: sqlite3.Connection) -> None:
        """Register the ``ros2msg`` definitions of the ``message_definitions`` table (rosbag2 >= Iron)."""
        try:
            rows = con.execute("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")
            for msgtype, encoding, text in rows:
                if encoding == "ros2msg" and text:
                    self._register(str(text), str(msgtype))
        except sqlite3.Error:  # no such table (an older bag) or a damaged one: the built-in types
            pass

    def _sqlite_damage(self, f: IO[bytes], exc: sqlite3.Error) -> Exception:
        """What a SQLite error means: the file ends before its last page, or a page is damaged."""
        end = _sqlite_missing_page(f, self.size)
        if end is not None:
            return _Truncated(*end)
        why = str(exc)
        if why.startswith("no such table"):
            return _Corrupt(None, f"not a ROS 2 bag database ({why})")
        return _Corrupt(None, f"a database page cannot be read ({why})")

    def _bag_connection(self, fields: dict[str, bytes], data: bytes, scan: _Scan, registering: bool, at: int) -> None:
        try:
            cid = struct.unpack("<I", fields["conn"])[0]
            topic = fields["topic"].decode("utf-8")
            conn_fields = _bag_fields(data, at)
            msgtype = _normalize(conn_fields["type"].decode("utf-8"))
            msgdef = conn_fields.get("message_definition", b"").decode("utf-8")
        except (KeyError, struct.error, UnicodeDecodeError):
            raise _Corrupt(at, "bad connection record") from None
        if registering and cid not in scan.connections:
            self._register(msgdef, msgtype)
            scan.connections[cid] = SalvagedConnection(cid, topic, msgtype)

    def _bag_message(self, fields: dict[str, bytes], data: bytes, scan: _Scan, registering: bool,
                     at: int) -> tuple[int, int, int, bytes]:
        try:
            cid = struct.unpack("<I", fields["conn"])[0]
            sec, nsec = struct.unpack("<II", fields["time"])
        except (KeyError, struct.error):
            raise _Corrupt(at, "bad message record") from None
        if cid not in self._known(scan, registering):
            raise _Corrupt(at, f"a message of connection {cid}, which no record defines")
        return at, cid, sec * 1_000_000_000 + nsec, data


def _mcap_problem(exc: BaseException) -> str:
    """What an mcap library error means, in uamtool's words."""
    if isinstance(exc, CRCValidationError):
        return "a chunk fails its CRC check"
    if isinstance(exc, RecordLengthLimitExceeded):
        return "a record length runs past the end of the file"
    if isinstance(exc, (EndOfFile, EOFError)):
        return "a record runs past its end"
    if isinstance(exc, UnsupportedCompressionError):
        return "a chunk has an unknown compression"
    return "an unreadable record"


def _sqlite_missing_page(f: IO[bytes], size: int) -> tuple[int, str] | None:
    """``(byte, detail)`` of the first page a SQLite file lacks (its header gives page size and count), or None."""
    f.seek(0)
    header = f.read(100)
    if len(header) < 100:
        return 0, "the file ends inside the database header"
    (page_size,) = struct.unpack_from(">H", header, 16)
    page_size = 65536 if page_size == 1 else page_size
    (pages,) = struct.unpack_from(">I", header, 28)
    changes, valid_for = struct.unpack_from(">I", header, 24)[0], struct.unpack_from(">I", header, 92)[0]
    if page_size < 512 or changes != valid_for or size >= pages * page_size:
        return None  # the page count in the header is not trusted, or every page is there
    whole = size // page_size
    return whole * page_size, f"the database ends before page {whole + 1:,} of {pages:,}"


def _read(f: IO[bytes], n: int, size: int, at: int) -> bytes:
    if n < 0 or f.tell() + n > size:
        raise _Truncated(at)
    data = f.read(n)
    if len(data) != n:
        raise _Truncated(at)
    return data


def _bag_fields(buf: bytes, at: int) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    i = 0
    while i < len(buf):
        if i + 4 > len(buf):
            raise _Corrupt(at, "bad record header")
        (n,) = struct.unpack_from("<I", buf, i)
        i += 4
        item = buf[i:i + n]
        if len(item) != n or b"=" not in item:
            raise _Corrupt(at, "bad record header")
        k, v = item.split(b"=", 1)
        out[k.decode("ascii", "replace")] = v
        i += n
    return out


def _bag_record(f: IO[bytes], size: int, at: int) -> tuple[dict[str, bytes], bytes]:
    (hlen,) = struct.unpack("<I", _read(f, 4, size, at))
    header = _read(f, hlen, size, at)
    (dlen,) = struct.unpack("<I", _read(f, 4, size, at))
    data = _read(f, dlen, size, at)
    return _bag_fields(header, at), data
