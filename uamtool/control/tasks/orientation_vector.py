"""3-D (vector) gripper orientation task, docs/math.md S.2.6 (not in the paper)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.tasks.base import TaskValue, task_frame
from uamtool.control.tasks.gripper_orientation import orientation_error
from uamtool.geometry import matrix_to_quat, skew
from uamtool.model import UamModel, UamState

__all__ = ["GripperOrientationVector"]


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
        err = orientation_error(model, state, self.q_target, T_world_ee)
        e, d = (-err.e_o, -err.delta_eta) if err.delta_eta < 0.0 else (err.e_o, err.delta_eta)
        M = skew(e)
        M *= -0.5
        M[0, 0] = M[1, 1] = M[2, 2] = -0.5 * d
        frame = task_frame(model, state)
        rows = M.dot(frame.J_ee[3:6])  # e_o_dot = M omega_e
        n = frame.n
        return TaskValue(self.name, float(e.dot(e)), e.copy(), rows[:, :n], rows[:, n:], e, np.zeros(3))
