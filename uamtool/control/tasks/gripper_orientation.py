"""Gripper orientation task with the quaternion error, eqs. (22)-(25), corrected (docs/math.md S.2.2)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.tasks.base import TaskFrame, TaskValue, quaternion_of, task_frame
from uamtool.geometry import Array, matrix_to_quat
from uamtool.model import UamModel, UamState

__all__ = ["GripperOrientation", "OrientationError", "gripper_rotation", "orientation_error", "orientation_rows",
           "quaternion_error"]


class OrientationError(NamedTuple):
    """Quaternion orientation error (eq. 22).

    Attributes:
        e_o: (3,) vector part of ``Q* (x) Q_e^-1`` (the error expressed in the world frame).
        delta_eta: scalar part ``eta_e eta* + eps_e . eps*``.
        J_qO: (3, nu) ``R_b J_O^b``.
    """

    e_o: Array
    delta_eta: float
    J_qO: Array

    @property
    def angle(self) -> float:
        """Rotation angle ``theta~ = 2 atan2(||e_o||, |delta_eta|)`` in [0, pi] (rad)."""
        return 2.0 * math.atan2(math.sqrt(float(self.e_o @ self.e_o)), abs(self.delta_eta))


def orientation_error(model: UamModel, state: UamState, q_target: Array,
                      T_world_ee: ArrayLike | None = None) -> OrientationError:
    """Eq. (22): ``e_o = eta_e eps* - eta* eps_e - S(eps*) eps_e`` and ``delta_eta``.

    Args:
        model: the UAM.
        state: the state.
        q_target: (4,) unit quaternion (w, x, y, z) of ``R_e*``.
        T_world_ee: optional measured gripper pose; otherwise ``R_e = R_b R_e^b(q)``.
    """
    frame = task_frame(model, state)
    x, y, z, delta_eta = quaternion_error(gripper_rotation(frame, T_world_ee), np.asarray(q_target, dtype=float))
    return OrientationError(np.array([x, y, z]), delta_eta, frame.J_qO)


def gripper_rotation(frame: TaskFrame, T_world_ee: ArrayLike | None) -> Array:
    """``R_e`` (3, 3): the measured one if ``T_world_ee`` is given, else the kinematic one of ``frame``."""
    if T_world_ee is None:
        return frame.R_world_ee
    return np.asarray(T_world_ee, dtype=float)[0:3, 0:3]


@numba.njit(cache=True)
def quaternion_error(R_e: Array, q_target: Array) -> tuple[float, float, float, float]:
    """Eq. (22): ``(e_o, delta_eta)`` of the rotation ``R_e`` against the unit quaternion ``q_target``
    (w, x, y, z), as four floats: ``e_o = eta_e eps* - eta* eps_e - eps* x eps_e``,
    ``delta_eta = eta_e eta* + eps_e . eps*``."""
    we, xe, ye, ze = quaternion_of(R_e[0, 0], R_e[0, 1], R_e[0, 2], R_e[1, 0], R_e[1, 1], R_e[1, 2], R_e[2, 0],
                                   R_e[2, 1], R_e[2, 2])
    wd, xd, yd, zd = q_target[0], q_target[1], q_target[2], q_target[3]
    return (we * xd - wd * xe - (yd * ze - zd * ye), we * yd - wd * ye - (zd * xe - xd * ze),
            we * zd - wd * ze - (xd * ye - yd * xe), we * wd + xe * xd + ye * yd + ze * zd)


@numba.njit(cache=True)
def orientation_rows(G: Array, R_e: Array, q_target: Array, out: Array, i: int, e: Array) -> float:
    """The scalar orientation task: its row ``[J_o, Jbar_o]`` into ``out[i]``, ``e_o`` hemisphere-fixed
    (``delta_eta >= 0``) into ``e`` (3,), and ``sigma_o = e_o^T e_o``.

    ``sigma_dot = -delta_eta e_o^T omega_e``: the gradient times the gripper's angular rows of
    ``G`` (:attr:`TaskFrame.jacobians`).
    """
    x, y, z, delta_eta = quaternion_error(R_e, q_target)
    d = -delta_eta
    gx, gy, gz = d * x, d * y, d * z
    for j in range(G.shape[1]):
        out[i, j] = gx * G[3, j] + gy * G[4, j] + gz * G[5, j]
    f = -1.0 if delta_eta < 0.0 else 1.0
    e[0], e[1], e[2] = f * x, f * y, f * z
    return x * x + y * y + z * z


class GripperOrientation:
    r"""Scalar orientation task ``sigma_o = e_o^T e_o = 1 - delta_eta^2 = sin^2(theta~/2)`` (eq. 23).

    With ``R_e_dot = S(omega_e) R_e`` and ``omega_e = omega + J_qO q_dot`` (world frame),
    ``e_o_dot = -1/2 (delta_eta I_3 + S(e_o)) omega_e`` and hence, exactly,
    ``sigma_o_dot = -delta_eta e_o^T omega_e``:

    * ``J_o = -delta_eta e_o^T [O_3, e_z, J_qO]`` (1, n),
    * ``Jbar_o = -delta_eta e_o^T [e_x e_y]`` (1, 2).

    Erratum (docs/math.md S.2.2, S.7 item 3): the paper's eqs. (24)-(25), ``2 e_o^T [...]``, equal the
    true Jacobian times ``-2/delta_eta`` (wrong sign, factor 2, missing delta_eta); used
    literally they diverge whenever ``delta_eta > 0``. Double cover: ``sigma_o`` and ``J_o``
    contain only ``e_o^T e_o`` and ``delta_eta e_o``, both invariant under
    ``(e_o, delta_eta) -> (-e_o, -delta_eta)``, so no hemisphere handling is needed here;
    ``error`` is reported hemisphere-fixed (``delta_eta >= 0``, shortest rotation).

    Args:
        target: (3, 3) desired gripper orientation ``R_e*`` (world).
    """

    name = "orientation"

    def __init__(self, target: ArrayLike) -> None:
        self.target = np.array(target, dtype=float).reshape(3, 3)
        self.q_target = matrix_to_quat(self.target)

    def evaluate(self, model: UamModel, state: UamState, T_world_ee: ArrayLike | None = None) -> TaskValue:
        """Evaluate; ``T_world_ee`` is an optional measured gripper pose (Section V-A).

        Returns:
            The :class:`TaskValue` (mu = 1); ``error`` is ``e_o`` with ``delta_eta >= 0``.
        """
        frame = task_frame(model, state)
        rows, e = np.empty((1, frame.n + 2)), np.empty(3)
        sigma = orientation_rows(frame.jacobians, gripper_rotation(frame, T_world_ee), self.q_target, rows, 0, e)
        return TaskValue(self.name, sigma, rows, e)
