"""Decoding ROS messages (as deserialised by rosbags, ROS 1 or ROS 2) into small uamtool dataclasses.

Quaternions come out scalar-first ``(w, x, y, z)`` (ROS is ``x, y, z, w``), times as integer
nanoseconds. Images come out as numpy arrays in OpenCV layout: ``(H, W)`` for one channel
(uint8, uint16 or float32), ``(H, W, 3)`` uint8 **BGR** for colour (rgb8, rgba8, bgra8 and the
four Bayer patterns are converted; a Bayer mosaic is demosaiced with OpenCV).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from uamtool.geometry import make_transform, quat_to_matrix

__all__ = [
    "CameraInfo",
    "CommandSample",
    "ImuSample",
    "JointSample",
    "PoseSample",
    "UnsupportedEncoding",
    "camera_info_from_msg",
    "command_from_msg",
    "decode_compressed_image",
    "decode_image",
    "header_stamp_ns",
    "imu_from_msg",
    "joint_state_from_msg",
    "poses_from_msg",
]

#: Message types per stream kind (ROS 2 names as rosbags gives them for ROS 1 bags too).
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
IMU_TYPES = ("sensor_msgs/msg/Imu",)
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped",
              "geometry_msgs/msg/TransformStamped", "nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage",
              "tf/msg/tfMessage")
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
JOINT_TYPES = ("sensor_msgs/msg/JointState",)
TWIST_TYPES = ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist")
ARRAY_TYPES = ("std_msgs/msg/Float64MultiArray",)
STRING_TYPES = ("std_msgs/msg/String",)


class UnsupportedEncoding(ValueError):
    """An image encoding (or compressed format) that uamtool cannot decode."""


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole intrinsics of one camera (``sensor_msgs/CameraInfo``).

    Attributes:
        K: (3, 3) camera matrix (px).
        D: distortion coefficients, OpenCV order (k1, k2, p1, p2, k3, ...).
        width, height: image size (px).
        distortion_model: e.g. ``"plumb_bob"``.
        frame_id: the optical frame name.
    """

    K: np.ndarray
    D: np.ndarray
    width: int
    height: int
    distortion_model: str = "plumb_bob"
    frame_id: str = ""


@dataclass(frozen=True)
class ImuSample:
    """One IMU message: ``omega_body`` (rad/s) and ``accel_body`` (m/s²) in the IMU/body frame."""

    stamp_ns: int
    log_ns: int
    omega_body: np.ndarray
    accel_body: np.ndarray
    q_wxyz: np.ndarray | None = None  # attitude when the message provides one


@dataclass(frozen=True)
class PoseSample:
    """One pose ``T_parent_child`` (4x4) with its position and scalar-first quaternion."""

    stamp_ns: int
    log_ns: int
    position: np.ndarray
    q_wxyz: np.ndarray
    parent: str = ""
    child: str = ""

    @property
    def T(self) -> np.ndarray:
        """The 4x4 homogeneous transform."""
        return make_transform(quat_to_matrix(self.q_wxyz), self.position)


@dataclass(frozen=True)
class JointSample:
    """One ``sensor_msgs/JointState`` (rad, rad/s, N·m); empty arrays when a field is absent."""

    stamp_ns: int
    log_ns: int
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True)
class CommandSample:
    """A recorded command: TwistStamped ``[vx, vy, vz, wx, wy, wz]`` or a Float64MultiArray ``values``."""

    stamp_ns: int
    log_ns: int
    values: np.ndarray
    labels: tuple[str, ...] = field(default_factory=tuple)


def _norm_frame(name: str) -> str:
    return name[1:] if name.startswith("/") else name


def header_stamp_ns(msg: Any) -> int | None:
    """``header.stamp`` in ns, or None when the message has no header."""
    h = getattr(msg, "header", None)
    if h is None:
        return None
    return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)


_BAYER = {"bayer_rggb8": "COLOR_BayerRGGB2BGR", "bayer_bggr8": "COLOR_BayerBGGR2BGR",
          "bayer_gbrg8": "COLOR_BayerGBRG2BGR", "bayer_grbg8": "COLOR_BayerGRBG2BGR"}
_ONE_CHANNEL = {"mono8": np.uint8, "8UC1": np.uint8, "mono16": np.uint16, "16UC1": np.uint16,
                "32FC1": np.float32, "16SC1": np.int16}
_COLOUR = {"bgr8": 3, "rgb8": 3, "8UC3": 3, "bgra8": 4, "rgba8": 4}

#: Image encodings :func:`decode_image` accepts.
SUPPORTED_ENCODINGS = tuple(_ONE_CHANNEL) + tuple(_COLOUR) + tuple(_BAYER)


def decode_image(msg: Any) -> np.ndarray:
    """A ``sensor_msgs/Image`` as an OpenCV array (gray ``(H, W)`` or BGR ``(H, W, 3)``).

    Rows padded beyond ``width * bytes_per_pixel`` (``step``) are handled; big-endian 16-bit
    data is byte-swapped. The array is a view of the message buffer when no conversion is
    needed (treat it as read-only).

    Raises:
        UnsupportedEncoding: an encoding outside :data:`SUPPORTED_ENCODINGS`, or a data size
            that does not match ``height * step``.
    """
    enc = str(msg.encoding)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    buf = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if buf.size < h * step or h == 0 or w == 0:
        raise UnsupportedEncoding(f"image data of {buf.size} bytes for {h}x{w} with step {step}")
    rows = buf[: h * step].reshape(h, step)
    if enc in _ONE_CHANNEL:
        dt = np.dtype(_ONE_CHANNEL[enc])
        if step < w * dt.itemsize:
            raise UnsupportedEncoding(f"step {step} < width {w} x {dt.itemsize} bytes for {enc}")
        img = rows[:, : w * dt.itemsize].view(dt.newbyteorder(">" if msg.is_bigendian else "<") if dt.itemsize > 1
                                               else dt)
        return img.astype(dt) if img.dtype.byteorder == ">" else img
    if enc in _COLOUR:
        c = _COLOUR[enc]
        if step < w * c:
            raise UnsupportedEncoding(f"step {step} < width {w} x {c} for {enc}")
        img = rows[:, : w * c].reshape(h, w, c)
        if enc == "rgb8":
            return cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        if enc == "rgba8":
            return cv2.cvtColor(img, cv2.COLOR_RGBA2BGR)
        if enc == "bgra8":
            return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
        return img
    if enc in _BAYER:
        return cv2.cvtColor(np.ascontiguousarray(rows[:, :w]), getattr(cv2, _BAYER[enc]))
    raise UnsupportedEncoding(f"unknown image encoding {enc!r} (supported: {', '.join(SUPPORTED_ENCODINGS)})")


def decode_compressed_image(msg: Any) -> np.ndarray:
    """A ``sensor_msgs/CompressedImage`` (JPEG, PNG, ``compressedDepth``) via ``cv2.imdecode``.

    Raises:
        UnsupportedEncoding: OpenCV cannot decode the data.
    """
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    fmt = str(msg.format)
    if "compressedDepth" in fmt and data.size > 12:
        data = data[12:]  # compressed_depth_image_transport's 12-byte config header
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        raise UnsupportedEncoding(f"cannot decode compressed image of format {fmt!r} ({data.size} bytes)")
    return img


def camera_info_from_msg(msg: Any) -> CameraInfo:
    """``sensor_msgs/CameraInfo`` (ROS 1 ``K``/``D`` or ROS 2 ``k``/``d``) to :class:`CameraInfo`."""
    K = np.asarray(getattr(msg, "k", None) if hasattr(msg, "k") else msg.K, dtype=float).reshape(3, 3)
    D = np.asarray(getattr(msg, "d", None) if hasattr(msg, "d") else msg.D, dtype=float).reshape(-1)
    return CameraInfo(K=K.copy(), D=D.copy(), width=int(msg.width), height=int(msg.height),
                      distortion_model=str(msg.distortion_model), frame_id=_norm_frame(str(msg.header.frame_id)))


def _q_wxyz(q: Any) -> np.ndarray:
    return np.array([float(q.w), float(q.x), float(q.y), float(q.z)])


def _vec(v: Any) -> np.ndarray:
    return np.array([float(v.x), float(v.y), float(v.z)])


def imu_from_msg(msg: Any, log_ns: int) -> ImuSample:
    """``sensor_msgs/Imu`` to :class:`ImuSample` (the attitude only when its covariance[0] != -1)."""
    cov = msg.orientation_covariance
    q = None if len(cov) and cov[0] == -1.0 else _q_wxyz(msg.orientation)
    if q is not None and not quat_is_valid(q):
        q = None
    return ImuSample(stamp_ns=header_stamp_ns(msg) or 0, log_ns=log_ns, omega_body=_vec(msg.angular_velocity),
                     accel_body=_vec(msg.linear_acceleration), q_wxyz=q)


def poses_from_msg(msg: Any, msgtype: str, log_ns: int) -> list[PoseSample]:
    """Every pose a message carries: one for PoseStamped/PoseWithCovarianceStamped/Odometry/
    TransformStamped, one per transform for a TFMessage. ``parent`` is ``header.frame_id``,
    ``child`` the ``child_frame_id`` where there is one (leading ``/`` removed)."""
    if msgtype in TF_TYPES:
        out: list[PoseSample] = []
        for tr in msg.transforms:
            out.extend(poses_from_msg(tr, "geometry_msgs/msg/TransformStamped", log_ns))
        return out
    stamp = header_stamp_ns(msg) or 0
    parent = _norm_frame(str(msg.header.frame_id))
    if msgtype == "geometry_msgs/msg/TransformStamped":
        t = msg.transform
        return [PoseSample(stamp, log_ns, _vec(t.translation), _q_wxyz(t.rotation), parent,
                           _norm_frame(str(msg.child_frame_id)))]
    if msgtype == "nav_msgs/msg/Odometry":
        p = msg.pose.pose
        return [PoseSample(stamp, log_ns, _vec(p.position), _q_wxyz(p.orientation), parent,
                           _norm_frame(str(msg.child_frame_id)))]
    if msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":
        p = msg.pose.pose
        return [PoseSample(stamp, log_ns, _vec(p.position), _q_wxyz(p.orientation), parent, "")]
    if msgtype == "geometry_msgs/msg/PoseStamped":
        p = msg.pose
        return [PoseSample(stamp, log_ns, _vec(p.position), _q_wxyz(p.orientation), parent, "")]
    raise ValueError(f"not a pose message type: {msgtype}")


def joint_state_from_msg(msg: Any, log_ns: int) -> JointSample:
    """``sensor_msgs/JointState`` to :class:`JointSample`."""
    return JointSample(stamp_ns=header_stamp_ns(msg) or 0, log_ns=log_ns, names=tuple(str(n) for n in msg.name),
                       position=np.asarray(msg.position, dtype=float).copy(),
                       velocity=np.asarray(msg.velocity, dtype=float).copy(),
                       effort=np.asarray(msg.effort, dtype=float).copy())


def command_from_msg(msg: Any, msgtype: str, log_ns: int) -> CommandSample:
    """TwistStamped/Twist → ``[vx, vy, vz, wx, wy, wz]``; Float64MultiArray → its data and labels.

    A multi-array's first dimension label is split on commas into ``labels`` (uamtool writes
    ``vx,vy,vz,wz,dq1,...``).
    """
    if msgtype in TWIST_TYPES:
        tw = msg.twist if msgtype.endswith("TwistStamped") else msg
        stamp = header_stamp_ns(msg) if msgtype.endswith("TwistStamped") else log_ns
        return CommandSample(int(stamp or 0), log_ns, np.concatenate([_vec(tw.linear), _vec(tw.angular)]),
                             ("vx", "vy", "vz", "wx", "wy", "wz"))
    if msgtype in ARRAY_TYPES:
        data = np.asarray(msg.data, dtype=float).copy()
        labels: tuple[str, ...] = ()
        if msg.layout.dim and str(msg.layout.dim[0].label):
            parts = tuple(str(msg.layout.dim[0].label).split(","))
            labels = parts if len(parts) == data.size else ()
        return CommandSample(log_ns, log_ns, data, labels)
    raise ValueError(f"not a command message type: {msgtype}")


def is_finite_sample(*arrays: np.ndarray) -> bool:
    """True when every value is finite (NaN/inf samples are skipped and counted by the sources)."""
    for a in arrays:
        if a.size <= 4:
            if not all(math.isfinite(x) for x in a.tolist()):
                return False
        elif not np.isfinite(a).all():
            return False
    return True


def quat_is_valid(q: np.ndarray) -> bool:
    """A finite quaternion of norm near 1 (0.5 < |q| < 1.5)."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return math.isfinite(n) and 0.5 < n < 1.5
