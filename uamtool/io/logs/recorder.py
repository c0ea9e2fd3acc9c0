"""Streaming MCAP recorder writing standard ROS 2 messages (``recording.mcap``).

Messages are serialised to CDR with the ``rosbags`` ROS 2 Humble typestore and written with the
``mcap`` library (profile ``ros2``, schema encoding ``ros2msg``, chunked, indexed, with
statistics), so the file opens with ``rosbags.highlevel.AnyReader``, ``mcap.reader`` (+
``mcap_ros2`` decoding), Foxglove and ``ros2 bag``. Memory stays constant: each chunk (1 MiB by
default) goes to disk when full. The file is written to ``.<name>.part`` next to the target and
renamed to the target only by :meth:`McapRecorder.close`; a recorder that is aborted (or left by
an exception in a ``with`` block) leaves no file that looks whole.

Example (the simulator)::

    from uamtool.io.logs import McapRecorder, topics

    with McapRecorder(run_dir / "recording.mcap") as rec:
        rec.camera_info(t_ns, K, D, width=640, height=480)
        rec.image(t_ns, gray)                           # mono8 on /uam/camera/image_raw
        rec.imu(t_ns, gyro_body, accel_body)            # /uam/imu
        rec.pose(t_ns, T_world_body)                    # /mocap/uam/pose
        rec.pose(t_ns, T_world_obj, topic=topics.groundtruth_object("target"))
        rec.joint_state(t_ns, q, dq)                    # /uam/joint_states (names: joint_names=)
        rec.command(t_ns, v_star)                       # /uam/cmd_vel + /uam/cmd
        rec.json(t_ns, {"stack": "4", "e_p_norm": 0.1}) # /uam/control/state

Time: every method takes ``t_ns`` (int nanoseconds), the **log time** (when the message became
available to the pipeline), and an optional ``stamp_ns`` for ``header.stamp`` (when it was
measured; defaults to ``t_ns``). A replay with ``time_source="log"`` and
``association="latest"`` then sees exactly what the simulator's pipeline saw.
"""

from __future__ import annotations

import contextlib
import json as _json
import os
import tempfile
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType, Writer
from numpy.typing import ArrayLike
from rosbags.typesys import Stores, get_typestore

from uamtool import __version__
from uamtool.geometry import matrix_to_quat
from uamtool.io.files import default_file_mode, jsonable
from uamtool.io.logs import cdr
from uamtool.io.logs import topics as T

__all__ = ["McapRecorder", "ros_typestore", "seconds_to_ns"]

_COV_NONE = np.zeros(9)
_COV_NONE[0] = -1.0  # ROS: "this field is not provided"
_COV_ZERO = np.zeros(9)
_Q_NONE = (0.0, 0.0, 0.0, 1.0)
_ZERO3 = np.zeros(3)
_EMPTY = np.zeros(0)

#: Chunk compressions accepted by :class:`McapRecorder`.
COMPRESSIONS = ("zstd", "lz4", "none")


def seconds_to_ns(t: float) -> int:
    """Seconds (float) to integer nanoseconds, rounded to the nearest ns."""
    return int(round(float(t) * 1e9))


_TYPESTORE: Any = None


def ros_typestore() -> Any:
    """The rosbags ROS 2 Humble typestore used for every message uamtool writes (cached)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
    return _TYPESTORE


def _ns(t_ns: Any, what: str = "t_ns") -> int:
    if isinstance(t_ns, (bool, float)) or not isinstance(t_ns, (int, np.integer)):
        raise TypeError(f"{what} must be an integer number of nanoseconds, got {t_ns!r} "
                        "(use uamtool.io.logs.seconds_to_ns)")
    t = int(t_ns)
    if t < 0:
        raise ValueError(f"{what} must be >= 0, got {t}")
    return t


class McapRecorder:
    """Write ROS 2 messages to an MCAP file, streaming, atomically renamed on :meth:`close`.

    Args:
        path: The target file (e.g. ``runs/x/recording.mcap``); its folder is created.
        compression: Chunk compression, ``"zstd"`` (default), ``"lz4"`` or ``"none"``.
        chunk_size: Bytes per chunk before it is compressed and written (1 MiB).
        metadata: Optional string key/values stored in an MCAP ``Metadata`` record named
            ``uamtool`` (e.g. scenario, seed).
        joint_names: The names :meth:`joint_state` writes when it is given none: the model's
            (:attr:`uamtool.model.UamModel.joint_names`, the URDF's names or ``joint1..N``); without
            them ``joint1..jointN``.

    Use as a context manager, or call :meth:`close` (success) or :meth:`abort` yourself.
    """

    def __init__(self, path: str | Path, *, compression: str = "zstd", chunk_size: int = 1 << 20,
                 metadata: Mapping[str, str] | None = None, joint_names: Sequence[str] | None = None) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
        self.joint_names = None if joint_names is None else tuple(str(n) for n in joint_names)
        if self.joint_names is not None and len(set(self.joint_names)) != len(self.joint_names):
            raise ValueError(f"joint names must be unique, got {list(self.joint_names)}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".part", dir=self.path.parent)
        self._tmp = Path(tmp)
        os.chmod(self._tmp, default_file_mode())
        self._file = os.fdopen(fd, "wb")
        ctype = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=ctype)
        self._writer.start(profile="ros2", library=f"uamtool-{__version__}")
        if metadata:
            self._writer.add_metadata("uamtool", {str(k): str(v) for k, v in metadata.items()})
        self._ts = ros_typestore()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._seq: Counter[str] = Counter()
        self._closed = False

    # -- context manager -------------------------------------------------------------------
    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return dict(self._seq)

    def close(self) -> Path:
        """Write the summary and footer, and rename the file to its target name. Returns it."""
        if self._closed:
            return self.path
        self._writer.finish()
        self._file.close()
        os.replace(self._tmp, self.path)
        self._closed = True
        return self.path

    def abort(self) -> None:
        """Stop without producing the target file (the partial file is removed)."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self._file.close()
        self._tmp.unlink(missing_ok=True)

    # -- low level ---------------------------------------------------------------------------
    def _channel(self, topic: str, msgtype: str) -> int:
        ch = self._channels.get(topic)
        if ch is not None:
            if ch[1] != msgtype:
                raise ValueError(f"topic {topic} already carries {ch[1]}, cannot write {msgtype}")
            return ch[0]
        sid = self._schemas.get(msgtype)
        if sid is None:
            msgdef = self._ts.generate_msgdef(msgtype, ros_version=2)[0]
            sid = self._writer.register_schema(name=msgtype, encoding="ros2msg", data=msgdef.encode())
            self._schemas[msgtype] = sid
        cid = self._writer.register_channel(topic=topic, message_encoding="cdr", schema_id=sid,
                                            metadata={"offered_qos_profiles": ""})
        self._channels[topic] = (cid, msgtype)
        return cid

    def write(self, topic: str, t_ns: int, msg: Any) -> None:
        """Write a rosbags message object (``ros_typestore().types[...]`` instance) at log time ``t_ns``."""
        msgtype = msg.__msgtype__
        self.write_cdr(topic, msgtype, t_ns, bytes(self._ts.serialize_cdr(msg, msgtype)))

    def write_cdr(self, topic: str, msgtype: str, t_ns: int, data: bytes) -> None:
        """Write an already CDR-serialised message of ROS 2 type ``msgtype`` at log time ``t_ns``."""
        if self._closed:
            raise RuntimeError(f"recorder for {self.path} is closed")
        t = _ns(t_ns)
        cid = self._channel(topic, msgtype)
        seq = self._seq[topic] = self._seq[topic] + 1
        self._writer.add_message(channel_id=cid, log_time=t, data=data, publish_time=t, sequence=seq)

    def _stamp(self, t_ns: int, stamp_ns: int | None) -> int:
        return _ns(t_ns if stamp_ns is None else stamp_ns, "stamp_ns")

    def _header(self, stamp_ns: int, frame_id: str) -> Any:
        ty = self._ts.types
        s = _ns(stamp_ns, "stamp_ns")
        return ty["std_msgs/msg/Header"](stamp=ty["builtin_interfaces/msg/Time"](sec=s // 1_000_000_000,
                                                                                   nanosec=s % 1_000_000_000),
                                         frame_id=frame_id)


    # -- typed helpers -------------------------------------------------------------------------
    def image(self, t_ns: int, image: ArrayLike, *, topic: str = T.IMAGE, frame_id: str = T.FRAME_CAMERA,
              encoding: str | None = None, stamp_ns: int | None = None) -> None:
        """``sensor_msgs/Image`` from an array, losslessly.

        Args:
            image: (H, W) uint8 → ``mono8``; (H, W) uint16 → ``mono16``; (H, W) float32 →
                ``32FC1``; (H, W, 3) uint8 → ``bgr8`` (OpenCV order) unless ``encoding="rgb8"``.
            encoding: Force the ROS encoding name (must match the array's dtype and channels).
        """
        a = np.ascontiguousarray(image)
        if encoding is None:
            if a.ndim == 2:
                encoding = {np.dtype(np.uint8): "mono8", np.dtype(np.uint16): "mono16",
                            np.dtype(np.float32): "32FC1"}.get(a.dtype, "")
            elif a.ndim == 3 and a.shape[2] == 3 and a.dtype == np.uint8:
                encoding = "bgr8"
            elif a.ndim == 3 and a.shape[2] == 4 and a.dtype == np.uint8:
                encoding = "bgra8"
            if not encoding:
                raise ValueError(f"no ROS encoding for an image of shape {a.shape} and dtype {a.dtype}")
        h, w = a.shape[:2]
        self.write_cdr(topic, "sensor_msgs/msg/Image", t_ns, cdr.image(
            self._stamp(t_ns, stamp_ns), frame_id, h, w, encoding, int(a.dtype.byteorder == ">"), a.strides[0], a))

    def compressed_image(self, t_ns: int, image: ArrayLike, *, fmt: str = "png", topic: str = T.COMPRESSED_IMAGE,
                         frame_id: str = T.FRAME_CAMERA, stamp_ns: int | None = None, jpeg_quality: int = 95) -> None:
        """``sensor_msgs/CompressedImage`` encoded with OpenCV (``fmt`` ``"png"`` lossless or ``"jpeg"``).

        3-channel arrays are taken as BGR (OpenCV order).
        """
        ext = {"png": ".png", "jpeg": ".jpg", "jpg": ".jpg"}.get(fmt)
        if ext is None:
            raise ValueError(f"fmt must be 'png' or 'jpeg', got {fmt!r}")
        params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if ext == ".jpg" else []
        ok, buf = cv2.imencode(ext, np.asarray(image), params)
        if not ok:
            raise ValueError(f"OpenCV could not encode an image of shape {np.shape(image)} as {fmt}")
        self.write_cdr(topic, "sensor_msgs/msg/CompressedImage", t_ns, cdr.compressed_image(
            self._stamp(t_ns, stamp_ns), frame_id, "png" if ext == ".png" else "jpeg", buf))

    def camera_info(self, t_ns: int, K: ArrayLike, D: ArrayLike | None = None, *, width: int, height: int,
                    distortion_model: str = "plumb_bob", topic: str = T.CAMERA_INFO,
                    frame_id: str = T.FRAME_CAMERA, stamp_ns: int | None = None) -> None:
        """``sensor_msgs/CameraInfo``: 3x3 intrinsics ``K`` (px), distortion ``D`` (OpenCV order k1 k2 p1 p2 k3).

        ``R`` is identity and ``P = [K | 0]`` (a monocular camera).
        """
        Kf = np.asarray(K, dtype=float).reshape(3, 3)
        Dv = np.zeros(5) if D is None else np.asarray(D, dtype=float).reshape(-1)
        P = np.zeros((3, 4))
        P[:, :3] = Kf
        self.write_cdr(topic, "sensor_msgs/msg/CameraInfo", t_ns, cdr.camera_info(
            self._stamp(t_ns, stamp_ns), frame_id, int(height), int(width), distortion_model, Dv, Kf, np.eye(3), P))

    def imu(self, t_ns: int, gyro_body: ArrayLike, accel_body: ArrayLike | None = None, *,
            q_world_body_wxyz: ArrayLike | None = None, topic: str = T.IMU, frame_id: str = T.FRAME_IMU,
            stamp_ns: int | None = None) -> None:
        """``sensor_msgs/Imu``: gyro ω in B (rad/s), specific force in B (m/s²), optional attitude.

        Without an attitude the orientation is (0, 0, 0, 1) with ``orientation_covariance[0] = -1``
        (the ROS "not provided" convention); without ``accel_body`` the same for acceleration.
        """
        if q_world_body_wxyz is None:
            q, q_cov = _Q_NONE, _COV_NONE
        else:
            w, x, y, z = np.asarray(q_world_body_wxyz, dtype=float).reshape(4)
            q, q_cov = (x, y, z, w), _COV_ZERO
        gyro = np.asarray(gyro_body, dtype=float).reshape(3)
        accel = _ZERO3 if accel_body is None else np.asarray(accel_body, dtype=float).reshape(3)
        self.write_cdr(topic, "sensor_msgs/msg/Imu", t_ns, cdr.imu(
            self._stamp(t_ns, stamp_ns), frame_id, q, q_cov, gyro, _COV_ZERO, accel,
            _COV_NONE if accel_body is None else _COV_ZERO))

    @staticmethod
    def _pq(pose: Any) -> tuple[np.ndarray, np.ndarray]:
        """(position, q_wxyz) of a 4x4 transform or a ``(position, q_wxyz)`` tuple."""
        if isinstance(pose, tuple) and len(pose) == 2:
            return np.asarray(pose[0], dtype=float).reshape(3), np.asarray(pose[1], dtype=float).reshape(4)
        Tm = np.asarray(pose, dtype=float)
        if Tm.shape != (4, 4):
            raise ValueError(f"pose must be a 4x4 transform or (position, q_wxyz), got shape {Tm.shape}")
        return Tm[:3, 3], matrix_to_quat(Tm[:3, :3])

    def _pose_msg(self, pose: Any) -> Any:
        ty = self._ts.types
        p, q = self._pq(pose)
        return ty["geometry_msgs/msg/Pose"](
            position=ty["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=ty["geometry_msgs/msg/Quaternion"](x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])))

    def pose(self, t_ns: int, pose: Any, *, topic: str = T.MOCAP_BASE, frame_id: str = T.FRAME_WORLD,
             stamp_ns: int | None = None) -> None:
        """``geometry_msgs/PoseStamped`` of ``T_<frame_id>_<x>``.

        Args:
            pose: a 4x4 transform, or a tuple ``(position (3,), q_wxyz (4,))`` (scalar first,
                as in the core; written as ROS x, y, z, w).
        """
        p, q = self._pq(pose)
        self.write_cdr(topic, "geometry_msgs/msg/PoseStamped", t_ns, cdr.pose_stamped(
            self._stamp(t_ns, stamp_ns), frame_id, p, (q[1], q[2], q[3], q[0])))

    def transform(self, t_ns: int, T_parent_child: Any, parent: str, child: str, *, static: bool = False,
                  topic: str | None = None, stamp_ns: int | None = None) -> None:
        """One ``tf2_msgs/TFMessage`` on ``/tf`` (or ``/tf_static`` when ``static``)."""
        ty = self._ts.types
        pm = self._pose_msg(T_parent_child)
        tr = ty["geometry_msgs/msg/Transform"](
            translation=ty["geometry_msgs/msg/Vector3"](x=pm.position.x, y=pm.position.y, z=pm.position.z),
            rotation=pm.orientation)
        ts_msg = ty["geometry_msgs/msg/TransformStamped"](
            header=self._header(t_ns if stamp_ns is None else stamp_ns, parent), child_frame_id=child, transform=tr)
        self.write(topic or (T.TF_STATIC if static else "/tf"), t_ns, ty["tf2_msgs/msg/TFMessage"](transforms=[ts_msg]))

    def joint_state(self, t_ns: int, position: ArrayLike, velocity: ArrayLike | None = None,
                    effort: ArrayLike | None = None, *, names: Sequence[str] | None = None,
                    topic: str = T.JOINT_STATES, frame_id: str = "", stamp_ns: int | None = None) -> None:
        """``sensor_msgs/JointState`` (rad, rad/s); names default to the recorder's ``joint_names``, else
        ``joint1..jointN``."""
        pos = np.asarray(position, dtype=float).reshape(-1).copy()
        n = pos.size
        if names is None:
            names = self.joint_names if self.joint_names is not None else [f"joint{i + 1}" for i in range(n)]
        names = [str(x) for x in names]
        if len(names) != n:
            raise ValueError(f"{len(names)} joint names for {n} positions")

        def arr(v: ArrayLike | None) -> np.ndarray:
            return _EMPTY if v is None else np.asarray(v, dtype=float).reshape(-1)

        self.write_cdr(topic, "sensor_msgs/msg/JointState", t_ns, cdr.joint_state(
            self._stamp(t_ns, stamp_ns), frame_id, names, pos, arr(velocity), arr(effort)))

    def twist(self, t_ns: int, linear: ArrayLike, angular: ArrayLike, *, topic: str = T.CMD_VEL,
              frame_id: str = T.FRAME_WORLD, stamp_ns: int | None = None) -> None:
        """``geometry_msgs/TwistStamped`` (m/s, rad/s) in ``frame_id``."""
        self.write_cdr(topic, "geometry_msgs/msg/TwistStamped", t_ns, cdr.twist_stamped(
            self._stamp(t_ns, stamp_ns), frame_id, np.asarray(linear, dtype=float).reshape(3),
            np.asarray(angular, dtype=float).reshape(3)))

    def float_array(self, t_ns: int, values: ArrayLike, *, topic: str, labels: Sequence[str] | None = None) -> None:
        """``std_msgs/Float64MultiArray``: one dimension; its label is ``",".join(labels)`` when given."""
        data = np.asarray(values, dtype=float).reshape(-1)
        label = "" if labels is None else ",".join(labels)
        if labels is not None and len(labels) != data.size:
            raise ValueError(f"{len(labels)} labels for {data.size} values on {topic}")
        self.write_cdr(topic, "std_msgs/msg/Float64MultiArray", t_ns, cdr.float64_multi_array(label, data))

    def command(self, t_ns: int, v: ArrayLike, *, stamp_ns: int | None = None, twist_topic: str = T.CMD_VEL,
                array_topic: str = T.CMD) -> None:
        """The law's output v* = [ȯ_b (3), ω_z, q̇ (N)] (world frame for the base part).

        Written twice: ``TwistStamped`` on ``twist_topic`` (linear = ȯ_b, angular = (0, 0, ω_z))
        and the whole vector as ``Float64MultiArray`` on ``array_topic`` with the label
        ``vx,vy,vz,wz,dq1,...,dqN``. Stamp it with the camera frame's stamp it was computed from.
        """
        vv = np.asarray(v, dtype=float).reshape(-1)
        if vv.size < 4:
            raise ValueError(f"command needs at least 4 components [vx, vy, vz, wz], got {vv.size}")
        self.twist(t_ns, vv[:3], [0.0, 0.0, vv[3]], topic=twist_topic, stamp_ns=stamp_ns)
        labels = ["vx", "vy", "vz", "wz"] + [f"dq{i + 1}" for i in range(vv.size - 4)]
        self.float_array(t_ns, vv, topic=array_topic, labels=labels)

    def json(self, t_ns: int, doc: Mapping[str, Any], *, topic: str = T.CONTROL_STATE) -> None:
        """``std_msgs/String`` holding one JSON object (numpy arrays/scalars become lists/numbers)."""
        text = _json.dumps(doc, separators=(",", ":"), default=jsonable, allow_nan=True)
        self.write_cdr(topic, "std_msgs/msg/String", t_ns, cdr.string(text))
