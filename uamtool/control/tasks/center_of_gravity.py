"""Arm centre-of-gravity task, eqs. (32)-(39), corrected (docs/math.md S.2.4)."""

from __future__ import annotations

import numba
import numpy as np

from uamtool.control.tasks.base import TaskValue, task_frame
from uamtool.geometry import Array
from uamtool.model import UamModel, UamState

__all__ = ["CenterOfGravity", "cog_rows"]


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
        rows, e = np.empty((1, frame.n + 2)), np.empty(3)
        sigma = cog_rows(frame.jacobians, frame.points, rows, 0, e)
        return TaskValue(self.name, sigma, rows, e)


@numba.njit(cache=True)
def cog_rows(G: Array, V: Array, out: Array, i: int, e: Array) -> float:
    """The CoG task: ``e_g = -P_h r_g`` into ``e`` (3,), its row ``[J_g, Jbar_g]`` into ``out[i]`` and
    ``sigma_g = e_g^T e_g`` (``G``, ``V``: :attr:`TaskFrame.jacobians`, :attr:`TaskFrame.points`).

    ``sigma_dot = 2 e_g^T e_g_dot = -2 e_g^T r_g_dot`` (e_g has no z component): the gradient times
    the arm-CoG rows of ``G``; its omega_z entry ``2 (r_x r_y - r_y r_x)`` is identically 0.
    """
    rx, ry = V[0, 2], V[1, 2]
    e[0], e[1], e[2] = -rx, -ry, 0.0
    gx, gy = 2.0 * rx, 2.0 * ry
    for j in range(G.shape[1]):
        out[i, j] = gx * G[12, j] + gy * G[13, j]
    return rx * rx + ry * ry
