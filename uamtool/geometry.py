"""Rotations, quaternions and rigid transforms used by every core module.

Conventions (docs/conventions.md): ``R_b = Rz(yaw) Ry(pitch) Rx(roll)``; quaternions are
scalar-first ``(w, x, y, z)`` inside uamtool and converted at the I/O edge (ROS and Pinocchio
use ``(x, y, z, w)``, MuJoCo uses ``(w, x, y, z)``). ``T_a_b`` is a 4x4 homogeneous matrix that
maps coordinates in frame ``b`` to frame ``a``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

__all__ = [
    "angular_rate_map",
    "fill_rpy_matrix",
    "invert",
    "make_transform",
    "matrix_to_quat",
    "matrix_to_rpy",
    "quat_to_matrix",
    "rotation_angle",
    "rotx",
    "roty",
    "rotz",
    "rpy_to_matrix",
    "shepperd",
    "skew",
    "xyzw_to_wxyz",
    "wxyz_to_xyzw",
]


def rotx(a: float) -> Array:
    """Elementary rotation about x by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def roty(a: float) -> Array:
    """Elementary rotation about y by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotz(a: float) -> Array:
    """Elementary rotation about z by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(rpy: ArrayLike) -> Array:
    """``R = Rz(psi) Ry(theta) Rx(phi)`` for ``rpy = (phi, theta, psi)`` (docs/math.md S.1.2)."""
    phi, theta, psi = np.asarray(rpy, dtype=float).reshape(3).tolist()
    R = np.empty((3, 3))
    fill_rpy_matrix(phi, theta, psi, R)
    return R


def fill_rpy_matrix(phi: float, theta: float, psi: float, R: Array) -> None:
    """Write :func:`rpy_to_matrix` of ``(phi, theta, psi)`` into ``R`` (3, 3).

    Plain floats and an array in, so that compiled code (numba) calls the same source.
    """
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    R[0, 0], R[0, 1], R[0, 2] = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    R[1, 0], R[1, 1], R[1, 2] = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    R[2, 0], R[2, 1], R[2, 2] = -st, ct * sf, ct * cf


def matrix_to_rpy(R: ArrayLike) -> Array:
    """Inverse of :func:`rpy_to_matrix`; pitch in [-pi/2, pi/2]."""
    R = np.asarray(R, dtype=float)
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def skew(a: ArrayLike) -> Array:
    """``S(a)`` with ``S(a) b = a x b``."""
    x, y, z = np.asarray(a, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def angular_rate_map(rpy: ArrayLike) -> Array:
    """``T_w(phi)`` with ``omega_world = T_w @ [roll_dot, pitch_dot, yaw_dot]`` (docs/math.md S.1.2)."""
    _, theta, psi = np.asarray(rpy, dtype=float).reshape(3).tolist()
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([[cp * ct, -sp, 0.0], [sp * ct, cp, 0.0], [-st, 0.0, 1.0]])


def quat_to_matrix(q_wxyz: ArrayLike) -> Array:
    """Rotation matrix of a (not necessarily unit) scalar-first quaternion."""
    w, x, y, z = np.asarray(q_wxyz, dtype=float).reshape(4).tolist()  # floats: faster arithmetic than numpy's
    norm = math.sqrt(w * w + x * x + y * y + z * z) or math.nan  # a zero quaternion gives NaNs, as 0/0 does
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: ArrayLike) -> Array:
    """Unit scalar-first quaternion of a rotation matrix, with ``w >= 0`` (Shepperd's method).

    The one implementation of the conversion in uamtool is :func:`shepperd`.
    """
    return np.array(shepperd(*np.asarray(R, dtype=float).reshape(9).tolist()))


def shepperd(r00: float, r01: float, r02: float, r10: float, r11: float, r12: float, r20: float, r21: float,
             r22: float) -> tuple[float, float, float, float]:
    """``(w, x, y, z)`` of the rotation matrix with entries ``r_ij``, ``w >= 0`` (Shepperd's method).

    The branch on the largest of ``(trace, R_00, R_11, R_22)`` keeps the divisor away from zero.
    Plain floats in and out, so that compiled code (numba) calls the same source.
    """
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        norm = -norm
    return w / norm, x / norm, y / norm, z / norm


def wxyz_to_xyzw(q: ArrayLike) -> Array:
    """Core order (w, x, y, z) to ROS/Pinocchio order (x, y, z, w)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[1:4], q[:1]])


def xyzw_to_wxyz(q: ArrayLike) -> Array:
    """ROS/Pinocchio order (x, y, z, w) to core order (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[3:4], q[:3]])


def make_transform(R: ArrayLike, t: ArrayLike) -> Array:
    """4x4 homogeneous transform from a rotation and a translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert(T: ArrayLike) -> Array:
    """Inverse of a rigid 4x4 transform."""
    T = np.asarray(T, dtype=float)
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def rotation_angle(R: ArrayLike) -> float:
    """Angle in rad of a rotation matrix, in [0, pi], robust near 0 and pi."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = np.asarray(R, dtype=float).reshape(9).tolist()
    a, b, c = r21 - r12, r02 - r20, r10 - r01
    return math.atan2(0.5 * math.sqrt(a * a + b * b + c * c), 0.5 * (r00 + r11 + r22 - 1.0))
