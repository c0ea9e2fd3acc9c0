"""3-D (vector) gripper position task, docs/math.md S.2.6 (not in the paper)."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.tasks.base import TaskValue, task_frame
from uamtool.control.tasks.gripper_position import gripper_position
from uamtool.geometry import Array
from uamtool.model import UamModel, UamState

__all__ = ["GripperPositionVector", "position_vector_rows"]


class GripperPositionVector:
    r"""Vector position task ``sigma = e_p`` (3 rows), recommended near convergence.

    ``e_p_dot = -o_b_dot + S(r_e) omega - J_qP q_dot + o_e*_dot``, so
    ``J = [-I_3, S(r_e) e_z, -J_qP]`` (3, n), ``Jbar = S(r_e) [e_x e_y]`` (3, 2) and
    ``dsigma_dt = o_e*_dot``. Drive it with the rate ``-(lambda/2) e_p`` so that ``||e_p||``
    has the time constant of the scalar task ``sigma_dot = -lambda sigma`` of eq. (7). It has no
    direction singularity at ``e_p = 0`` and fixes the tangential freedom of the scalar task
    (docs/math.md S.3.4-S.3.5). Verified in docs/math.md S.2.7 to 2e-10.

    Args:
        target: (3,) ``o_e*`` in the world (m).
        target_velocity: (3,) ``o_e*_dot`` (m/s).
    """

    name = "position_vector"

    def __init__(self, target: ArrayLike, target_velocity: ArrayLike | None = None) -> None:
        self.target = np.array(target, dtype=float).reshape(3)
        self.target_velocity = None if target_velocity is None else np.array(target_velocity, dtype=float).reshape(3)

    def evaluate(self, model: UamModel, state: UamState, T_world_ee: ArrayLike | None = None) -> TaskValue:
        """Evaluate; ``T_world_ee`` is an optional measured gripper pose (see GripperPosition)."""
        frame = task_frame(model, state)
        rows, e = np.empty((3, frame.n + 2)), np.empty(3)
        sigma = position_vector_rows(frame.jacobians, gripper_position(frame, T_world_ee), self.target, rows, 0, e)
        ff = np.zeros(3) if self.target_velocity is None else self.target_velocity.copy()
        return TaskValue(self.name, sigma, rows, e, e.copy(), ff)


@numba.njit(cache=True)
def position_vector_rows(G: Array, o_e: Array, target: Array, out: Array, i: int, e: Array) -> float:
    """The vector position task: ``e_p = o_e* - o_e`` into ``e`` (3,), its rows ``[J, Jbar]`` into
    ``out[i:i + 3]`` and ``e_p^T e_p``.

    ``e_p_dot = -o_e_dot + o_e*_dot``: minus the gripper rows of ``G`` (:attr:`TaskFrame.jacobians`).
    """
    for a in range(3):
        e[a] = target[a] - o_e[a]
        for j in range(G.shape[1]):
            out[i + a, j] = -G[a, j]
    return e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
