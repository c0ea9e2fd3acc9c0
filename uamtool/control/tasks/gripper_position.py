"""Gripper position task, eqs. (18)-(21) of the paper, corrected as in docs/math.md S.2.1."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.tasks.base import TaskFrame, TaskValue, task_frame
from uamtool.geometry import Array
from uamtool.model import UamModel, UamState

__all__ = ["GripperPosition", "gripper_position", "position_rows"]


class GripperPosition:
    r"""Scalar gripper-position task ``sigma_p = e_p^T e_p`` (eq. 18), ``e_p = o_e* - o_e``.

    With ``r_e = R_b o_e^b(q)`` (EE position relative to O_b, in the world) and
    ``J_qP = R_b J_P^b`` (eq. 20), the gripper moves as
    ``o_e_dot = o_b_dot - S(r_e) omega + J_qP q_dot`` (omega in the world frame), so

    * ``J_p = -2 e_p^T [I_3, -S(r_e) e_z, J_qP]`` (1, n),
    * ``Jbar_p = 2 e_p^T S(r_e) [e_x e_y]`` (1, 2),
    * ``dsigma_dt = 2 e_p . o_e*_dot`` for a moving target (docs/math.md S.3.8).

    Erratum (docs/math.md S.2.1, S.7 item 2): the paper's eq. (19) prints the ``o_b_dot`` and
    ``q_dot`` blocks with the wrong sign (ratio -1 to the truth); its omega_z column and
    eq. (21) are right. Used literally, (19) makes the position error diverge.

    Args:
        target: (3,) desired gripper position ``o_e*`` in the world (m).
        target_velocity: (3,) ``o_e*_dot`` (m/s) of a moving target, for the feed-forward.
    """

    name = "position"

    def __init__(self, target: ArrayLike, target_velocity: ArrayLike | None = None) -> None:
        self.target = np.array(target, dtype=float).reshape(3)
        self.target_velocity = None if target_velocity is None else np.array(target_velocity, dtype=float).reshape(3)

    def evaluate(self, model: UamModel, state: UamState, T_world_ee: ArrayLike | None = None) -> TaskValue:
        """Evaluate the task.

        Args:
            model: the UAM.
            state: the state x.
            T_world_ee: (4, 4) measured gripper pose (the hybrid scheme of Section V-A). When
                given, ``e_p`` uses the measured position; the Jacobian always uses the arm
                kinematics. When None, ``o_e = o_b + R_b o_e^b(q)``.

        Returns:
            The :class:`TaskValue` (mu = 1); ``error`` is ``e_p`` (m).
        """
        frame = task_frame(model, state)
        rows, e = np.empty((1, frame.n + 2)), np.empty(3)
        moving = self.target_velocity is not None
        sigma, ff = position_rows(frame.jacobians, gripper_position(frame, T_world_ee), self.target,
                                  self.target_velocity if moving else self.target, moving, rows, 0, e)
        return TaskValue(self.name, sigma, rows, e, None, ff)


def gripper_position(frame: TaskFrame, T_world_ee: ArrayLike | None) -> Array:
    """``o_e`` (3,): the measured one if ``T_world_ee`` is given, else the kinematic one of ``frame`` (m)."""
    if T_world_ee is None:
        return frame.p_ee
    return np.asarray(T_world_ee, dtype=float)[0:3, 3]


@numba.njit(cache=True)
def position_rows(G: Array, o_e: Array, target: Array, velocity: Array, moving: bool, out: Array, i: int,
                  e: Array) -> tuple[float, float]:
    """The scalar position task: ``e_p = o_e* - o_e`` into ``e`` (3,), its row ``[J_p, Jbar_p]`` into
    ``out[i]`` and ``(sigma_p, dsigma_dt)``.

    ``sigma_dot = -2 e_p^T o_e_dot (+ 2 e_p^T o_e*_dot)``: the gradient times the gripper rows of
    ``G`` (:attr:`TaskFrame.jacobians`); ``velocity`` is ``o_e*_dot``, read only if ``moving``.
    """
    ex, ey, ez = target[0] - o_e[0], target[1] - o_e[1], target[2] - o_e[2]
    e[0], e[1], e[2] = ex, ey, ez
    gx, gy, gz = -2.0 * ex, -2.0 * ey, -2.0 * ez
    for j in range(G.shape[1]):
        out[i, j] = gx * G[0, j] + gy * G[1, j] + gz * G[2, j]
    ff = 2.0 * (ex * velocity[0] + ey * velocity[1] + ez * velocity[2]) if moving else 0.0
    return ex * ex + ey * ey + ez * ez, ff
