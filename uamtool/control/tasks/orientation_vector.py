"""3-D (vector) gripper orientation task, docs/math.md S.2.6 (not in the paper)."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.tasks.base import TaskValue, task_frame
from uamtool.control.tasks.gripper_orientation import gripper_rotation, quaternion_error
from uamtool.geometry import Array, matrix_to_quat
from uamtool.model import UamModel, UamState

__all__ = ["GripperOrientationVector", "orientation_vector_rows"]


class GripperOrientationVector:
    r"""Vector orientation task ``sigma = e_o`` (3 rows, hemisphere-fixed: ``delta_eta >= 0``).

    With ``M = -1/2 (delta_eta I_3 + S(e_o))`` (docs/math.md S.2.2/S.2.6),
    ``J = [O_3, M e_z, M J_qO]`` (3, n) and ``Jbar = M [e_x e_y]`` (3, 2). Drive it with the
    rate ``-(lambda/2) e_o``. The flip rule "if delta_eta < 0 then (e_o, delta_eta) <-
    (-e_o, -delta_eta)" picks the shortest rotation; M flips with it, so the rate stays exact.

    Args:
        target: (3, 3) desired gripper orientation ``R_e*`` (world).
    """

    name = "orientation_vector"

    def __init__(self, target: ArrayLike) -> None:
        self.target = np.array(target, dtype=float).reshape(3, 3)
        self.q_target = matrix_to_quat(self.target)

    def evaluate(self, model: UamModel, state: UamState, T_world_ee: ArrayLike | None = None) -> TaskValue:
        """Evaluate; ``T_world_ee`` is an optional measured gripper pose (Section V-A)."""
        frame = task_frame(model, state)
        rows, e = np.empty((3, frame.n + 2)), np.empty(3)
        sigma = orientation_vector_rows(frame.jacobians, gripper_rotation(frame, T_world_ee), self.q_target, rows, 0, e)
        return TaskValue(self.name, sigma, rows, e, e.copy(), np.zeros(3))


@numba.njit(cache=True)
def orientation_vector_rows(G: Array, R_e: Array, q_target: Array, out: Array, i: int, e: Array) -> float:
    """The vector orientation task: ``e_o`` hemisphere-fixed into ``e`` (3,), its rows ``[J, Jbar]``
    into ``out[i:i + 3]`` and ``e_o^T e_o``.

    ``e_o_dot = M omega_e`` with ``M = -1/2 (delta_eta I_3 + S(e_o))``: M times the gripper's
    angular rows of ``G`` (:attr:`TaskFrame.jacobians`).
    """
    x, y, z, d = quaternion_error(R_e, q_target)
    if d < 0.0:
        x, y, z, d = -x, -y, -z, -d
    e[0], e[1], e[2] = x, y, z
    h = -0.5 * d
    M = ((h, 0.5 * z, -0.5 * y), (-0.5 * z, h, 0.5 * x), (0.5 * y, -0.5 * x, h))  # -1/2 (d I + S(e_o))
    for a in range(3):
        ma, mb, mc = M[a]
        for j in range(G.shape[1]):
            out[i + a, j] = ma * G[3, j] + mb * G[4, j] + mc * G[5, j]
    return x * x + y * y + z * z
