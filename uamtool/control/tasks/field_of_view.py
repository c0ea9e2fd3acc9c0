"""Camera field-of-view task on the normalised image plane, eqs. (26)-(31), corrected (docs/math.md S.2.3)."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.tasks.base import TaskValue, task_frame
from uamtool.errors import InputError
from uamtool.geometry import Array
from uamtool.model import UamModel, UamState

__all__ = ["MIN_DEPTH", "FieldOfView", "fov_rows"]

#: Depth (m) below which a point is treated as at this depth in the interaction matrix, so
#: that a point at or behind the image plane never produces inf/NaN.
MIN_DEPTH = 1e-3


class FieldOfView:
    r"""Keep the marker centroid near ``s_c*`` in the image: ``sigma_c = e_c^T e_c`` (eq. 27).

    ``p^c = R_c^T (p - o_c)`` is the observed point (the 3-D centroid of the markers from the
    pose estimate) in the camera optical frame, ``s_c = [x^c/z^c, y^c/z^c]`` (eq. 26) and
    ``e_c = s_c* - s_c`` (dimensionless). With the interaction matrices of eqs. (29)-(30),
    ``L_p = [[-1/z, 0, X/z], [0, -1/z, Y/z]]`` and
    ``L_o = [[XY, -(1+X^2), Y], [1+Y^2, -XY, -X]]``, the camera mount ``(t_bc, R_bc)``,
    ``R_c = R_b R_bc`` and the lever arm ``A_w = L_o R_c^T - L_p R_c^T S(R_b t_bc)``:

    * ``J_c = -2 e_c^T [L_p R_c^T, A_w e_z, O_(2 x nu)]`` (1, n),
    * ``Jbar_c = -2 e_c^T A_w [e_x e_y]`` (1, 2).

    Errata (docs/math.md S.2.3, S.7 items 4 and 13): eqs. (28) and (31) carry the wrong overall
    sign (ratio -1, divergent if used) and omit the lever-arm term
    ``-L_p R_c^T S(R_b t_bc)`` that the simulated 0.5 m camera offset needs. The paper's
    figures call this error e_s.

    Args:
        desired: ``s_c*`` on the normalised image plane; Section VI uses ``(0, -0.1)``.
    """

    name = "fov"

    def __init__(self, desired: ArrayLike = (0.0, -0.1)) -> None:
        self.desired = np.array(desired, dtype=float).reshape(2)
        self._dx, self._dy = (float(x) for x in self.desired)

    def evaluate(self, model: UamModel, state: UamState, p_cam_centroid: ArrayLike | None = None,
                 p_world_centroid: ArrayLike | None = None) -> TaskValue:
        """Evaluate the task for a static observed point.

        Args:
            model: the UAM (its camera mount ``T_body_cam``).
            state: the state.
            p_cam_centroid: (3,) the point in the optical frame of ``model.camera_pose(state)``
                (m), as measured.
            p_world_centroid: (3,) alternatively, the point in the world (m).

        Returns:
            The :class:`TaskValue` (mu = 1); ``error`` is ``e_c`` (2,).

        Raises:
            InputError: if neither or both points are given.
        """
        if (p_cam_centroid is None) == (p_world_centroid is None):
            raise InputError("FieldOfView.evaluate needs exactly one of p_cam_centroid or p_world_centroid")
        frame = task_frame(model, state)
        in_camera = p_cam_centroid is not None
        point = np.asarray(p_cam_centroid if in_camera else p_world_centroid, dtype=float).reshape(3)
        rows, e = np.empty((1, frame.n + 2)), np.empty(2)
        sigma = fov_rows(frame.jacobians, frame.points, point, in_camera, self._dx, self._dy, rows, 0, e)
        return TaskValue(self.name, sigma, rows, e)


@numba.njit(cache=True)
def fov_rows(G: Array, V: Array, point: Array, in_camera: bool, dx: float, dy: float, out: Array, i: int,
             e: Array) -> float:
    """The FoV task: ``e_c = s_c* - s_c`` into ``e`` (2,), its row ``[J_c, Jbar_c]`` into ``out[i]`` and
    ``sigma_c = e_c^T e_c``.

    ``point`` is ``p^c`` in the optical frame if ``in_camera``, else the point in the world;
    ``G``, ``V`` are :attr:`TaskFrame.jacobians` and :attr:`TaskFrame.points`; ``(dx, dy)`` is ``s_c*``.
    """
    if in_camera:
        px, py, pz = point[0], point[1], point[2]
    else:  # R_c^T (p - o_c), R_c = V[:, 6:9], o_c = V[:, 10]
        d0, d1, d2 = point[0] - V[0, 10], point[1] - V[1, 10], point[2] - V[2, 10]
        px = d0 * V[0, 6] + d1 * V[1, 6] + d2 * V[2, 6]
        py = d0 * V[0, 7] + d1 * V[1, 7] + d2 * V[2, 7]
        pz = d0 * V[0, 8] + d1 * V[1, 8] + d2 * V[2, 8]
    iz = 1.0 / max(pz, MIN_DEPTH)
    X, Y = px * iz, py * iz
    ex, ey = dx - X, dy - Y
    e[0], e[1] = ex, ey
    # sigma_dot = -2 e_c^T (L_p v_c + L_o omega_c) with the camera's twist in its own frame:
    # the gradient h = [-2 e_c^T L_p, -2 e_c^T L_o] rotated by R_c^T, times [o_c_dot; omega_c] of G
    h = (2.0 * ex * iz, 2.0 * ey * iz, -2.0 * iz * (ex * X + ey * Y),
         -2.0 * (ex * X * Y + ey * (1.0 + Y * Y)), 2.0 * (ex * (1.0 + X * X) + ey * X * Y), -2.0 * (ex * Y - ey * X))
    g = np.empty(6)
    for a in range(3):
        g[a] = h[0] * V[a, 6] + h[1] * V[a, 7] + h[2] * V[a, 8]
        g[3 + a] = h[3] * V[a, 6] + h[4] * V[a, 7] + h[5] * V[a, 8]
    for j in range(G.shape[1]):
        acc = 0.0
        for a in range(6):
            acc += g[a] * G[6 + a, j]
        out[i, j] = acc
    return ex * ex + ey * ey
