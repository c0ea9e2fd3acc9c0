"""Camera field-of-view task on the normalised image plane, eqs. (26)-(31), corrected (docs/math.md S.2.3)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.tasks.base import TaskValue, task_frame
from uamtool.errors import InputError
from uamtool.model import UamModel, UamState

__all__ = ["MIN_DEPTH", "FieldOfView"]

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
        R_c = frame.R_world_cam
        if p_cam_centroid is None:
            p = np.asarray(p_world_centroid, dtype=float) - frame.p_cam
            px, py, pz = p.dot(R_c).tolist()  # R_c^T (p - o_c)
        else:
            px, py, pz = np.asarray(p_cam_centroid, dtype=float).reshape(3).tolist()
        iz = 1.0 / max(pz, MIN_DEPTH)
        X, Y = px * iz, py * iz
        ex, ey = self._dx - X, self._dy - Y
        # sigma_dot = -2 e_c^T (L_p v_c + L_o omega_c) with the camera's twist in its own frame:
        # the gradient [-2 e_c^T L_p R_c^T, -2 e_c^T L_o R_c^T] times [o_c_dot; omega_c] of the frame
        h = np.array([[2.0 * ex * iz, 2.0 * ey * iz, -2.0 * iz * (ex * X + ey * Y)],
                      [-2.0 * (ex * X * Y + ey * (1.0 + Y * Y)), 2.0 * (ex * (1.0 + X * X) + ey * X * Y),
                       -2.0 * (ex * Y - ey * X)]])
        rows = h.dot(R_c.T).reshape(6).dot(frame.J_cam)
        sigma = ex * ex + ey * ey
        n = frame.n
        return TaskValue(self.name, sigma, np.array([sigma]), rows[None, :n], rows[None, n:], np.array([ex, ey]),
                         np.zeros(1))
