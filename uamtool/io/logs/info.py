"""What is in a log: per-topic type, count, time span, rates, gaps, and the problems found.

One streaming pass with ``AnyReader``; header stamps are read straight from the serialised bytes
for types whose first field is ``std_msgs/Header`` (no deserialisation), TF messages are
deserialised to list their parent→child pairs. Memory is two int64 per message of a topic
(log time, stamp).

Problems reported (:attr:`LogInfo.problems`):

* ``non-monotonic``: header stamps going backwards on a topic;
* ``duplicate``: consecutive equal header stamps on a topic;
* ``gap``: log-time intervals longer than ``gap_factor`` × the topic's mean interval (the mean,
  not the median, so that topics with several publishers, e.g. ``/tf``, are not flagged);
* ``skew``: median |log time − header stamp| larger than ``max_skew`` seconds.
"""

from __future__ import annotations

import math
import struct
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uamtool.errors import LogError
from uamtool.io.logs import messages as M
from uamtool.io.logs.reader import Damage, open_reader
from uamtool.io.logs.topicmap import Proposal, propose_topic_map

__all__ = ["LogInfo", "TopicStats", "log_info"]


@dataclass
class TopicStats:
    """Statistics of one topic (times in s; rates in Hz from log-time intervals)."""

    topic: str
    msgtype: str
    count: int
    start: float | None = None
    end: float | None = None
    rate_min: float | None = None
    rate_mean: float | None = None
    rate_max: float | None = None
    median_period: float | None = None
    gaps: list[tuple[float, float]] = field(default_factory=list)  # (log time s, length s), first 10
    n_gaps: int = 0
    has_header: bool = False
    latency_median: float | None = None  # log − header, s
    latency_min: float | None = None
    latency_max: float | None = None
    non_monotonic: int = 0
    first_backwards: float | None = None  # header stamp (s) of the first backwards step
    duplicates: int = 0
    tf_pairs: dict[str, int] = field(default_factory=dict)  # "parent->child" → count

    @property
    def span(self) -> float:
        return 0.0 if self.start is None or self.end is None else self.end - self.start

    def as_dict(self) -> dict[str, Any]:
        d = {k: getattr(self, k) for k in ("topic", "msgtype", "count", "start", "end", "rate_min", "rate_mean",
                                             "rate_max", "median_period", "n_gaps", "has_header", "latency_median",
                                             "latency_min", "latency_max", "non_monotonic", "duplicates")}
        d["span"] = self.span
        d["gaps"] = [{"at": a, "length": b} for a, b in self.gaps]
        if self.tf_pairs:
            d["tf_pairs"] = dict(self.tf_pairs)
        return d


@dataclass
class LogInfo:
    """The result of :func:`log_info`."""

    path: str
    storage: str
    message_count: int
    start: float | None
    end: float | None
    topics: list[TopicStats]
    problems: list[str]
    proposal: Proposal
    damage: Damage | None = None  # where a damaged log stopped being readable

    def as_dict(self) -> dict[str, Any]:
        return {"path": self.path, "storage": self.storage, "message_count": self.message_count,
                "start": self.start, "end": self.end,
                "duration": None if self.start is None or self.end is None else self.end - self.start,
                "topics": [t.as_dict() for t in self.topics], "problems": list(self.problems),
                "proposed_topic_map": self.proposal.to_toml() if self.proposal.topic_map else None,
                "proposal_ambiguous": list(self.proposal.ambiguous),
                "damage": None if self.damage is None else {
                    "text": self.damage.text(), "kind": self.damage.kind, "byte": self.damage.byte,
                    "log_time": None if self.damage.log_ns is None else self.damage.log_ns / 1e9,
                    "messages_readable": self.damage.messages, "topic": self.damage.topic}}

    def text(self) -> str:
        dur = 0.0 if self.start is None or self.end is None else self.end - self.start
        lines = [f"{self.path}: {self.storage}, {self.message_count} messages, {len(self.topics)} topics, "
                 f"{dur:.3f} s" + (f" (log time {self.start:.3f} .. {self.end:.3f} s)" if self.start is not None else "")]
        w = max([len(t.topic) for t in self.topics] + [5])
        wt = max([len(t.msgtype) for t in self.topics] + [4])
        if self.damage is not None:
            lines.append(self.damage.text())
        lines.append(f"{'topic':<{w}}  {'type':<{wt}}  {'count':>7}  {'span s':>8}  {'rate Hz min/mean/max':>22}  gaps"
                     "  log-header s")

        def f(x: float | None) -> str:
            return "-" if x is None or not math.isfinite(x) else f"{x:.1f}"

        for t in self.topics:
            rate = f"{f(t.rate_min)}/{f(t.rate_mean)}/{f(t.rate_max)}"
            lat = "-" if t.latency_median is None else f"{t.latency_median:.6f}"
            lines.append(f"{t.topic:<{w}}  {t.msgtype:<{wt}}  {t.count:>7}  {t.span:>8.3f}  {rate:>22}  {t.n_gaps:>4}"
                         f"  {lat:>12}")
            if t.tf_pairs:
                pairs = ", ".join(f"{k} ×{v}" for k, v in list(t.tf_pairs.items())[:12])
                more = f" (+{len(t.tf_pairs) - 12} more)" if len(t.tf_pairs) > 12 else ""
                lines.append(f"{'':<{w}}    frames: {pairs}{more}")
        if self.problems:
            lines.append(f"problems ({len(self.problems)}):")
            lines += [f"  - {p}" for p in self.problems]
        else:
            lines.append("problems: none")
        lines.append("proposed topic map:")
        lines += ["  " + ln for ln in self.proposal.to_toml().rstrip("\n").split("\n")]
        return "\n".join(lines)


def _storage(path: Path) -> str:
    if path.is_dir():
        meta = path / "metadata.yaml"
        kind = "?"
        if meta.is_file():
            text = meta.read_text(encoding="utf-8", errors="replace")
            kind = "mcap" if "storage_identifier: mcap" in text else "sqlite3" if "sqlite3" in text else "?"
        return f"ROS 2 bag folder ({kind})"
    return {".bag": "ROS 1 bag", ".mcap": "MCAP (ROS 2)", ".db3": "ROS 2 sqlite3"}.get(path.suffix, path.suffix)


def _header_first(typestore: Any, msgtype: str) -> bool:
    try:
        fields = typestore.fielddefs[msgtype][1]
    except KeyError:
        return False
    return bool(fields) and fields[0][0] == "header" and fields[0][1][1] == "std_msgs/msg/Header"


def count_so_far(logs: dict[str, array[int]]) -> int:
    """Messages counted so far over every topic."""
    return sum(len(a) for a in logs.values())


def log_info(path: str | Path, *, gap_factor: float = 3.0, max_skew: float = 1.0) -> LogInfo:
    """Read a log once and summarise it (see the module docstring).

    A damaged log (truncated, a corrupt chunk) is read up to the damage: :attr:`LogInfo.damage`
    says where, and it is the first of :attr:`LogInfo.problems` (so ``uamtool info`` exits 3).

    Raises:
        LogError: the log cannot be read at all (missing, not a log, damaged before its first message).
    """
    p = Path(path)
    reader = open_reader(p)
    try:
        is2 = reader.is2
        conns = list(reader.connections)
        topic_types: dict[str, str] = {}
        for c in conns:
            topic_types.setdefault(c.topic, c.msgtype)
        header = {c.topic: _header_first(reader.typestore, c.msgtype) for c in conns}
        logs: dict[str, array[int]] = {t: array("q") for t in topic_types}
        stamps: dict[str, array[int]] = {t: array("q") for t in topic_types if header[t]}
        tf: dict[str, dict[str, int]] = {t: {} for t, ty in topic_types.items() if ty in M.TF_TYPES}
        off, fmt = (4, "<iI") if is2 else (4, "<II")
        for conn, t, raw in reader.messages():  # ends at the first damage (reader.damage)
            topic = conn.topic
            logs[topic].append(t)
            if header[topic]:
                try:
                    sec, nsec = struct.unpack_from(fmt, raw, off)
                except struct.error:
                    logs[topic].pop()
                    reader.mark_damaged("corrupt", t, count_so_far(logs), topic=topic,
                                        detail="a message too short for its header")
                    break
                stamps[topic].append(sec * 1_000_000_000 + nsec)
            elif topic in tf:
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception:  # noqa: BLE001 - rosbags raises several types for a damaged message
                    logs[topic].pop()
                    reader.mark_damaged("corrupt", t, count_so_far(logs), topic=topic,
                                        detail=f"a {conn.msgtype} message does not decode")
                    break
                d = tf[topic]
                for tr in msg.transforms:
                    k = f"{str(tr.header.frame_id).lstrip('/')}->{str(tr.child_frame_id).lstrip('/')}"
                    d[k] = d.get(k, 0) + 1
        count = count_so_far(logs)
        damage = reader.damage
    finally:
        reader.close()
    if count == 0:
        if damage is not None:
            raise LogError(f"{p}: cannot read log: {damage.what()}")
        raise LogError(f"{p}: the log is empty (no messages)")
    problems: list[str] = [f"damaged: {damage.text()}"] if damage is not None else []
    stats: list[TopicStats] = []
    for topic, ty in sorted(topic_types.items()):
        lt = np.frombuffer(logs[topic], dtype=np.int64) if len(logs[topic]) else np.zeros(0, np.int64)
        s = TopicStats(topic, ty, int(lt.size))
        if lt.size:
            s.start, s.end = lt[0] / 1e9, lt[-1] / 1e9
        if lt.size >= 2:
            dt = np.diff(lt) / 1e9
            pos = dt[dt > 0]
            med = float(np.median(dt))
            s.median_period = med
            if s.span > 0:
                s.rate_mean = (lt.size - 1) / s.span
            if pos.size:
                s.rate_max = float(1.0 / pos.min())
                s.rate_min = float(1.0 / dt.max())
            period = s.span / (lt.size - 1)
            if period > 0 and lt.size >= 3:
                big = np.nonzero(dt > gap_factor * period)[0]
                s.n_gaps = int(big.size)
                s.gaps = [(float(lt[i] / 1e9), float(dt[i])) for i in big[:10]]
                if big.size:
                    problems.append(f"gap: {topic}: {big.size} interval(s) longer than {gap_factor:g} x the mean "
                                    f"period {period * 1e3:.1f} ms (longest {dt[big].max():.3f} s at log time "
                                    f"{lt[big[np.argmax(dt[big])]] / 1e9:.3f} s)")
        if topic in stamps and len(stamps[topic]):
            s.has_header = True
            st = np.frombuffer(stamps[topic], dtype=np.int64)
            lat = (lt - st) / 1e9
            s.latency_median, s.latency_min, s.latency_max = float(np.median(lat)), float(lat.min()), float(lat.max())
            dst = np.diff(st)
            back = np.nonzero(dst < 0)[0]
            s.non_monotonic = int(back.size)
            s.duplicates = int(np.count_nonzero(dst == 0))
            if back.size:
                s.first_backwards = float(st[back[0] + 1] / 1e9)
                problems.append(f"non-monotonic: {topic}: header stamps go backwards {back.size} time(s), first at "
                                f"{s.first_backwards:.6f} s (log time {lt[back[0] + 1] / 1e9:.6f} s)")
            if s.duplicates:
                i = int(np.nonzero(dst == 0)[0][0])
                problems.append(f"duplicate: {topic}: {s.duplicates} message(s) repeat the previous header stamp, "
                                f"first at {st[i] / 1e9:.6f} s")
            if abs(s.latency_median) > max_skew:
                problems.append(f"skew: {topic}: log time - header stamp is {s.latency_median:.3f} s (median), more "
                                f"than {max_skew:g} s: the clocks differ; choose --time-source")
        if topic in tf:
            s.tf_pairs = tf[topic]
        stats.append(s)
    all_log = [t for t in stats if t.start is not None]
    proposal = propose_topic_map(topic_types, tf_pairs={t: [tuple(k.split("->", 1)) for k in d] for t, d in tf.items()})
    return LogInfo(path=str(p), storage=_storage(p), message_count=count,
                   start=min(t.start for t in all_log) if all_log else None,  # type: ignore[type-var]
                   end=max(t.end for t in all_log) if all_log else None,  # type: ignore[type-var]
                   topics=stats, problems=problems, proposal=proposal, damage=damage)
