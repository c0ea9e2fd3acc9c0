"""What every task returns, and the kinematic quantities tasks share at one state.

A task is a function ``sigma = f(x, t)`` of the state ``x = [o_b, rpy, q]`` (MATH.md S.1.2).
Its rate splits into the controlled velocities ``v = [o_b_dot (3), omega_z, q_dot (nu)]``
(n = 4 + nu), the uncontrolled roll/pitch rates ``varpi = [omega_x, omega_y]`` (world frame)
and the explicit time dependence of a moving target::

    sigma_dot = J v + Jbar varpi + dsigma_dt

:class:`TaskValue` carries ``sigma``, ``J`` (mu, n), ``Jbar`` (mu, 2), the raw error vector and
``dsigma_dt``. Every Jacobian is the corrected one of MATH.md S.2 and is checked against central
differences of the task function along ``UamState.derivative`` in ``tests/control``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from uamtool.geometry import Array, rpy_to_matrix
from uamtool.model import ArmKinematics, UamModel, UamState

__all__ = ["Task", "TaskFrame", "TaskValue", "task_frame"]


@dataclass(frozen=True, slots=True)
class TaskValue:
    """One evaluation of a task at a state.

    Attributes:
        name: the task's name (``"position"``, ``"orientation"``, ``"fov"``, ``"cog"``,
            ``"joint_limits"``, ``"joint_limit_3"``, ``"position_vector"``...).
        sigma: the scalar ``e^T e`` (``e^T Lambda_L e`` for joint limits): the task function of
            the paper for scalar tasks, the squared norm of ``value`` for the vector ones.
        value: (mu,) the task function whose rate ``J``/``Jbar`` give: ``[sigma]`` for a scalar
            task, the error vector itself for a vector (3-D) task (MATH.md S.2.6).
        J: (mu, n) Jacobian w.r.t. the controlled velocities ``v``.
        Jbar: (mu, 2) Jacobian w.r.t. the uncontrolled rates ``varpi`` (world frame).
        error: the raw error vector ``e`` (e_p (3,) m, e_o (3,), e_c (2,), e_g (3,) m,
            e_q (nu,) rad).
        dsigma_dt: (mu,) explicit time derivative of ``value`` from a moving target (the
            feed-forward of MATH.md S.3.8); zeros for a static target.
    """

    name: str
    sigma: float
    value: Array
    J: Array
    Jbar: Array
    error: Array
    dsigma_dt: Array

    @property
    def rows(self) -> int:
        """Task dimension mu."""
        return int(self.J.shape[0])

    @property
    def error_norm(self) -> float:
        """``||e||``."""
        return float(np.sqrt(self.error @ self.error))

    @property
    def sigma_tilde(self) -> Array:
        """``sigma* - value`` with ``sigma* = 0`` for every task of the paper, (mu,)."""
        return -self.value


class Task(Protocol):
    """A task of Section V: ``evaluate(model, state, **measurements) -> TaskValue``."""

    name: str

    def evaluate(self, model: UamModel, state: UamState, **measurements: object) -> TaskValue: ...


class TaskFrame(NamedTuple):
    """Quantities shared by all tasks at one state (computed once, see :func:`task_frame`).

    Attributes:
        R_world_body: (3, 3) ``R_b``.
        arm: the arm kinematics in B at q (``model.arm(q)``).
    """

    R_world_body: Array
    arm: ArmKinematics


_cache: dict[int, tuple[bytes, TaskFrame]] = {}


def task_frame(model: UamModel, state: UamState) -> TaskFrame:
    """``R_b`` and the arm kinematics at ``state``; the last result per model is cached.

    The cache key is the bytes of the whole state, so a mutated or different state never
    returns stale values.
    """
    key = state.rpy.tobytes() + state.q.tobytes()
    hit = _cache.get(id(model))
    if hit is not None and hit[0] == key and hit[1].arm is model.arm(state.q):
        return hit[1]
    frame = TaskFrame(rpy_to_matrix(state.rpy), model.arm(state.q))
    _cache[id(model)] = (key, frame)
    return frame


def zeros_rate(rows: int) -> Array:
    """A (rows,) zero feed-forward."""
    return np.zeros(rows)
