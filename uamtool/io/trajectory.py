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
"""

from __future__ import annotations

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


def _parse_rows(path: Path, ncols: int, what: str, delim: str | None = None, min_cols: int | None = None) -> np.ndarray:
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
    if not rows:
        raise TrajectoryError(f"{path}: no poses found (expected lines of {what})")
    return np.asarray(rows, dtype=float)


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def read_tum(path: str | Path) -> Trajectory:
    """A TUM trajectory ``t x y z qx qy qz qw``."""
    path = Path(path)
    m = _parse_rows(path, 8, "t x y z qx qy qz qw")
    return Trajectory(m[:, 0], m[:, 1:4], np.roll(m[:, 4:8], 1, axis=1), name=path.name)


def read_kitti(path: str | Path) -> Trajectory:
    """A KITTI pose file (12 numbers a line); stamps are the pose indices (``has_stamps=False``)."""
    path = Path(path)
    m = _parse_rows(path, 12, "r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz")
    T = np.zeros((len(m), 4, 4))
    T[:, :3, :4] = m.reshape(-1, 3, 4)
    T[:, 3, 3] = 1.0
    return Trajectory.from_matrices(np.arange(len(m), dtype=float), T, name=path.name, has_stamps=False)


def read_euroc(path: str | Path) -> Trajectory:
    """EuRoC ``state_groundtruth_estimate0/data.csv`` (stamps in ns → s, quaternion w,x,y,z)."""
    path = Path(path)
    m = _parse_rows(path, 8, "t_ns, px, py, pz, qw, qx, qy, qz, ...", delim=",", min_cols=8)
    return Trajectory(m[:, 0] / 1e9, m[:, 1:4], m[:, 4:8], name=path.name)


def read_trajectory(path: str | Path, fmt: str = "tum", topic: str | None = None,
                    time_source: str = "header") -> Trajectory:
    """Read a trajectory in one of :data:`FORMATS`."""
    if fmt == "tum":
        return read_tum(path)
    if fmt == "kitti":
        return read_kitti(path)
    if fmt == "euroc":
        return read_euroc(path)
    if fmt == "bag":
        if not topic:
            raise InputError("--format bag needs --topic (the PoseStamped/TransformStamped/TF/Odometry topic)")
        return read_bag(path, topic, time_source=time_source)
    raise InputError(f"unknown trajectory format {fmt!r}; choose one of {', '.join(FORMATS)}")


def write_tum(path: str | Path, traj: Trajectory) -> None:
    """Write ``traj`` as a TUM file, atomically."""
    with atomic_write(path, encoding="utf-8") as f:
        f.write(TUM_HEADER)
        for t, p, q in zip(traj.stamps, traj.positions, traj.quats_wxyz):
            f.write(tum_line(t, p, q))


def read_bag(path: str | Path, topic: str, child_frame: str | None = None, time_source: str = "header") -> Trajectory:
    """Poses on ``topic`` of a ROS 1 bag, ROS 2 bag folder or MCAP file.

    Opening and decoding are those of replay (``uamtool.io.logs.reader.open_reader``,
    ``uamtool.io.logs.messages.poses_from_msg``), so both read logs the same way.

    Args:
        topic: a PoseStamped, PoseWithCovarianceStamped, TransformStamped, TFMessage or Odometry
            topic; ``/tf:base_link`` picks the child frame of a TF topic.
        child_frame: the TF child frame (needed when the topic carries several).
        time_source: ``"header"`` (header stamps, the default) or ``"log"`` (receive times).
    """
    path = Path(path)
    if time_source not in ("header", "log"):
        raise InputError(f"unknown time source {time_source!r}; use 'header' or 'log'")
    if ":" in topic and child_frame is None:
        topic, child_frame = topic.split(":", 1)
    child_frame = child_frame.lstrip("/") if child_frame else None
    pose_types = set(M.POSE_TYPES) | set(M.TF_TYPES)
    rows: list[list[float]] = []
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
        for conn, log_ns, raw in reader.messages(connections=conns):
            try:
                samples = M.poses_from_msg(reader.deserialize(raw, conn.msgtype), conn.msgtype, log_ns)
            except Exception as exc:  # a damaged message: say where
                raise LogError(f"{path}: {topic} at log time {log_ns / 1e9:.6f} s: cannot decode ({exc})") from None
            for smp in samples:
                if smp.child:
                    children.add(smp.child)
                if msgtype in M.TF_TYPES and child_frame is not None and smp.child != child_frame:
                    continue
                t_ns = smp.stamp_ns if time_source == "header" and smp.stamp_ns else smp.log_ns
                rows.append([t_ns / 1e9, *smp.position, *smp.q_wxyz])
    finally:
        reader.close()
    if msgtype in M.TF_TYPES and child_frame is None and len(children) > 1:
        raise LogError(f"{path}: topic {topic} carries transforms of several frames ({', '.join(sorted(children))}); "
                       f"pick one with --topic {topic}:FRAME")
    if not rows:
        raise LogError(f"{path}: no poses on {topic}" + (f" for child frame {child_frame}" if child_frame else ""))
    m = np.asarray(rows, dtype=float)
    m = m[np.argsort(m[:, 0], kind="stable")]
    return Trajectory(m[:, 0], m[:, 1:4], m[:, 4:8], name=f"{path.name}:{topic}")
