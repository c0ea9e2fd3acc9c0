"""The controller the simulator and the log replay call once per camera frame.

It owns every piece of state of the control core between frames (mission phase, hysteresis,
joint-limit promotion, main-task form, the transition of eq. (17), the last object pose) and
nothing else: no clock, no I/O. Feed it the same inputs and it returns the same outputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.config import ControllerConfig
from uamtool.control.hysteresis import Hysteresis
from uamtool.control.law import PriorityResult, robust_law, solve_stacked, weight_scale
from uamtool.control.output import ControlOutput
from uamtool.control.phases import DONE, MissionPhases, PhaseTarget
from uamtool.control.stack import StackLayout, TaskStackManager
from uamtool.control.tasks import GripperOrientation, GripperPosition
from uamtool.control.tasks.base import compose_frame, frame_arrays, quaternion_of
from uamtool.control.tasks.center_of_gravity import cog_rows
from uamtool.control.tasks.field_of_view import fov_rows
from uamtool.control.tasks.gripper_orientation import orientation_rows
from uamtool.control.tasks.gripper_position import position_rows
from uamtool.control.tasks.joint_limits import joint_distances, joint_limit_terms, joint_limits_rows
from uamtool.control.tasks.orientation_vector import orientation_vector_rows
from uamtool.control.tasks.position_vector import position_vector_rows
from uamtool.control.transition import SmoothTransition
from uamtool.errors import InputError
from uamtool.geometry import Array
from uamtool.model import UamModel, UamState

__all__ = ["Controller"]

_NAN3 = np.full(3, np.nan)
_NAN3.flags.writeable = False
_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


#: Rows of the controller's task buffer (:func:`_task_rows`): the scalar tasks, the vector forms of
#: the main task and one joint-limit component per joint (``_JOINT + k``).
_POSITION, _ORIENTATION, _FOV, _COG, _LIMITS, _POSITION_VECTOR, _ORIENTATION_VECTOR, _JOINT = 0, 1, 2, 3, 4, 5, 8, 11
#: The buffer row of each scalar level name (the main task and the joint components apart).
_SLOT = {"fov": _FOV, "cog": _COG, "joint_limits": _LIMITS}


class _Evaluation(NamedTuple):
    """The tasks evaluated at one state (their rows are in the controller's buffers), and the error
    norms the output reports (docs/math.md S.2).

    The gripper norms are NaN without a target, ``e_s_norm`` without a marker centroid
    (``has_fov`` False). ``e_o_deg`` is ``theta~ = 2 asin(||e_o||)`` (``e_o`` is hemisphere-fixed,
    ``delta_eta >= 0``). ``velocity`` is the target's (3,) ``o_e*_dot``; ``sigma_p``, ``sigma_o`` the
    scalar main-task values.
    """

    has_fov: bool
    d: Array
    velocity: Array
    sigma_p: float
    sigma_o: float
    e_p_norm: float
    e_o_norm: float
    e_o_deg: float
    e_s_norm: float
    e_g_norm: float


class _Plan(NamedTuple):
    """How a stack (level names, main-task form) maps to the task buffer: rows ``idx`` in stack order,
    rows per level (a list and an array), the level names, the stack identity (levels and form),
    the task names joined with commas and as a list, the row names, the keep flags (all True), the
    dead-zone keep flags (a buffer: the scalar main rows are set per step) and the indices of the scalar
    main rows (-1 in the vector form)."""

    idx: Array
    sizes: list[int]
    size_array: Array
    level_names: list[str]
    identity: tuple[str, ...]
    label: str
    task_names: list[str]
    rows: list[str]
    keep: Array
    dead_zone: Array
    i_p: int
    i_o: int


@numba.njit(cache=True)
def _task_rows(rpy: Array, o_b: Array, J_ee: Array, J_cog: Array, T_ee: Array, p_cog: Array, mount: Array, R: Array,
               G: Array, V: Array, q: Array, o_e: Array, R_e: Array, target: Array, velocity: Array,
               R_target: Array, point: Array, has_fov: bool, dx: float, dy: float, mid: Array, weights: Array,
               low: Array, high: Array, out: Array, sig: Array, err: Array, d: Array) -> None:
    """The task frame (:func:`~uamtool.control.tasks.base.compose_frame` of the arm quantities into
    ``R``, ``G``, ``V``, as :func:`~uamtool.control.tasks.task_frame` makes it) and then every task
    the controller can stack, by the task modules' row functions, into the buffer rows of
    ``_POSITION``.. ``_JOINT + k``: ``out`` (rows, n + 2) ``[J, Jbar]``, ``sig`` the scalar values
    (the position feed-forward in ``sig[_POSITION_VECTOR]``), ``err`` ``[e_p (3), e_o (3), ...]``
    and the joint distances ``d``. ``o_e``, ``R_e`` and ``point`` may be views of ``V``. The orientation
    rows take the quaternion of ``R_target`` (:func:`~uamtool.control.tasks.base.quaternion_of`, the
    compiled :func:`~uamtool.geometry.shepperd` that :class:`GripperOrientation` takes it with).

    ``weights`` is ``diag Lambda_L`` of the whole joint-limit task (all joints); the joint
    components are the task with the other joints' weights zeroed.
    """
    compose_frame(rpy, o_b, J_ee, J_cog, T_ee, p_cog, mount, R, G, V)
    q_target = np.empty(4)
    q_target[0], q_target[1], q_target[2], q_target[3] = quaternion_of(
        R_target[0, 0], R_target[0, 1], R_target[0, 2], R_target[1, 0], R_target[1, 1], R_target[1, 2], R_target[2, 0],
        R_target[2, 1], R_target[2, 2])
    nu = q.shape[0]
    sig[_POSITION], sig[_POSITION_VECTOR] = position_rows(G, o_e, target, velocity, True, out, _POSITION, err[0:3])
    sig[_ORIENTATION] = orientation_rows(G, R_e, q_target, out, _ORIENTATION, err[3:6])
    scratch = np.empty(max(nu, 3))
    position_vector_rows(G, o_e, target, out, _POSITION_VECTOR, scratch)
    orientation_vector_rows(G, R_e, q_target, out, _ORIENTATION_VECTOR, scratch)
    sig[_FOV] = fov_rows(G, V, point, False, dx, dy, out, _FOV, scratch) if has_fov else math.nan
    sig[_COG] = cog_rows(G, V, out, _COG, scratch)
    sig[_LIMITS] = joint_limits_rows(q, mid, weights, out, _LIMITS, scratch)
    one = np.zeros(nu)
    for k in range(nu):
        one[k] = weights[k]
        sig[_JOINT + k] = joint_limits_rows(q, mid, one, out, _JOINT + k, scratch)
        one[k] = 0.0
    joint_distances(q, low, high, d)


@numba.njit(cache=True)
def _gather(out: Array, sig: Array, err: Array, velocity: Array, gains: Array, e_p: float, idx: Array, J: Array,
            Jb: Array, rate: Array) -> None:
    """The rows ``idx`` of the task buffer into ``J`` (m, n), ``Jb`` (m, 2) and their requested rates
    ``rate`` (m,): ``-lambda sigma`` (scalar), ``-(lambda/2) e`` (vector), with the cruise saturation
    and the feed-forward of docs/math.md S.3.8.

    ``gains`` is ``(lambda_p, lambda_o, lambda_fov, lambda_cog, lambda_joint_limits,
    lambda_joint_extract, v_cruise)``.
    """
    n = J.shape[1]
    gp, go, vc = gains[0], gains[1], gains[6]
    k_vec = 0.5 * gp
    if k_vec * e_p > vc:
        k_vec = vc / e_p
    for a in range(idx.shape[0]):
        i = idx[a]
        J[a] = out[i, 0:n]
        Jb[a, 0], Jb[a, 1] = out[i, n], out[i, n + 1]
        if i == _POSITION:
            rate[a] = -min(gp * sig[i], 2.0 * vc * e_p) - sig[_POSITION_VECTOR]
        elif i == _ORIENTATION:
            rate[a] = -go * sig[i]
        elif i < _POSITION_VECTOR:  # fov, cog, joint_limits
            rate[a] = -gains[i] * sig[i]
        elif i < _ORIENTATION_VECTOR:
            rate[a] = -k_vec * err[i - _POSITION_VECTOR] - velocity[i - _POSITION_VECTOR]
        elif i < _JOINT:
            rate[a] = -0.5 * go * err[3 + i - _ORIENTATION_VECTOR]
        else:
            rate[a] = -gains[5] * sig[i]


@numba.njit(cache=True)
def _gather_solve(out: Array, sig: Array, err: Array, velocity: Array, gains: Array, e_p: float, idx: Array,
                  sizes: Array, keep: Array, scale: Array, w: Array, ss: bool, ncomp: int, clamp: float, eps: float,
                  dmax: float, rtol: float, J: Array, Jb: Array, rate: Array, v: Array, info: Array) -> None:
    """:func:`_gather` and then the robust law (:func:`~uamtool.control.law.robust_law`) in one compiled call."""
    _gather(out, sig, err, velocity, gains, e_p, idx, J, Jb, rate)
    robust_law(J, Jb, rate, sizes, keep, scale, w, ss, ncomp, clamp, eps, dmax, rtol, v, info)


class Controller:
    r"""Hybrid visual servoing with hierarchical task composition: one call per camera frame.

    Per step it (1) takes the measured object pose and derives the final gripper pose
    ``T_world_obj @ T_obj_grasp``; (2) runs the mission phases (approach to the pre-grasp pose
    ``offset`` m above it, then a timed linear descent with feed-forward, then done at
    1 cm / 1 deg); (3) evaluates the tasks (gripper position and orientation, FoV on the
    marker centroid, arm CoG, joint limits, joint distances); (4) runs the stack state machines
    (FoV/CoG hysteresis, joint-limit promotion, the scalar/vector form of the main task);
    (5) solves the task-priority law (eqs. 13-16, robust regularisation by default) with the
    cruise saturation in task space and the roll/pitch compensation of the main task;
    (6) smooths every change of stack identity with eq. (17); (7) applies the safety limits.

    Inputs are the state the driver measures: ``state`` (base pose from motion capture or
    odometry, joint positions), ``varpi`` (world-frame roll/pitch rates from the IMU:
    ``(R_b omega_body)[0:2]``), and the vision outputs. All frames as docs/conventions.md.

    When ``T_world_obj`` is None (marker lost, estimator failed) the controller **holds**: the
    command decays smoothly to zero (hover, arm still) with eq. (17), the phase and the
    trajectory time are frozen, ``ControlOutput.hold`` is True and ``status`` says why; errors
    are still reported against the last known target. It resumes, again through (17), on the
    first frame with a pose. Without ``p_world_centroid`` the FoV task is left out of the stack
    for that frame (its hysteresis state is kept) and ``e_s_norm`` is NaN.

    Driver contract:

    * Call :meth:`step` once per camera frame with non-decreasing ``t``; apply ``out.v`` with a
      zero-order hold until the next frame. ``out.v = [o_b_dot (m/s, world), omega_z (rad/s,
      about the world vertical), q_dot (rad/s)]``; an autopilot that wants body rates gets
      ``omega_body* = R_b^T [varpi; omega_z]``.
    * Record ``out.row()``: the control columns of ``timeseries.parquet`` (docs/design.md) with the
      exact names ``t, stack, phase, active_tasks, e_p_norm, e_o_norm, e_o_deg, e_s_norm,
      e_g_norm, joint_limit_distance, cmd_vx..cmd_wz, cmd_dq1..cmd_dqN, vision_ok``.
    * ``out.gripper_close`` (= ``out.done``) turns True on the frame the grasp (plug) is declared;
      the controller keeps regulating the final pose afterwards. ``out.levels`` has the law's
      per-level diagnostics, ``out.status`` a one-line summary.
    * The final gripper pose is ``T_world_obj @ T_obj_grasp``, with ``T_obj_grasp`` from the
      config or from the vehicle description's object ``config.object_name``.
    * :meth:`reset` starts a new run; :meth:`set_order` changes the priorities at run time.
      One instance per vehicle and run; not thread-safe.

    Args:
        model: the vehicle (:meth:`UamModel.default` is the Section VI quadrotor).
        config: the :class:`ControllerConfig` (``ControllerConfig.section6(stack=k)`` /
            ``.section7(stack=k)`` are the paper's scenarios).

    Example:
        >>> import numpy as np
        >>> from uamtool.control import Controller, ControllerConfig
        >>> from uamtool.model import UamModel, UamState
        >>> model = UamModel.default()
        >>> ctl = Controller(model, ControllerConfig.section6(stack=4))
        >>> state = UamState([0.5, 0.5, 1.6], [0, 0, 0], model.q_initial)
        >>> out = ctl.step(0.0, state, varpi=[0.0, 0.0], T_world_obj=np.eye(4), p_world_centroid=np.zeros(3))
        >>> out.v.shape, out.phase
        ((10,), 'approach')
    """

    def __init__(self, model: UamModel, config: ControllerConfig | None = None) -> None:
        self.model = model
        self.config = config or ControllerConfig()
        c = self.config
        if c.T_obj_grasp is not None:
            self.T_obj_grasp = np.array(c.T_obj_grasp, dtype=float).reshape(4, 4)
        elif c.object_name in model.description.objects:
            self.T_obj_grasp = model.description.objects[c.object_name].T_obj_grasp.copy()
        else:
            self.T_obj_grasp = np.eye(4)
        self._weights = np.r_[np.ones(4), np.full(model.dof, c.joint_weight)]
        self._qdot_max = model.description.arm.max_joint_rate if c.max_joint_rate is None else c.max_joint_rate
        self._gains = np.array([c.gain_position, c.gain_orientation, c.gain_fov, c.gain_cog, c.gain_joint_limits,
                                c.gain_joint_extract, c.v_cruise])
        self._fov_desired = tuple(float(x) for x in np.asarray(c.fov_desired, dtype=float).reshape(2))
        nu = model.dof
        self._nu, self._n = nu, model.n_controlled
        self._out = np.empty((_JOINT + nu, model.n_controlled + 2))  # the task buffer of _task_rows
        self._frame_arrays()
        self._sig, self._err = np.empty(_JOINT + nu), np.empty(6)
        self._plans: dict[tuple[tuple[str, ...], str], _Plan] = {}
        self._masked: tuple[tuple[int, ...], Array] = ((), np.ones(nu))
        self._still = np.zeros(3)  # a target velocity of zero as compiled code takes it (writable; never written)
        # the robust law's arguments after (keep): W^-1/2 and then (w), the options
        self._direct = None if c.mode != "robust" or c.corrector_iterations else (
            weight_scale(self._weights, model.n_controlled),)
        self._law = (c.variant == "siciliano-slotine", 1 if c.comp_levels is None else int(c.comp_levels),
                     math.inf if c.clamp is None else float(c.clamp), float(c.dls_eps), float(c.dls_max),
                     float(c.rank_rtol))
        self._T_key: bytes | None = None
        self._final: tuple[Array, Array] = (np.zeros(3), np.eye(3))
        self.reset()

    def reset(self) -> None:
        """Forget everything (phase, hysteresis, transitions, the last object pose)."""
        c = self.config
        hyst = {}
        order = c.stack_order
        if "fov" in order and c.fov_on is not None:
            hyst["fov"] = Hysteresis(c.fov_on, c.fov_off)  # type: ignore[arg-type]
        if "cog" in order and c.cog_on is not None:
            hyst["cog"] = Hysteresis(c.cog_on, c.cog_off)  # type: ignore[arg-type]
        self.stack = TaskStackManager(order, hyst, dof=self.model.dof, joint_on=c.joint_on, joint_off=c.joint_off)
        self.phases = MissionPhases(c.final_phase, c.pre_grasp_offset, c.trajectory_duration, c.switch_position,
                                    c.switch_angle_deg, c.done_position, c.done_angle_deg, c.done_hold_time)
        self._vector = Hysteresis(c.vector_on, c.vector_off, rising=False, active=c.main_task == "vector")
        self.transition = SmoothTransition(c.tau)
        self._identity: tuple[str, ...] | None = None
        self._v_applied: Array | None = None
        self._t_prev: float | None = None
        self._T_obj: Array | None = None

    def set_order(self, order: tuple[str, ...]) -> None:
        """Change the priorities at run time (a transition (17) follows on the next step)."""
        self.stack.set_order(order)

    def step(self, t: float, state: UamState, varpi: ArrayLike, T_world_obj: ArrayLike | None = None,
             p_world_centroid: ArrayLike | None = None, *, T_world_ee: ArrayLike | None = None) -> ControlOutput:
        """One control step at a camera frame.

        Args:
            t: time of the frame (s); must not decrease.
            state: the UAM state ``x = [o_b, rpy, q]`` at ``t``.
            varpi: (2,) ``[omega_x, omega_y]`` in the world frame (rad/s).
            T_world_obj: (4, 4) measured object pose in the world, or None when not measured.
            p_world_centroid: (3,) world position of the markers' 3-D centroid (from the pose
                estimate) for the FoV task, or None (FoV left out this step).
            T_world_ee: (4, 4) optional measured gripper pose (hybrid scheme of Section V-A) for
                the gripper errors; None uses the arm kinematics. Jacobians always use the model.

        Returns:
            The :class:`ControlOutput`; apply ``out.v`` until the next frame.

        Raises:
            InputError: if ``t`` goes backwards.
        """
        c = self.config
        if self._t_prev is not None and t < self._t_prev:
            raise InputError(f"controller: time went backwards ({t} s after {self._t_prev} s); call reset() first")
        w = varpi
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        vision_ok = T_world_obj is not None
        if vision_ok:
            self._T_obj = np.asarray(T_world_obj, dtype=float).reshape(4, 4)
            self.phases.advance(dt)
        if self._T_obj is None:
            ev = self._evaluate(state, None, p_world_centroid, None)
            return self._hold(t, ev, None, "hold: no object pose measured yet; hovering")
        p_final, R_final = self._final_pose()
        target = self.phases.target(p_final, R_final)
        ev = self._evaluate(state, target, p_world_centroid, T_world_ee)
        if not vision_ok:
            return self._hold(t, ev, target, "hold: object pose not measured (marker lost); hovering")
        if self.phases.check(dt, ev.e_p_norm, ev.e_o_deg):
            if self.phases.phase == c.final_phase and c.fov_off_in_final:
                self.stack.force_off("fov")
            target = self.phases.target(p_final, R_final)
            ev = self._evaluate(state, target, p_world_centroid, T_world_ee)
        e_p = ev.e_p_norm
        if ev.has_fov:
            layout = self.stack.update({"fov": ev.e_s_norm, "cog": ev.e_g_norm}, ev.d)
        else:
            layout = self.stack.update({"cog": ev.e_g_norm}, ev.d, ("main", "cog", "joint_limits"))
        if c.main_task == "auto":
            self._vector.update(e_p)
        form = "vector" if self._vector.active else "scalar"
        plan = self._plans.get((layout.levels, form))
        if plan is None:
            plan = self._plans[(layout.levels, form)] = self._plan(layout.levels, form)
        if layout.critical_joints and "joint_limits" in layout.levels:
            self._sig[_LIMITS] = self._masked_limits(state, layout)
        keep = plan.keep
        if plan.i_p >= 0:  # the plan's dead-zone buffer, written anew at every step (the law only reads it)
            keep = plan.dead_zone
            keep[plan.i_p] = e_p >= c.dead_zone_position or any(target.velocity.tolist())
            keep[plan.i_o] = ev.e_o_deg >= c.dead_zone_angle_deg
        m, n = plan.idx.shape[0], self._n
        J, Jb, rates = np.empty((m, n)), np.empty((m, 2)), np.empty(m)
        level_names = plan.level_names
        if self._direct is not None:  # robust law, no corrector: rows, rates and law in one compiled call
            w = np.asarray(varpi, dtype=float).reshape(2)
            v, info = np.empty(n), np.empty((len(plan.sizes), 6))
            _gather_solve(self._out, self._sig, self._err, ev.velocity, self._gains, e_p, plan.idx, plan.size_array,
                          keep, *self._direct, w, *self._law, J, Jb, rates, v, info)
            res = PriorityResult(v, None, (J, Jb, rates, plan.sizes, w, v, info, level_names))
            phase = self.phases.phase
            return self._finish(t, v, plan.identity, layout, form, plan.task_names, res, ev, target, True, False,
                                phase == DONE, f"{phase}: stack {plan.label}")
        _gather(self._out, self._sig, self._err, ev.velocity, self._gains, e_p, plan.idx, J, Jb, rates)

        def solve(r: Array) -> PriorityResult:
            return solve_stacked(J, Jb, r, plan.sizes, w, mode=c.mode, variant=c.variant,  # type: ignore[arg-type]
                                 names=level_names, keep=keep if form == "scalar" else None,
                                 comp_levels=c.comp_levels, clamp=c.clamp, dls_eps=c.dls_eps, dls_max=c.dls_max,
                                 rank_rtol=c.rank_rtol, weights=None if c.mode == "exact" else self._weights)

        res = solve(rates)
        if c.corrector_iterations and form == "scalar" and dt > 0.0 and "main" in layout.levels:
            res = self._corrected(res, solve, rates, plan, keep, state, w, dt, target,
                                  ev if T_world_ee is None else None)
        done = self.phases.phase == DONE
        status = f"{self.phases.phase}: stack {plan.label}"
        return self._finish(t, res.v, plan.identity, layout, form, plan.task_names, res, ev, target,
                            True, False, done, status)

    # -- internals ---------------------------------------------------------------------------

    def _frame_arrays(self) -> None:
        """The task frame's work arrays (filled anew at every step), the views of V the rows read, the
        camera mount and the joint-limit terms, for the model's description (made again if it is replaced)."""
        self._frame_of = self.model.description
        self._lim = joint_limit_terms(self.model)
        self._R, self._G, self._V, self._mount = frame_arrays(self.model)
        self._p_ee, self._R_ee, self._p_cam = self._V[:, 9], self._V[:, 3:6], self._V[:, 10]

    def _final_pose(self) -> tuple[Array, Array]:
        """``(p, R)`` of ``T_world_obj @ T_obj_grasp``, made again only when the object moves."""
        assert self._T_obj is not None
        key = self._T_obj.tobytes()
        if key != self._T_key:
            T = self._T_obj @ self.T_obj_grasp
            R = T[0:3, 0:3].copy()
            self._T_key, self._final = key, (T[0:3, 3].copy(), R)
        return self._final

    def _evaluate(self, state: UamState, target: PhaseTarget | None, p_world_centroid: ArrayLike | None,
                  T_world_ee: ArrayLike | None) -> _Evaluation:
        """Every task at ``state`` into the task buffer (:func:`_task_rows`); the gripper norms only with a
        target, the FoV only with a centroid."""
        m = self.model
        if m.description is not self._frame_of:
            self._frame_arrays()
        arm = m.arm(state.q)
        lim = self._lim
        if T_world_ee is None:  # the kinematic gripper pose: views of the frame _task_rows composes
            o_e, R_e = self._p_ee, self._R_ee
        else:
            T = np.asarray(T_world_ee, dtype=float)
            o_e, R_e = T[0:3, 3], T[0:3, 0:3]
        has_fov = p_world_centroid is not None
        point = np.asarray(p_world_centroid, dtype=float).reshape(3) if has_fov else self._p_cam
        if target is None:  # no target yet: the gripper rows are computed against a placeholder
            goal, velocity = self._final[0], self._still
        else:  # compiled code takes writable arrays (a read-only one is another compiled type)
            goal, velocity = target.position, target.velocity
            if not velocity.flags.writeable:  # the phases' read-only zero velocity
                velocity = self._still if not any(velocity.tolist()) else velocity.copy()
        d = np.empty(self._nu)
        sig = self._sig
        _task_rows(state.rpy, state.position, arm.J_body_ee, arm.J_body_cog, arm.T_body_ee, arm.p_body_cog,
                   self._mount, self._R, self._G, self._V, state.q, o_e, R_e, goal, velocity,
                   self._final[1], point, has_fov, self._fov_desired[0], self._fov_desired[1], lim.mid,
                   lim.weights, lim.low, lim.high, self._out, sig, self._err, d)
        sigma_p, sigma_o, sigma_c, sigma_g = sig[0:4].tolist()
        e_p = e_o = e_deg = math.nan
        if target is not None:
            e_p, e_o = math.sqrt(sigma_p), math.sqrt(sigma_o)
            e_deg = math.degrees(2.0 * math.asin(min(1.0, e_o)))
        e_s = math.sqrt(sigma_c) if has_fov else math.nan
        return _Evaluation(has_fov, d, velocity, sigma_p, sigma_o, e_p, e_o, e_deg, e_s,
                           math.sqrt(sigma_g))

    def _masked_limits(self, state: UamState, layout: StackLayout) -> float:
        """The joint-limit row without the promoted joints (``Lambda_L diag(mask)``) into the task buffer;
        returns its value."""
        lim = self._lim
        if self._masked[0] != layout.critical_joints:
            self._masked = (layout.critical_joints, layout.joint_mask.astype(float))
        return joint_limits_rows(state.q, lim.mid, lim.weights * self._masked[1], self._out, _LIMITS,
                                 np.empty(self.model.dof))

    def _plan(self, levels: tuple[str, ...], form: str) -> _Plan:
        """The :class:`_Plan` of a stack (built once per stack and form)."""
        dof = self.model.dof
        idx: list[int] = []
        sizes: list[int] = []
        task_names: list[str] = []
        rows: list[str] = []
        i_p = i_o = -1
        for name in levels:
            if name == "main":
                if form == "scalar":
                    i_p, i_o = len(idx), len(idx) + 1
                    idx += [_POSITION, _ORIENTATION]
                    rows += ["position", "orientation"]
                    sizes.append(2)
                else:
                    idx += [_POSITION_VECTOR + a for a in range(3)] + [_ORIENTATION_VECTOR + a for a in range(3)]
                    rows += ["position_vector"] * 3 + ["orientation_vector"] * 3
                    sizes.append(6)
                task_names += ["position", "orientation"]
                continue
            if name in _SLOT:
                idx.append(_SLOT[name])
            elif name.startswith("joint_limit_") and name[12:].isdigit() and 1 <= int(name[12:]) <= dof:
                idx.append(_JOINT + int(name[12:]) - 1)
            else:
                raise KeyError(f"unknown task row {name!r}")
            rows.append(name)
            sizes.append(1)
            task_names.append(name)
        return _Plan(np.array(idx, dtype=np.int64), sizes, np.array(sizes, dtype=np.int64), list(levels),
                     (*levels, form), ",".join(task_names), task_names, rows, np.ones(len(idx), dtype=np.bool_),
                     np.ones(len(idx), dtype=np.bool_), i_p, i_o)

    def _corrected(self, res: PriorityResult, solve: Callable[[Array], PriorityResult], rates: Array, plan: _Plan,
                   keep: Array, state: UamState, w: ArrayLike, dt: float, target: PhaseTarget,
                   ev_now: _Evaluation | None) -> PriorityResult:
        """The one-step corrector of docs/math.md S.3.5 on the scalar main rows ``sigma_p``, ``sigma_o``.

        ``r_0 <- r_0 - (sigma_0(x+, t + dt) - sigma_0(x, t) - dt r_0,desired) / dt`` with
        ``x+ = x + dt x_dot(x, v, varpi)`` (the zero-order hold over one frame), then solve again;
        ``config.corrector_iterations`` times. Both sigmas come from the kinematics (a measured
        gripper pose is for the current frame only).
        """
        m = self.model
        i_p, i_o = plan.i_p, plan.i_o
        orientation = GripperOrientation(self._final[1])
        if ev_now is None:
            now = (GripperPosition(target.position).evaluate(m, state).sigma,
                   orientation.evaluate(m, state).sigma)
        else:
            now = (ev_now.sigma_p, ev_now.sigma_o)
        desired = (float(rates[i_p]), float(rates[i_o]))
        r = np.array(rates, dtype=float)
        position_next = GripperPosition(target.position + dt * target.velocity)
        for _ in range(self.config.corrector_iterations):
            nxt = state.advanced(res.v, w, dt)
            nxt_sigma = (position_next.evaluate(m, nxt).sigma, orientation.evaluate(m, nxt).sigma)
            for i, sigma_now, sigma_next, want in ((i_p, now[0], nxt_sigma[0], desired[0]),
                                                   (i_o, now[1], nxt_sigma[1], desired[1])):
                if keep[i]:
                    r[i] -= (sigma_next - sigma_now - dt * want) / dt
            res = solve(r)
        return res

    def _hold(self, t: float, ev: _Evaluation, target: PhaseTarget | None, status: str) -> ControlOutput:
        layout = StackLayout((), (), np.ones(self.model.dof, bool))
        return self._finish(t, np.zeros(self.model.n_controlled), ("hold",), layout,
                            "vector" if self._vector.active else "scalar", [], None, ev, target, False, True,
                            self.phases.phase == DONE, status)

    def _finish(self, t: float, v_new: Array, identity: tuple[str, ...], layout: StackLayout, form: str,
                names: list[str], law: PriorityResult | None, ev: _Evaluation, target: PhaseTarget | None,
                vision_ok: bool, hold: bool, done: bool, status: str) -> ControlOutput:
        c = self.config
        if self._identity is not None and identity != self._identity and self._v_applied is not None:
            self.transition.start(t, self._v_applied, v_new)
        self._identity = identity
        weight = self.transition.weight(t)
        v = v_new + weight * self.transition.delta if weight and self.transition.delta is not None else v_new
        scale = 1.0
        vl = v.tolist()
        nb = math.sqrt(vl[0] * vl[0] + vl[1] * vl[1] + vl[2] * vl[2])
        if nb > c.max_base_speed:
            scale = c.max_base_speed / nb
        if abs(vl[3]) * scale > c.max_yaw_rate:
            scale = c.max_yaw_rate / abs(vl[3])
        qm = max(max(vl[4:]), -min(vl[4:])) if len(vl) > 4 else 0.0
        if qm * scale > self._qdot_max:
            scale = self._qdot_max / qm
        if scale < 1.0:
            v = v * scale
        self._v_applied, self._t_prev = v, t
        if target is None:
            tpos, tvel, e_p, e_o, e_deg = _NAN3, _ZERO3, math.nan, math.nan, math.nan
        else:
            tpos, tvel, e_p, e_o, e_deg = target.position, target.velocity, ev.e_p_norm, ev.e_o_norm, ev.e_o_deg
        d = ev.d
        return ControlOutput(t, v, self.phases.phase, c.stack_label, tuple(names), form, e_p, e_o, e_deg, ev.e_s_norm,
                             ev.e_g_norm, min(d.tolist()), d, law, vision_ok, hold, status, done, done, weight,
                             layout.critical_joints, scale < 1.0, tpos, tvel)
