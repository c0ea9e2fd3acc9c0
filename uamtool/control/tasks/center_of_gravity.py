"""Arm centre-of-gravity task, eqs. (32)-(39), corrected (docs/math.md S.2.4)."""

from __future__ import annotations

import numpy as np

from uamtool.control.tasks.base import TaskValue, task_frame
from uamtool.model import UamModel, UamState

__all__ = ["CenterOfGravity"]


class CenterOfGravity:
    r"""Keep the arm CoG on the gravity line through the base: ``sigma_g = e_g^T e_g`` (eq. 32).

    ``p_g^b = (1/m) sum m_i p_gi^b`` (eq. 33), ``r_g = R_b p_g^b`` and
    ``e_g = ((p_g - o_b) . nu_z) nu_z - (p_g - o_b) = -P_h r_g`` with ``P_h = diag(1, 1, 0)``:
    minus the horizontal offset of the arm CoG from the vertical through O_b (m). With
    ``r_g_dot = -S(r_g) omega + R_b J_g^b q_dot``:

    * ``J_g = [O_(1x3), 2 e_g^T S(r_g) e_z, -2 e_g^T R_b J_g^b]`` (1, n); the omega_z entry is
      identically zero (yawing about the vertical through O_b keeps horizontal distances),
    * ``Jbar_g = 2 e_g^T S(r_g) [e_x e_y]`` (1, 2).

    ``J_g^b`` is the corrected CoG Jacobian of eqs. (35)-(37) (``model.arm(q).J_body_cog``).

    Errata (docs/math.md S.2.4, S.7 items 5-6): eq. (34) normalises by m instead of M_j, applying
    the normalisation twice with the M_j/m of (37), and drops the joint origin; eq. (38) has
    the wrong sign on the q_dot block (ratio -1). The omega blocks and eq. (39) are right.
    """

    name = "cog"

    def evaluate(self, model: UamModel, state: UamState) -> TaskValue:
        """Evaluate the task; ``error`` is ``e_g`` (3,) in m (z component 0)."""
        frame = task_frame(model, state)
        rx, ry, _ = frame.r_g.tolist()
        e = np.array([-rx, -ry, 0.0])
        # sigma_dot = 2 e_g^T e_g_dot = -2 e_g^T r_g_dot (e_g has no z component): the gradient
        # times [r_g_dot] of the frame; its omega_z entry 2 (r_x r_y - r_y r_x) is identically 0
        rows = np.array([2.0 * rx, 2.0 * ry, 0.0]).dot(frame.J_cog)
        sigma = rx * rx + ry * ry
        n = frame.n
        return TaskValue(self.name, sigma, np.array([sigma]), rows[None, :n], rows[None, n:], e, np.zeros(1))
