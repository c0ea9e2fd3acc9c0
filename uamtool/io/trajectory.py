"""Reading and writing trajectory files: TUM, KITTI, EuRoC CSV, and poses from ROS bags / MCAP.

Formats (as evo reads them):

* TUM: ``t x y z qx qy qz qw`` per line, blank lines and ``#`` comments skipped (quaternion x,y,z,w;
  converted to the core's w,x,y,z here).
* KITTI: 12 numbers per line, the first three rows of ``T`` row-major; no stamps.
* EuRoC ``state_groundtruth_estimate0/data.csv``: ``t_ns, px, py, pz, qw, qx, qy, qz, ...``.
* bag: ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``, ``TransformStamped``,
  ``tf2_msgs/TFMessage`` (one child frame) and ``nav_msgs/Odometry`` on one topic, read with
  rosbags ``AnyReader`` through the log reader of :mod:`uamtool.io.logs` (ROS 1 ``.bag``, ROS 2
  folders, bare ``.mcap``/``.db3``); header stamps or log times.

Every parse error names the file and line and what was expected.

Stamps must increase (evo's trajectory check): a stamp before the previous one (swapped lines)
or a duplicated line (same stamp, same pose) is a :class:`~uamtool.metrics.trajectory.TrajectoryError`
naming the file and the first offending line (or message), never a silently wrong statistic.
``sort=True`` (``uamtool metrics --sort``) sorts by stamp and drops exact duplicates with a
warning. Two different poses at one stamp are kept in file order with a warning, as evo keeps
them (its EuRoC V1_02 example has one); receive times of a bag (``time_source="log"``) tie in a
burst of messages and are kept so without a warning.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from uamtool.errors import InputError, LogError
from uamtool.io.files import atomic_write
from uamtool.io.logs import messages as M
from uamtool.io.logs.reader import open_reader
from uamtool.metrics.trajectory import Trajectory, TrajectoryError

__all__ = ["FORMATS", "TUM_HEADER", "read_bag", "read_euroc", "read_kitti", "read_trajectory", "read_tum", "tum_line",
           "write_tum"]

FORMATS = ("tum", "kitti", "euroc", "bag")

log = logging.getLogger(__name__)

#: The comment line that starts every TUM file uamtool writes.
TUM_HEADER = "# t x y z qx qy qz qw\n"


def tum_line(t: float, p: ArrayLike, q_wxyz: ArrayLike) -> str:
    """One TUM line ``t x y z qx qy qz qw`` (ROS quaternion order, 9 decimals, newline-terminated)."""
    x, y, z = (float(v) for v in np.asarray(p, dtype=float).reshape(3))
    w, qx, qy, qz = (float(v) for v in np.asarray(q_wxyz, dtype=float).reshape(4))
    return f"{float(t):.9f} {x:.9f} {y:.9f} {z:.9f} {qx:.9f} {qy:.9f} {qz:.9f} {w:.9f}\n"


def _lines(path: Path) -> list[str]:
    if not path.exists():
        raise InputError(f"{path}: no such trajectory file")
    if path.is_dir():
        raise InputError(f"{path}: is a folder, expected a trajectory file (use --format bag for ROS 2 bag folders)")
    try:
        return path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None


def _ordered(m: np.ndarray, where: list[str], sort: bool, source: str, allow_ties: bool = False) -> np.ndarray:
    """Rows ``m`` (stamp first) checked for stamps going back and duplicated poses, or sorted (``sort``).

    ``where[i]`` names row i (``"traj.tum:12"``, ``"log.bag: /pose message 7 (log time 1.2 s)"``).
    A stamp before the previous one, or a repeated row (same stamp, same pose), is refused. Two
    different poses at one stamp are kept in their order, as evo's trajectory check does (its own
    EuRoC V1_02 example has one), with a warning; ``allow_ties`` (receive times of a burst of
    messages) keeps them without one.

    Raises:
        TrajectoryError: without ``sort``, a stamp going back or a duplicated row (naming the first).
    """
    t = m[:, 0]
    dt = np.diff(t)
    back = np.nonzero(dt < 0)[0]
    ties = np.nonzero(dt == 0)[0]
    dup = [k for k in ties if np.array_equal(m[k], m[k + 1])]
    offenders = sorted([int(k) for k in back] + dup)
    if offenders and not sort:
        i = offenders[0] + 1
        what = "repeats the previous line (a duplicated pose)" if i - 1 in dup else \
            f"goes back from the previous stamp {t[i - 1]:.9f}"
        raise TrajectoryError(f"{where[i]}: stamp {t[i]:.9f} {what} ({where[i - 1]}); stamps must increase "
                              "(pass --sort to sort them and drop exact duplicates)")
    if offenders:
        order = np.argsort(t, kind="stable")
        ms = m[order]
        keep = np.ones(len(ms), dtype=bool)
        same = np.nonzero(np.diff(ms[:, 0]) == 0)[0]
        exact = [k + 1 for k in same if np.array_equal(ms[k], ms[k + 1])]
        keep[exact] = False
        n_moved = int(np.count_nonzero(order != np.arange(len(order))))
        log.warning("%s: --sort: stamps did not increase (first at %s); sorted %d pose(s) into place and dropped %d "
                    "exact duplicate(s)", source, where[offenders[0] + 1], n_moved, len(exact))
        m = ms[keep]
        where = [where[k] for k in order[keep]]
    ties = np.nonzero(np.diff(m[:, 0]) == 0)[0]
    if ties.size and not allow_ties:
        log.warning("%s: %d stamp(s) carry two different poses (first at %s); kept in file order, as evo does",
                    source, ties.size, where[int(ties[0]) + 1])
    return m


def _parse_rows(path: Path, ncols: int, what: str, delim: str | None = None, min_cols: int | None = None,
                lines: list[int] | None = None) -> np.ndarray:
    rows: list[list[float]] = []
    for lineno, line in enumerate(_lines(path), start=1):
        s = line.strip()
        if not s or s.startswith("#") or s.startswith("%"):
            continue
        parts = s.split(delim) if delim else s.split()
        parts = [p.strip() for p in parts if p.strip() != ""] if delim else parts
        n_ok = (len(parts) == ncols) if min_cols is None else (len(parts) >= min_cols)
        if not n_ok:
            want = f"{ncols}" if min_cols is None else f"at least {min_cols}"
            raise TrajectoryError(f"{path}:{lineno}: expected {want} numbers ({what}), found {len(parts)}: {s[:80]!r}")
        try:
            vals = [float(p) for p in parts[: (ncols if min_cols is None else min_cols)]]
        except ValueError:
            bad = next(p for p in parts if not _is_float(p))
            raise TrajectoryError(f"{path}:{lineno}: {bad!r} is not a number ({what})") from None
        if not all(np.isfinite(vals)):
            raise TrajectoryError(f"{path}:{lineno}: NaN or infinite value ({what})")
        rows.append(vals)
        if lines is not None:
            lines.append(lineno)
    if not rows:
        raise TrajectoryError(f"{path}: no poses found (expected lines of {what})")
    return np.asarray(rows, dtype=float)


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def read_tum(path: str | Path, sort: bool = False) -> Trajectory:
    """A TUM trajectory ``t x y z qx qy qz qw`` (stamps strictly increasing, or ``sort``; see the module docstring)."""
    path = Path(path)
    lines: list[int] = []
    m = _parse_rows(path, 8, "t x y z qx qy qz qw", lines=lines)
    m = _ordered(m, [f"{path}:{n}" for n in lines], sort, str(path))
    return Trajectory(m[:, 0], m[:, 1:4], np.roll(m[:, 4:8], 1, axis=1), name=path.name)


def read_kitti(path: str | Path) -> Trajectory:
    """A KITTI pose file (12 numbers a line); stamps are the pose indices (``has_stamps=False``)."""
    path = Path(path)
    m = _parse_rows(path, 12, "r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz")
    T = np.zeros((len(m), 4, 4))
    T[:, :3, :4] = m.reshape(-1, 3, 4)
    T[:, 3, 3] = 1.0
    return Trajectory.from_matrices(np.arange(len(m), dtype=float), T, name=path.name, has_stamps=False)


def read_euroc(path: str | Path, sort: bool = False) -> Trajectory:
    """EuRoC ``state_groundtruth_estimate0/data.csv`` (stamps in ns → s, quaternion w,x,y,z; strictly increasing,
    or ``sort``)."""
    path = Path(path)
    lines: list[int] = []
    m = _parse_rows(path, 8, "t_ns, px, py, pz, qw, qx, qy, qz, ...", delim=",", min_cols=8, lines=lines)
    m = _ordered(m, [f"{path}:{n}" for n in lines], sort, str(path))
    return Trajectory(m[:, 0] / 1e9, m[:, 1:4], m[:, 4:8], name=path.name)


def read_trajectory(path: str | Path, fmt: str = "tum", topic: str | None = None,
                    time_source: str = "header", sort: bool = False) -> Trajectory:
    """Read a trajectory in one of :data:`FORMATS` (``sort``: see the module docstring)."""
    if fmt == "tum":
        return read_tum(path, sort=sort)
    if fmt == "kitti":
        return read_kitti(path)
    if fmt == "euroc":
        return read_euroc(path, sort=sort)
    if fmt == "bag":
        if not topic:
            raise InputError("--format bag needs --topic (the PoseStamped/TransformStamped/TF/Odometry topic)")
        return read_bag(path, topic, time_source=time_source, sort=sort)
    raise InputError(f"unknown trajectory format {fmt!r}; choose one of {', '.join(FORMATS)}")


def write_tum(path: str | Path, traj: Trajectory) -> None:
    """Write ``traj`` as a TUM file, atomically."""
    with atomic_write(path, encoding="utf-8") as f:
        f.write(TUM_HEADER)
        for t, p, q in zip(traj.stamps, traj.positions, traj.quats_wxyz):
            f.write(tum_line(t, p, q))


def read_bag(path: str | Path, topic: str, child_frame: str | None = None, time_source: str = "header",
             sort: bool = False) -> Trajectory:
    """Poses on ``topic`` of a ROS 1 bag, ROS 2 bag folder or MCAP file.

    Opening and decoding are those of replay (``uamtool.io.logs.reader.open_reader``,
    ``uamtool.io.logs.messages.poses_from_msg``), so both read logs the same way.

    Args:
        topic: a PoseStamped, PoseWithCovarianceStamped, TransformStamped, TFMessage or Odometry
            topic; ``/tf:base_link`` picks the child frame of a TF topic.
        child_frame: the TF child frame (needed when the topic carries several).
        time_source: ``"header"`` (header stamps, the default) or ``"log"`` (receive times).
        sort: sort the poses by stamp and drop exact duplicates (else stamps not strictly increasing
            are refused, naming the first offending message).

    Raises:
        LogError: no such topic, a topic without poses, a damaged log (metrics need the whole
            trajectory: ``uamtool info`` says where it is damaged).
    """
    path = Path(path)
    if time_source not in ("header", "log"):
        raise InputError(f"unknown time source {time_source!r}; use 'header' or 'log'")
    if ":" in topic and child_frame is None:
        topic, child_frame = topic.split(":", 1)
    child_frame = child_frame.lstrip("/") if child_frame else None
    pose_types = set(M.POSE_TYPES) | set(M.TF_TYPES)
    rows: list[list[float]] = []
    where: list[str] = []
    children: set[str] = set()
    reader = open_reader(path)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            have = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})) or "none"
            raise LogError(f"{path}: no topic {topic!r}; topics: {have}")
        msgtype = conns[0].msgtype
        if msgtype not in pose_types:
            raise LogError(f"{path}: topic {topic} has type {msgtype}, which carries no pose "
                           f"(supported: {', '.join(sorted(pose_types))})")
        for n_msg, (conn, log_ns, raw) in enumerate(reader.messages(connections=conns), start=1):
            try:
                samples = M.poses_from_msg(reader.deserialize(raw, conn.msgtype), conn.msgtype, log_ns)
            except Exception:  # noqa: BLE001 - a damaged message: say where
                raise LogError(f"{path}: {topic} at log time {log_ns / 1e9:.6f} s: a {conn.msgtype} message does "
                               "not decode") from None
            for smp in samples:
                if smp.child:
                    children.add(smp.child)
                if msgtype in M.TF_TYPES and child_frame is not None and smp.child != child_frame:
                    continue
                t_ns = smp.stamp_ns if time_source == "header" and smp.stamp_ns else smp.log_ns
                rows.append([t_ns / 1e9, *smp.position, *smp.q_wxyz])
                where.append(f"{path}: {topic} message {n_msg} (log time {log_ns / 1e9:.6f} s)")
        damage = reader.damage
    finally:
        reader.close()
    if damage is not None:
        raise LogError(f"cannot read the whole trajectory: {damage.text()}")
    if msgtype in M.TF_TYPES and child_frame is None and len(children) > 1:
        raise LogError(f"{path}: topic {topic} carries transforms of several frames ({', '.join(sorted(children))}); "
                       f"pick one with --topic {topic}:FRAME")
    if not rows:
        raise LogError(f"{path}: no poses on {topic}" + (f" for child frame {child_frame}" if child_frame else ""))
    # receive times (time_source "log") tie in a burst of messages
    m = _ordered(np.asarray(rows, dtype=float), where, sort, f"{path}: {topic}", allow_ties=time_source == "log")
    return Trajectory(m[:, 0], m[:, 1:4], m[:, 4:8], name=f"{path.name}:{topic}")
