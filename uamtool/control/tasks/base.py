"""What every task returns, and the kinematic quantities tasks share at one state.

A task is a function ``sigma = f(x, t)`` of the state ``x = [o_b, rpy, q]`` (docs/math.md S.1.2).
Its rate splits into the controlled velocities ``v = [o_b_dot (3), omega_z, q_dot (nu)]``
(n = 4 + nu), the uncontrolled roll/pitch rates ``varpi = [omega_x, omega_y]`` (world frame)
and the explicit time dependence of a moving target::

    sigma_dot = J v + Jbar varpi + dsigma_dt

:class:`TaskValue` carries ``sigma``, the rows ``jacobian = [J | Jbar]`` (mu, n + 2) in one
buffer, the raw error vector and ``dsigma_dt``; ``J``, ``Jbar`` and, for a scalar task,
``value = [sigma]`` are made from them on access, so that :meth:`Level.of
<uamtool.control.law.Level.of>` and :func:`~uamtool.control.law.solve_priority` compose tasks
without new arrays per task. Every task computes its rows as its gradient times a Jacobian of
:class:`TaskFrame` (the gripper, the camera, the arm CoG), which :func:`task_frame` builds once
per state from Pinocchio's arm Jacobians (the products are compiled with numba). Each task's
formula is written once, as a compiled (numba) function of plain arrays in its module
(``position_rows``, ``orientation_rows``, ``fov_rows``, ...): the task class's ``evaluate`` calls
it, and so does the controller's compiled stack. Every Jacobian is the corrected one of
docs/math.md S.2 and is checked against central differences of the task function along
``UamState.derivative`` in ``tests/control``.
"""

from __future__ import annotations

import weakref
from typing import Protocol

import numba
import numpy as np

from uamtool.geometry import Array, fill_rpy_matrix, shepperd
from uamtool.model import ArmKinematics, UamModel, UamState

__all__ = ["Task", "TaskFrame", "TaskValue", "compose_frame", "frame_arrays", "quaternion_of", "task_frame"]

#: :func:`uamtool.geometry.shepperd` compiled (numba): ``(w, x, y, z)`` of the nine entries of a rotation.
quaternion_of = numba.njit(cache=True)(shepperd)


class TaskValue:
    """One evaluation of a task at a state (read-only by convention).

    The task's compiled row function fills ``jacobian`` = ``[J | Jbar]`` (mu, n + 2) in one
    buffer; ``J`` and ``Jbar`` are views of it, and ``value`` / ``dsigma_dt`` of a scalar task are
    made from the floats ``sigma`` / ``feedforward`` on first access. :meth:`Level.of
    <uamtool.control.law.Level.of>` and :func:`~uamtool.control.law.solve_priority` read
    ``jacobian``, ``sigma`` and ``feedforward`` directly, so composing tasks allocates no
    per-task arrays beyond this buffer and ``error``.

    Attributes:
        name: the task's name (``"position"``, ``"orientation"``, ``"fov"``, ``"cog"``,
            ``"joint_limits"``, ``"joint_limit_3"``, ``"position_vector"``...).
        sigma: the scalar ``e^T e`` (``e^T Lambda_L e`` for joint limits): the task function of
            the paper for scalar tasks, the squared norm of ``value`` for the vector ones.
        jacobian: (mu, n + 2) ``[J | Jbar]``, the Jacobian of ``value`` w.r.t. ``[v; varpi]``.
        error: the raw error vector ``e`` (e_p (3,) m, e_o (3,), e_c (2,), e_g (3,) m,
            e_q (nu,) rad).
        feedforward: ``dsigma_dt`` as a float for a scalar task, as the (mu,) array otherwise.
        scalar: True for a scalar task (mu = 1, ``value == [sigma]``).

    Args:
        name, sigma, jacobian, error: the attributes (``jacobian`` a C-contiguous float array).
        value: (mu,) the task function of a vector task; None for a scalar task (``[sigma]``).
        dsigma_dt: the explicit time derivative of ``value`` (docs/math.md S.3.8): a float for a
            scalar task, (mu,) for a vector one.
    """

    __slots__ = ("_J", "_Jbar", "_dsigma_dt", "_value", "error", "feedforward", "jacobian", "name", "scalar", "sigma")

    def __init__(self, name: str, sigma: float, jacobian: Array, error: Array, value: Array | None = None,
                 dsigma_dt: float | Array = 0.0) -> None:
        self.name = name
        self.sigma = sigma
        self.jacobian = jacobian
        self.error = error
        self.scalar = value is None
        self._value = value
        self.feedforward = dsigma_dt
        self._J = self._Jbar = self._dsigma_dt = None

    @property
    def value(self) -> Array:
        """(mu,) the task function whose rate ``J``/``Jbar`` give: ``[sigma]`` for a scalar task, the
        error vector itself for a vector (3-D) task (docs/math.md S.2.6)."""
        if self._value is None:
            self._value = np.array([self.sigma])
        return self._value

    @property
    def J(self) -> Array:
        """(mu, n) Jacobian w.r.t. the controlled velocities ``v`` (a view of ``jacobian``)."""
        if self._J is None:
            self._J = self.jacobian[:, :self.jacobian.shape[1] - 2]
        return self._J

    @property
    def Jbar(self) -> Array:
        """(mu, 2) Jacobian w.r.t. the uncontrolled rates ``varpi`` (world frame; a view of ``jacobian``)."""
        if self._Jbar is None:
            self._Jbar = self.jacobian[:, self.jacobian.shape[1] - 2:]
        return self._Jbar

    @property
    def dsigma_dt(self) -> Array:
        """(mu,) explicit time derivative of ``value`` from a moving target (the feed-forward of
        docs/math.md S.3.8); zeros for a static target."""
        if self._dsigma_dt is None:
            ff = self.feedforward
            self._dsigma_dt = np.array([ff]) if self.scalar else ff
        return self._dsigma_dt

    @property
    def rows(self) -> int:
        """Task dimension mu."""
        return int(self.jacobian.shape[0])

    @property
    def error_norm(self) -> float:
        """``||e||``."""
        return float(np.sqrt(self.error @ self.error))

    @property
    def sigma_tilde(self) -> Array:
        """``sigma* - value`` with ``sigma* = 0`` for every task of the paper, (mu,)."""
        return -self.value

    def __repr__(self) -> str:
        return (f"TaskValue(name={self.name!r}, sigma={self.sigma!r}, value={self.value!r}, J={self.J!r}, "
                f"Jbar={self.Jbar!r}, error={self.error!r}, dsigma_dt={self.dsigma_dt!r})")


class Task(Protocol):
    """A task of Section V: ``evaluate(model, state, **measurements) -> TaskValue``."""

    name: str

    def evaluate(self, model: UamModel, state: UamState, **measurements: object) -> TaskValue: ...


class TaskFrame:
    """World-frame kinematics shared by all tasks at one state (see :func:`task_frame`).

    The Jacobians map ``[v; varpi]`` (n + 2) to world-frame rates, with the base blocks of
    docs/math.md S.2.1: a point at ``r`` from O_b moves as ``o_b_dot + omega x r + R_b J^b q_dot``
    and a body of the arm turns at ``omega + R_b J_O^b q_dot``, ``omega = [varpi; omega_z]``.

    The vectors, rotations and blocks are views of ``points`` and ``jacobians``, made on access.

    Attributes:
        n: the number of controlled velocities, ``4 + nu``.
        R_world_body: (3, 3) ``R_b``.
        arm: the arm kinematics in B at q (``model.arm(q)``, Pinocchio).
        p_ee: (3,) ``o_e = o_b + r_e``, the gripper in the world (m).
        r_e: (3,) ``R_b o_e^b``, the gripper relative to O_b in the world (m).
        R_world_ee: (3, 3) ``R_b R_e^b`` (kinematic gripper orientation).
        t_cam: (3,) ``R_b t_bc``, the camera relative to O_b in the world (m).
        p_cam: (3,) ``o_c = o_b + R_b t_bc``, the camera in the world (m).
        R_world_cam: (3, 3) ``R_c = R_b R_bc``.
        r_g: (3,) ``R_b p_g^b``, the arm CoG relative to O_b in the world (m).
        J_ee: (6, n + 2) ``[o_e_dot; omega_e]`` of the gripper.
        J_cam: (6, n + 2) ``[o_c_dot; omega_c]`` of the camera (no q_dot columns).
        J_cog: (3, n + 2) ``r_g_dot``, the arm CoG relative to O_b (no o_b_dot columns).
        J_qO: (3, nu) ``R_b J_O^b`` (eq. 20), a view of ``J_ee``.
        jacobians: (15, n + 2) ``[J_ee; J_cam; J_cog]`` (the others are views of it).
        points: (3, 11) ``[r_e | t_cam | r_g | R_world_ee | R_world_cam | p_ee | p_cam]`` (the vectors
            and rotations above are views of it); with ``jacobians``, what the compiled task rows read.
    """

    __slots__ = ("R_world_body", "arm", "jacobians", "n", "points")

    def __init__(self, n: int, R_world_body: Array, arm: ArmKinematics, jacobians: Array, points: Array) -> None:
        self.n, self.R_world_body, self.arm, self.jacobians, self.points = n, R_world_body, arm, jacobians, points

    @property
    def p_ee(self) -> Array:
        return self.points[:, 9]

    @property
    def r_e(self) -> Array:
        return self.points[:, 0]

    @property
    def R_world_ee(self) -> Array:
        return self.points[:, 3:6]

    @property
    def t_cam(self) -> Array:
        return self.points[:, 1]

    @property
    def p_cam(self) -> Array:
        return self.points[:, 10]

    @property
    def R_world_cam(self) -> Array:
        return self.points[:, 6:9]

    @property
    def r_g(self) -> Array:
        return self.points[:, 2]

    @property
    def J_ee(self) -> Array:
        return self.jacobians[0:6]

    @property
    def J_cam(self) -> Array:
        return self.jacobians[6:12]

    @property
    def J_cog(self) -> Array:
        return self.jacobians[12:15]

    @property
    def J_qO(self) -> Array:
        return self.jacobians[3:6, 4:self.n]


class _Constants:
    """Per-model constants of :func:`task_frame`, and its last result (``key``, ``frame``)."""

    __slots__ = ("description", "frame", "key", "model", "mount", "n", "template")

    def __init__(self, model: weakref.ref[UamModel], description: object, template: Array, mount: Array) -> None:
        self.model = model
        self.description = description
        self.template = template  # (15, n + 2): the identity blocks of o_b_dot and omega
        self.n = template.shape[1] - 2
        self.mount = mount  # (3, 4): [t_bc | R_bc]
        self.key: bytes | None = None
        self.frame: TaskFrame | None = None


_frames: dict[int, _Constants] = {}  # by id(model); an entry holds a weak reference to its model


_last: list[_Constants | None] = [None]  # the entry of the model asked for last (most calls ask for it again)


def _constants(model: UamModel) -> _Constants:
    """The template and camera mount of ``model`` (rebuilt if its description was replaced)."""
    hit = _last[0]
    desc = model.description
    if hit is not None and hit.description is desc and hit.model() is model:
        return hit
    hit = _frames.get(id(model))
    if hit is None or hit.model() is not model or hit.description is not desc:
        n = model.n_controlled
        G = np.zeros((15, n + 2))
        G[0:3, 0:3] = G[6:9, 0:3] = np.eye(3)  # o_b_dot moves the gripper and the camera
        for a in (3, 9):  # omega = [varpi_x, varpi_y, omega_z] turns the gripper and the camera
            G[a, n], G[a + 1, n + 1], G[a + 2, 3] = 1.0, 1.0, 1.0
        T_bc = desc.camera.T_body_cam
        hit = _Constants(weakref.ref(model), desc, G, np.ascontiguousarray(np.c_[T_bc[0:3, 3:4], T_bc[0:3, 0:3]]))
        for k in [k for k, c in _frames.items() if c.model() is None]:  # vehicles that are gone
            del _frames[k]
        _frames[id(model)] = hit
    _last[0] = hit
    return hit


def task_frame(model: UamModel, state: UamState) -> TaskFrame:
    """The :class:`TaskFrame` at ``state``; the last result per model is cached.

    The cache key is the bytes of the state, so a different or mutated state never returns stale
    values.
    """
    const = _last[0]
    if const is None or const.description is not model.description or const.model() is not model:
        const = _constants(model)
    position, rpy, q = state.position, state.rpy, state.q
    key = position.tobytes() + rpy.tobytes() + q.tobytes()
    if const.key == key:
        return const.frame  # type: ignore[return-value]
    arm = model.arm(q)
    R, G, V = np.empty((3, 3)), const.template.copy(), np.empty((3, 11))
    compose_frame(rpy, position, arm.J_body_ee, arm.J_body_cog, arm.T_body_ee, arm.p_body_cog, const.mount, R, G, V)
    frame = TaskFrame(const.n, R, arm, G, V)
    const.key, const.frame = key, frame
    return frame


def frame_arrays(model: UamModel) -> tuple[Array, Array, Array, Array]:
    """New work arrays of :func:`compose_frame` for ``model``: ``R`` (3, 3), ``G`` (15, n + 2) with the
    identity blocks of ``o_b_dot`` and ``omega`` already in place (:func:`compose_frame` never writes
    them), ``V`` (3, 11), and the camera mount ``[t_bc | R_bc]`` (3, 4) it reads (shared, read it only).

    For a caller that keeps its own buffers across states (the controller); :func:`task_frame`
    makes new ones per state.
    """
    const = _constants(model)
    return np.empty((3, 3)), const.template.copy(), np.empty((3, 11)), const.mount


_rpy_matrix = numba.njit(cache=True)(fill_rpy_matrix)  # geometry's source, compiled


@numba.njit(cache=True)
def compose_frame(rpy: Array, o_b: Array, J_ee: Array, J_cog: Array, T_ee: Array, p_cog: Array, mount: Array,
                  R: Array, G: Array, V: Array) -> None:
    """Fill ``R = R_b`` from ``rpy``, ``G`` (15, n + 2), the world-frame Jacobians of :class:`TaskFrame`
    (it holds the identity blocks already), and ``V = [R_b [o_e^b | t_bc | p_g^b | R_e^b | R_bc] | o_e | o_c]``
    (3, 11).

    The arm quantities are Pinocchio's, in B (``J_ee = [J_P^b; J_O^b]``). The outputs are arguments
    because returning new arrays from compiled code costs more than the work.
    """
    _rpy_matrix(rpy[0], rpy[1], rpy[2], R)
    nu = J_ee.shape[1]
    n = 4 + nu
    for a in range(3):  # loops, not matmul: a BLAS call costs more than these products
        r0, r1, r2 = R[a, 0], R[a, 1], R[a, 2]
        V[a, 0] = r0 * T_ee[0, 3] + r1 * T_ee[1, 3] + r2 * T_ee[2, 3]  # R_b o_e^b
        V[a, 1] = r0 * mount[0, 0] + r1 * mount[1, 0] + r2 * mount[2, 0]  # R_b t_bc
        V[a, 2] = r0 * p_cog[0] + r1 * p_cog[1] + r2 * p_cog[2]  # R_b p_g^b
        for b in range(3):
            V[a, 3 + b] = r0 * T_ee[0, b] + r1 * T_ee[1, b] + r2 * T_ee[2, b]  # R_b R_e^b
            V[a, 6 + b] = r0 * mount[0, 1 + b] + r1 * mount[1, 1 + b] + r2 * mount[2, 1 + b]  # R_b R_bc
        V[a, 9] = o_b[a] + V[a, 0]  # the gripper and the camera in the world
        V[a, 10] = o_b[a] + V[a, 1]
        # q_dot columns: R_b J_P^b (gripper), R_b J_O^b (its rotation), R_b J_g^b (arm CoG), eq. (20)
        for j in range(nu):
            G[a, 4 + j] = r0 * J_ee[0, j] + r1 * J_ee[1, j] + r2 * J_ee[2, j]
            G[3 + a, 4 + j] = r0 * J_ee[3, j] + r1 * J_ee[4, j] + r2 * J_ee[5, j]
            G[12 + a, 4 + j] = r0 * J_cog[0, j] + r1 * J_cog[1, j] + r2 * J_cog[2, j]
    # omega columns of a point at r from O_b: omega x r, i.e. e_x x r = (0, -r_z, r_y),
    # e_y x r = (r_z, 0, -r_x), e_z x r = (-r_y, r_x, 0); omega_x is column n, omega_y n+1, omega_z 3
    for a, p in ((0, 0), (6, 1), (12, 2)):  # the gripper, the camera, the arm CoG
        rx, ry, rz = V[0, p], V[1, p], V[2, p]
        G[a + 1, n], G[a + 2, n] = -rz, ry
        G[a, n + 1], G[a + 2, n + 1] = rz, -rx
        G[a, 3], G[a + 1, 3] = -ry, rx
