"""Direct CDR (ROS 2, little endian, XCDR1) encoders for the messages the recorder writes at high rate.

Building rosbags message objects and serialising them costs ~30 µs per small message; these
encoders write the same bytes in a few µs (tests/io/test_cdr.py checks them byte for byte
against ``rosbags``' ``serialize_cdr``). Alignment is relative to the byte after the 4-byte
encapsulation header, as CDR requires.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

__all__ = ["CdrWriter", "camera_info", "compressed_image", "float64_multi_array", "image", "imu", "joint_state",
           "pose_stamped", "string", "twist_stamped"]

_ENCAPSULATION = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")


class CdrWriter:
    """Append-only CDR buffer (offsets and alignment relative to the payload start)."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAPSULATION)

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += b"\x00" * pad

    def u8(self, v: int) -> None:
        self.buf.append(v & 0xFF)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += _U32.pack(v)

    def string(self, s: str) -> None:
        b = s.encode()
        self.u32(len(b) + 1)
        self.buf += b
        self.buf.append(0)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        self.align(4)
        self.buf += _TIME.pack(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        self.string(frame_id)

    def f64s(self, values: Sequence[float] | np.ndarray) -> None:
        """Fixed-size float64 array (or consecutive float64 fields)."""
        self.align(8)
        self.buf += np.asarray(values, dtype="<f8").tobytes()

    def f64_seq(self, values: np.ndarray) -> None:
        a = np.asarray(values, dtype="<f8").reshape(-1)
        self.u32(a.size)
        if a.size:
            self.align(8)
            self.buf += a.tobytes()

    def bytes_seq(self, data: bytes | memoryview | np.ndarray) -> None:
        b = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)
        self.u32(len(b))
        self.buf += b

    def string_seq(self, items: Sequence[str]) -> None:
        self.u32(len(items))
        for s in items:
            self.string(s)

    def getvalue(self) -> bytes:
        return bytes(self.buf)


def imu(stamp_ns: int, frame_id: str, q_xyzw: Sequence[float], q_cov: Sequence[float], gyro: Sequence[float],
        gyro_cov: Sequence[float], accel: Sequence[float], accel_cov: Sequence[float]) -> bytes:
    """``sensor_msgs/msg/Imu``."""
    w = CdrWriter()
    w.header(stamp_ns, frame_id)
    w.f64s(np.concatenate([q_xyzw, q_cov, gyro, gyro_cov, accel, accel_cov]))
    return w.getvalue()


def pose_stamped(stamp_ns: int, frame_id: str, position: Sequence[float], q_xyzw: Sequence[float]) -> bytes:
    """``geometry_msgs/msg/PoseStamped``."""
    w = CdrWriter()
    w.header(stamp_ns, frame_id)
    w.f64s([*position, *q_xyzw])
    return w.getvalue()


def twist_stamped(stamp_ns: int, frame_id: str, linear: Sequence[float], angular: Sequence[float]) -> bytes:
    """``geometry_msgs/msg/TwistStamped``."""
    w = CdrWriter()
    w.header(stamp_ns, frame_id)
    w.f64s([*linear, *angular])
    return w.getvalue()


def joint_state(stamp_ns: int, frame_id: str, names: Sequence[str], position: np.ndarray, velocity: np.ndarray,
                effort: np.ndarray) -> bytes:
    """``sensor_msgs/msg/JointState``."""
    w = CdrWriter()
    w.header(stamp_ns, frame_id)
    w.string_seq(names)
    w.f64_seq(position)
    w.f64_seq(velocity)
    w.f64_seq(effort)
    return w.getvalue()


def string(text: str) -> bytes:
    """``std_msgs/msg/String``."""
    w = CdrWriter()
    w.string(text)
    return w.getvalue()


def float64_multi_array(label: str, data: np.ndarray) -> bytes:
    """``std_msgs/msg/Float64MultiArray`` with one dimension (label, size, stride = size), data_offset 0."""
    a = np.asarray(data, dtype=float).reshape(-1)
    w = CdrWriter()
    w.u32(1)
    w.string(label)
    w.u32(a.size)
    w.u32(a.size)
    w.u32(0)
    w.f64_seq(a)
    return w.getvalue()


def camera_info(stamp_ns: int, frame_id: str, height: int, width: int, distortion_model: str, d: np.ndarray,
                k: np.ndarray, r: np.ndarray, p: np.ndarray) -> bytes:
    """``sensor_msgs/msg/CameraInfo`` (binning 0, empty ROI)."""
    w = CdrWriter()
    w.header(stamp_ns, frame_id)
    w.u32(height)
    w.u32(width)
    w.string(distortion_model)
    w.f64_seq(d)
    w.f64s(np.concatenate([np.reshape(k, -1), np.reshape(r, -1), np.reshape(p, -1)]))
    for v in (0, 0, 0, 0, 0, 0):  # binning_x, binning_y, roi x_offset, y_offset, height, width
        w.u32(v)
    w.u8(0)  # roi.do_rectify
    return w.getvalue()


def image(stamp_ns: int, frame_id: str, height: int, width: int, encoding: str, is_bigendian: int, step: int,
          data: np.ndarray) -> bytes:
    """``sensor_msgs/msg/Image``."""
    w = CdrWriter()
    w.header(stamp_ns, frame_id)
    w.u32(height)
    w.u32(width)
    w.string(encoding)
    w.u8(is_bigendian)
    w.u32(step)
    w.bytes_seq(data)
    return w.getvalue()


def compressed_image(stamp_ns: int, frame_id: str, fmt: str, data: np.ndarray) -> bytes:
    """``sensor_msgs/msg/CompressedImage``."""
    w = CdrWriter()
    w.header(stamp_ns, frame_id)
    w.string(fmt)
    w.bytes_seq(data)
    return w.getvalue()
