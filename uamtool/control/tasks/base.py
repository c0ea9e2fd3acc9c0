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

import math
from typing import NamedTuple, Protocol

import numpy as np

from uamtool.geometry import Array
from uamtool.model import ArmKinematics, UamModel, UamState

__all__ = ["Task", "TaskFrame", "TaskValue", "task_frame"]


class TaskValue(NamedTuple):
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
    """World-frame quantities shared by all tasks at one state (computed once, see :func:`task_frame`).

    They come from two products, ``R_b [J_P^b; J_O^b; J_g^b]`` (batched) and
    ``R_b [R_e^b, o_e^b, p_g^b, t_bc, R_bc]``.

    Attributes:
        R_world_body: (3, 3) ``R_b``.
        arm: the arm kinematics in B at q (``model.arm(q)``).
        J_qP: (3, nu) ``R_b J_P^b`` (eq. 20).
        J_qO: (3, nu) ``R_b J_O^b``.
        J_g: (3, nu) ``R_b J_g^b``.
        r_e: (3,) ``R_b o_e^b``, the gripper relative to O_b in the world (m).
        r_g: (3,) ``R_b p_g^b``, the arm CoG relative to O_b in the world (m).
        t_cam: (3,) ``R_b t_bc``, the camera relative to O_b in the world (m).
        R_world_ee: (3, 3) ``R_b R_e^b`` (kinematic gripper orientation).
        R_world_cam: (3, 3) ``R_c = R_b R_bc``.
        arm_blocks: (9, nu) ``[J_qP; J_qO; J_g]`` stacked (the three above are views of it).
        vectors: (3, 9) ``[R_world_ee | r_e | r_g | t_cam | R_world_cam]`` (the others are views).
    """

    R_world_body: Array
    arm: ArmKinematics
    J_qP: Array
    J_qO: Array
    J_g: Array
    r_e: Array
    r_g: Array
    t_cam: Array
    R_world_ee: Array
    R_world_cam: Array
    arm_blocks: Array
    vectors: Array


_cache: dict[int, tuple[bytes, TaskFrame]] = {}
_camera_block: dict[int, tuple[object, Array]] = {}


def task_frame(model: UamModel, state: UamState) -> TaskFrame:
    """The :class:`TaskFrame` at ``state``; the last result per model is cached.

    The cache key is the bytes of the attitude and joints (the only state entries it depends on)
    and the identity of the model's arm-kinematics result, so a different or mutated state never
    returns stale values.
    """
    key = state.rpy.tobytes() + state.q.tobytes()
    arm = model.arm(state.q)
    hit = _cache.get(id(model))
    if hit is not None and hit[0] == key and hit[1].arm is arm:
        return hit[1]
    nu = arm.J_body_ee.shape[1]
    desc = model.description
    cam_hit = _camera_block.get(id(desc))
    if cam_hit is None or cam_hit[0] is not desc:
        T_bc = desc.camera.T_body_cam
        if len(_camera_block) > 32:
            _camera_block.clear()
        cam_hit = _camera_block[id(desc)] = (desc, np.ascontiguousarray(np.c_[T_bc[0:3, 3:4], T_bc[0:3, 0:3]]))
    cam = cam_hit[1]
    phi, theta, psi = state.rpy.tolist()
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    R = np.array([[cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
                  [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
                  [-st, ct * sf, ct * cf]])  # rpy_to_matrix, inlined
    # arm blocks: R @ [J_P^b; J_O^b; J_g^b] as one batched product, viewed as (9, nu)
    arm_blocks = (R @ np.concatenate((arm.J_body_ee, arm.J_body_cog)).reshape(3, 3, nu)).reshape(9, nu)
    # vectors and rotations: R @ [R_e^b, o_e^b | p_g^b | t_bc, R_bc]
    V = R @ np.concatenate((arm.T_body_ee[0:3], arm.p_body_cog[:, None], cam), axis=1)
    if len(_cache) > 32:
        _cache.clear()
    frame = TaskFrame(R, arm, arm_blocks[0:3], arm_blocks[3:6], arm_blocks[6:9], V[:, 3], V[:, 4], V[:, 5],
                      V[:, 0:3], V[:, 6:9], arm_blocks, V)
    _cache[id(model)] = (key, frame)
    return frame
