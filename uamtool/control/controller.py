"""The controller the simulator and the log replay call once per camera frame.

It owns every piece of state of the control core between frames (mission phase, hysteresis,
joint-limit promotion, main-task form, the transition of eq. (17), the last object pose) and
nothing else: no clock, no I/O. Feed it the same inputs and it returns the same outputs.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.config import ControllerConfig
from uamtool.control.hysteresis import Hysteresis
from uamtool.control.law import Level, LevelDiagnostics, solve_priority
from uamtool.control.output import ControlOutput
from uamtool.control.phases import DONE, MissionPhases, PhaseTarget
from uamtool.control.stack import StackLayout, TaskStackManager
from uamtool.control.tasks import (CenterOfGravity, FieldOfView, GripperOrientation, GripperOrientationVector,
                                   GripperPosition, GripperPositionVector, JointLimit, JointLimits, TaskValue,
                                   joint_limit_distances)
from uamtool.control.transition import SmoothTransition
from uamtool.errors import InputError
from uamtool.geometry import Array
from uamtool.model import UamModel, UamState

__all__ = ["Controller"]

_NAN3 = np.full(3, np.nan)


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
    first frame with a pose.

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
        self._fov = FieldOfView(c.fov_desired)
        self._cog = CenterOfGravity()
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
            T_world_ee: (4, 4) optional measured gripper pose (hybrid scheme of Section V-A);
                None uses the arm kinematics.

        Returns:
            The :class:`ControlOutput`; apply ``out.v`` until the next frame.

        Raises:
            InputError: if ``t`` goes backwards or an input has the wrong shape.
        """
        c, model = self.config, self.model
        if self._t_prev is not None and t < self._t_prev:
            raise InputError(f"controller: time went backwards ({t} s after {self._t_prev} s); call reset() first")
        w = np.asarray(varpi, dtype=float).reshape(2)
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        vision_ok = T_world_obj is not None
        if vision_ok:
            self._T_obj = np.asarray(T_world_obj, dtype=float).reshape(4, 4)
            self.phases.advance(dt)
        d = joint_limit_distances(model, state.q)
        tg = self._cog.evaluate(model, state)
        tc = None if p_world_centroid is None else self._fov.evaluate(model, state, p_world_centroid=p_world_centroid)
        e_s = math.nan if tc is None else tc.error_norm
        if self._T_obj is None:
            return self._hold(t, state, d, tg, e_s, None, "hold: no object pose measured yet; hovering")
        T_final = self._T_obj @ self.T_obj_grasp
        target = self.phases.target(T_final[0:3, 3], T_final[0:3, 0:3])
        tp, to = self._main_tasks(state, target, T_world_ee)
        e_p, e_o_norm = tp.error_norm, to.error_norm
        e_o_deg = math.degrees(2.0 * math.asin(min(1.0, e_o_norm)))
        if not vision_ok:
            return self._hold(t, state, d, tg, e_s, (target, e_p, e_o_norm, e_o_deg),
                              "hold: object pose not measured (marker lost); hovering")
        if self.phases.check(dt, e_p, e_o_deg):
            if self.phases.phase == c.final_phase and c.fov_off_in_final:
                self.stack.force_off("fov")
            target = self.phases.target(T_final[0:3, 3], T_final[0:3, 0:3])
            tp, to = self._main_tasks(state, target, T_world_ee)
            e_p = tp.error_norm
        monitors = {"cog": tg.error_norm} if tc is None else {"fov": e_s, "cog": tg.error_norm}
        available = ("main", "cog", "joint_limits") if tc is None else ("main", "fov", "cog", "joint_limits")
        layout = self.stack.update(monitors, d, available)
        if c.main_task == "auto":
            self._vector.update(e_p)
        form = "vector" if self._vector.active else "scalar"
        levels, names = self._levels(layout, form, state, target, tp, to, tc, tg, T_world_ee)
        res = solve_priority(levels, w, mode=c.mode, variant=c.variant, comp_levels=c.comp_levels,  # type: ignore[arg-type]
                             clamp=c.clamp, dls_eps=c.dls_eps, dls_max=c.dls_max, rank_rtol=c.rank_rtol,
                             weights=None if c.mode == "exact" else self._weights)
        identity = (*layout.identity, form)
        done = self.phases.phase == DONE
        status = f"{self.phases.phase}: stack {','.join(names)}"
        return self._finish(t, res.v, identity, layout, form, names, res.levels, d, tg, e_s,
                            (target, e_p, e_o_norm, e_o_deg), True, False, done, status)

    # -- internals ---------------------------------------------------------------------------

    def _main_tasks(self, state: UamState, target: PhaseTarget, T_world_ee: ArrayLike | None
                    ) -> tuple[TaskValue, TaskValue]:
        tp = GripperPosition(target.position, target.velocity).evaluate(self.model, state, T_world_ee=T_world_ee)
        to = GripperOrientation(target.rotation).evaluate(self.model, state, T_world_ee=T_world_ee)
        return tp, to

    def _levels(self, layout: StackLayout, form: str, state: UamState, target: PhaseTarget, tp: TaskValue,
                to: TaskValue, tc: TaskValue | None, tg: TaskValue, T_world_ee: ArrayLike | None
                ) -> tuple[list[Level], list[str]]:
        c, model = self.config, self.model
        levels: list[Level] = []
        names: list[str] = []
        for name in layout.levels:
            if name == "main":
                levels.append(self._main_level(form, state, target, tp, to, T_world_ee))
                names += ["position", "orientation"]
                continue
            if name == "fov":
                tv, gain = tc, c.gain_fov
            elif name == "cog":
                tv, gain = tg, c.gain_cog
            elif name == "joint_limits":
                tv, gain = JointLimits(layout.joint_mask).evaluate(model, state), c.gain_joint_limits
            else:  # joint_limit_k, promoted
                tv, gain = JointLimit(int(name.rsplit("_", 1)[1]) - 1).evaluate(model, state), c.gain_joint_extract
            assert tv is not None
            levels.append(Level(tv.J, tv.Jbar, tv.sigma_tilde, gain, name=name))
            names.append(name)
        return levels, names

    def _main_level(self, form: str, state: UamState, target: PhaseTarget, tp: TaskValue, to: TaskValue,
                    T_world_ee: ArrayLike | None) -> Level:
        """[sigma_p; sigma_o] (scalar) or [e_p; e_o] (vector) with the cruise saturation of S.3.8."""
        c = self.config
        if form == "scalar":
            e_p = tp.error_norm
            r_p = -min(c.gain_position * tp.sigma, 2.0 * c.v_cruise * e_p) - tp.dsigma_dt[0]
            r_o = -c.gain_orientation * to.sigma
            sat = [e_p < c.dead_zone_position and not target.velocity.any(),
                   math.degrees(2.0 * math.asin(min(1.0, to.error_norm))) < c.dead_zone_angle_deg]
            return Level(np.vstack((tp.J, to.J)), np.vstack((tp.Jbar, to.Jbar)), -np.r_[tp.sigma, to.sigma],
                         rate=np.r_[r_p, r_o], satisfied=sat, name="main")
        pv = GripperPositionVector(target.position, target.velocity).evaluate(self.model, state, T_world_ee=T_world_ee)
        ov = GripperOrientationVector(target.rotation).evaluate(self.model, state, T_world_ee=T_world_ee)
        ep = 0.5 * c.gain_position * pv.value
        nrm = math.sqrt(float(ep @ ep))
        if nrm > c.v_cruise:
            ep *= c.v_cruise / nrm
        rate = np.r_[-ep - pv.dsigma_dt, -0.5 * c.gain_orientation * ov.value]
        return Level(np.vstack((pv.J, ov.J)), np.vstack((pv.Jbar, ov.Jbar)), -np.r_[pv.value, ov.value],
                     rate=rate, name="main")

    def _hold(self, t: float, state: UamState, d: Array, tg: TaskValue, e_s: float,
              errors: tuple[PhaseTarget, float, float, float] | None, status: str) -> ControlOutput:
        n = self.model.n_controlled
        layout = StackLayout((), (), np.ones(self.model.dof, bool))
        return self._finish(t, np.zeros(n), ("hold",), layout, "scalar" if not self._vector.active else "vector",
                            [], (), d, tg, e_s, errors, False, True, self.phases.phase == DONE, status)

    def _finish(self, t: float, v_new: Array, identity: tuple[str, ...], layout: StackLayout, form: str,
                names: list[str], diags: tuple[LevelDiagnostics, ...], d: Array, tg: TaskValue, e_s: float,
                errors: tuple[PhaseTarget, float, float, float] | None, vision_ok: bool, hold: bool, done: bool,
                status: str) -> ControlOutput:
        c = self.config
        if self._identity is not None and identity != self._identity and self._v_applied is not None:
            self.transition.start(t, self._v_applied, v_new)
        self._identity = identity
        v = self.transition.apply(t, v_new)
        scale = 1.0
        nb = math.sqrt(float(v[0:3] @ v[0:3]))
        if nb > c.max_base_speed:
            scale = c.max_base_speed / nb
        if abs(v[3]) * scale > c.max_yaw_rate:
            scale = c.max_yaw_rate / abs(v[3])
        qm = float(np.abs(v[4:]).max()) if v.shape[0] > 4 else 0.0
        if qm * scale > self._qdot_max:
            scale = self._qdot_max / qm
        if scale < 1.0:
            v = v * scale
        self._v_applied, self._t_prev = v, t
        if errors is None:
            tpos, tvel, e_p, e_o, e_deg = _NAN3, np.zeros(3), math.nan, math.nan, math.nan
        else:
            tpos, tvel, e_p, e_o, e_deg = errors[0].position, errors[0].velocity, errors[1], errors[2], errors[3]
        return ControlOutput(
            t=t, v=v, phase=self.phases.phase, stack=c.stack_label, active_tasks=tuple(names), main_task=form,
            e_p_norm=e_p, e_o_norm=e_o, e_o_deg=e_deg, e_s_norm=e_s, e_g_norm=tg.error_norm,
            joint_limit_distance=float(d.min()), joint_distances=d, levels=diags, vision_ok=vision_ok, hold=hold,
            status=status, gripper_close=done, done=done, transition_weight=self.transition.weight(t),
            critical_joints=layout.critical_joints, saturated=scale < 1.0, target_position=tpos, target_velocity=tvel)
