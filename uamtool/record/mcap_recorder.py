"""Streaming MCAP recorder writing standard ROS 2 messages (``recording.mcap``).

Messages are serialised to CDR with the ``rosbags`` ROS 2 Humble typestore and written with the
``mcap`` library (profile ``ros2``, schema encoding ``ros2msg``, chunked, indexed, with
statistics), so the file opens with ``rosbags.highlevel.AnyReader``, ``mcap.reader`` (+
``mcap_ros2`` decoding), Foxglove and ``ros2 bag``. Memory stays constant: each chunk (1 MiB by
default) goes to disk when full. The file is written to ``.<name>.part`` next to the target and
renamed to the target only by :meth:`McapRecorder.close`; a recorder that is aborted (or left by
an exception in a ``with`` block) leaves no file that looks whole.

Example (the simulator)::

    from uamtool.record import McapRecorder, topics

    with McapRecorder(run_dir / "recording.mcap") as rec:
        rec.camera_info(t_ns, K, D, width=640, height=480)
        rec.image(t_ns, gray)                           # mono8 on /uam/camera/image_raw
        rec.imu(t_ns, gyro_body, accel_body)            # /uam/imu
        rec.pose(t_ns, T_world_body)                    # /mocap/uam/pose
        rec.pose(t_ns, T_world_obj, topic=topics.groundtruth_object("target"))
        rec.joint_state(t_ns, q, dq)                    # /uam/joint_states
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

import numpy as np
from numpy.typing import ArrayLike

from uamtool.geometry import matrix_to_quat
from uamtool.record import topics as T
from uamtool.record.files import default_file_mode

__all__ = ["McapRecorder", "ros_typestore", "seconds_to_ns"]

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
        from rosbags.typesys import Stores, get_typestore

        _TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
    return _TYPESTORE


def _ns(t_ns: Any, what: str = "t_ns") -> int:
    if isinstance(t_ns, (bool, float)) or not isinstance(t_ns, (int, np.integer)):
        raise TypeError(f"{what} must be an integer number of nanoseconds, got {t_ns!r} "
                        "(use uamtool.record.seconds_to_ns)")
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

    Use as a context manager, or call :meth:`close` (success) or :meth:`abort` yourself.
    """

    def __init__(self, path: str | Path, *, compression: str = "zstd", chunk_size: int = 1 << 20,
                 metadata: Mapping[str, str] | None = None) -> None:
        from mcap.writer import CompressionType, Writer

        from uamtool import __version__

        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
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
        if self._closed:
            raise RuntimeError(f"recorder for {self.path} is closed")
        t = _ns(t_ns)
        msgtype = msg.__msgtype__
        cid = self._channel(topic, msgtype)
        data = self._ts.serialize_cdr(msg, msgtype)
        self._seq[topic] += 1
        self._writer.add_message(channel_id=cid, log_time=t, data=bytes(data), publish_time=t,
                                 sequence=self._seq[topic])

    def _header(self, stamp_ns: int, frame_id: str) -> Any:
        ty = self._ts.types
        s = _ns(stamp_ns, "stamp_ns")
        return ty["std_msgs/msg/Header"](stamp=ty["builtin_interfaces/msg/Time"](sec=s // 1_000_000_000,
                                                                                   nanosec=s % 1_000_000_000),
                                         frame_id=frame_id)

    def _vec3(self, v: ArrayLike) -> Any:
        x, y, z = (float(a) for a in np.asarray(v, dtype=float).reshape(3))
        return self._ts.types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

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
        step = a.strides[0]
        msg = self._ts.types["sensor_msgs/msg/Image"](
            header=self._header(t_ns if stamp_ns is None else stamp_ns, frame_id), height=h, width=w,
            encoding=encoding, is_bigendian=int(a.dtype.byteorder == ">"), step=step,
            data=a.reshape(-1).view(np.uint8))
        self.write(topic, t_ns, msg)

    def compressed_image(self, t_ns: int, image: ArrayLike, *, fmt: str = "png", topic: str = T.COMPRESSED_IMAGE,
                         frame_id: str = T.FRAME_CAMERA, stamp_ns: int | None = None, jpeg_quality: int = 95) -> None:
        """``sensor_msgs/CompressedImage`` encoded with OpenCV (``fmt`` ``"png"`` lossless or ``"jpeg"``).

        3-channel arrays are taken as BGR (OpenCV order).
        """
        import cv2

        ext = {"png": ".png", "jpeg": ".jpg", "jpg": ".jpg"}.get(fmt)
        if ext is None:
            raise ValueError(f"fmt must be 'png' or 'jpeg', got {fmt!r}")
        params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if ext == ".jpg" else []
        ok, buf = cv2.imencode(ext, np.asarray(image), params)
        if not ok:
            raise ValueError(f"OpenCV could not encode an image of shape {np.shape(image)} as {fmt}")
        msg = self._ts.types["sensor_msgs/msg/CompressedImage"](
            header=self._header(t_ns if stamp_ns is None else stamp_ns, frame_id),
            format="png" if ext == ".png" else "jpeg", data=buf.reshape(-1))
        self.write(topic, t_ns, msg)

    def camera_info(self, t_ns: int, K: ArrayLike, D: ArrayLike | None = None, *, width: int, height: int,
                    distortion_model: str = "plumb_bob", topic: str = T.CAMERA_INFO,
                    frame_id: str = T.FRAME_CAMERA, stamp_ns: int | None = None) -> None:
        """``sensor_msgs/CameraInfo``: 3x3 intrinsics ``K`` (px), distortion ``D`` (OpenCV order k1 k2 p1 p2 k3).

        ``R`` is identity and ``P = [K | 0]`` (a monocular camera).
        """
        ty = self._ts.types
        Kf = np.asarray(K, dtype=float).reshape(3, 3)
        Dv = np.zeros(5) if D is None else np.asarray(D, dtype=float).reshape(-1)
        P = np.zeros((3, 4))
        P[:, :3] = Kf
        msg = ty["sensor_msgs/msg/CameraInfo"](
            header=self._header(t_ns if stamp_ns is None else stamp_ns, frame_id), height=int(height),
            width=int(width), distortion_model=distortion_model, d=Dv.copy(), k=Kf.reshape(-1).copy(),
            r=np.eye(3).reshape(-1), p=P.reshape(-1), binning_x=0, binning_y=0,
            roi=ty["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                       do_rectify=False))
        self.write(topic, t_ns, msg)

    def imu(self, t_ns: int, gyro_body: ArrayLike, accel_body: ArrayLike | None = None, *,
            q_world_body_wxyz: ArrayLike | None = None, topic: str = T.IMU, frame_id: str = T.FRAME_IMU,
            stamp_ns: int | None = None) -> None:
        """``sensor_msgs/Imu``: gyro ω in B (rad/s), specific force in B (m/s²), optional attitude.

        Without an attitude the orientation is (0, 0, 0, 1) with ``orientation_covariance[0] = -1``
        (the ROS "not provided" convention); without ``accel_body`` the same for acceleration.
        """
        ty = self._ts.types
        cov_none = np.zeros(9)
        cov_none[0] = -1.0
        if q_world_body_wxyz is None:
            q = ty["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
            q_cov = cov_none.copy()
        else:
            w, x, y, z = (float(a) for a in np.asarray(q_world_body_wxyz, dtype=float).reshape(4))
            q = ty["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)
            q_cov = np.zeros(9)
        msg = ty["sensor_msgs/msg/Imu"](
            header=self._header(t_ns if stamp_ns is None else stamp_ns, frame_id), orientation=q,
            orientation_covariance=q_cov, angular_velocity=self._vec3(gyro_body),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=self._vec3(np.zeros(3) if accel_body is None else accel_body),
            linear_acceleration_covariance=cov_none.copy() if accel_body is None else np.zeros(9))
        self.write(topic, t_ns, msg)

    def _pose_msg(self, pose: Any) -> Any:
        ty = self._ts.types
        if isinstance(pose, tuple) and len(pose) == 2:
            p = np.asarray(pose[0], dtype=float).reshape(3)
            q = np.asarray(pose[1], dtype=float).reshape(4)
        else:
            Tm = np.asarray(pose, dtype=float)
            if Tm.shape != (4, 4):
                raise ValueError(f"pose must be a 4x4 transform or (position, q_wxyz), got shape {Tm.shape}")
            p, q = Tm[:3, 3], matrix_to_quat(Tm[:3, :3])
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
        msg = self._ts.types["geometry_msgs/msg/PoseStamped"](
            header=self._header(t_ns if stamp_ns is None else stamp_ns, frame_id), pose=self._pose_msg(pose))
        self.write(topic, t_ns, msg)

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
        """``sensor_msgs/JointState`` (rad, rad/s); names default to ``joint1..jointN``."""
        pos = np.asarray(position, dtype=float).reshape(-1).copy()
        n = pos.size
        names = [f"joint{i + 1}" for i in range(n)] if names is None else [str(x) for x in names]
        if len(names) != n:
            raise ValueError(f"{len(names)} joint names for {n} positions")

        def arr(v: ArrayLike | None) -> np.ndarray:
            return np.zeros(0) if v is None else np.asarray(v, dtype=float).reshape(-1).copy()

        msg = self._ts.types["sensor_msgs/msg/JointState"](
            header=self._header(t_ns if stamp_ns is None else stamp_ns, frame_id), name=names, position=pos,
            velocity=arr(velocity), effort=arr(effort))
        self.write(topic, t_ns, msg)

    def twist(self, t_ns: int, linear: ArrayLike, angular: ArrayLike, *, topic: str = T.CMD_VEL,
              frame_id: str = T.FRAME_WORLD, stamp_ns: int | None = None) -> None:
        """``geometry_msgs/TwistStamped`` (m/s, rad/s) in ``frame_id``."""
        ty = self._ts.types
        msg = ty["geometry_msgs/msg/TwistStamped"](
            header=self._header(t_ns if stamp_ns is None else stamp_ns, frame_id),
            twist=ty["geometry_msgs/msg/Twist"](linear=self._vec3(linear), angular=self._vec3(angular)))
        self.write(topic, t_ns, msg)

    def float_array(self, t_ns: int, values: ArrayLike, *, topic: str, labels: Sequence[str] | None = None) -> None:
        """``std_msgs/Float64MultiArray``: one dimension; its label is ``",".join(labels)`` when given."""
        ty = self._ts.types
        data = np.asarray(values, dtype=float).reshape(-1).copy()
        label = "" if labels is None else ",".join(labels)
        if labels is not None and len(labels) != data.size:
            raise ValueError(f"{len(labels)} labels for {data.size} values on {topic}")
        dim = ty["std_msgs/msg/MultiArrayDimension"](label=label, size=data.size, stride=data.size)
        msg = ty["std_msgs/msg/Float64MultiArray"](layout=ty["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0),
                                                   data=data)
        self.write(topic, t_ns, msg)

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
        text = _json.dumps(doc, separators=(",", ":"), default=_jsonable, allow_nan=True)
        self.write(topic, t_ns, self._ts.types["std_msgs/msg/String"](data=text))


def _jsonable(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
