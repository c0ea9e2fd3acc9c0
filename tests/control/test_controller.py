"""The Controller: its contract with the simulator and the replay (inputs, outputs, holding on a
lost marker, configuration errors) and the Section VII-like plugging run (docs/math.md S.6.4)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from control_helpers import reference_scenario, run_kinematic
from scipy.linalg import expm

from uamtool.control import Controller, ControllerConfig, Level, solve_priority, tasks
from uamtool.errors import ConfigError, InputError
from uamtool.geometry import make_transform, skew
from uamtool.model import UamModel, UamState

COLUMNS = ["t", "stack", "phase", "active_tasks", "e_p_norm", "e_o_norm", "e_o_deg", "e_s_norm", "e_g_norm",
           "joint_limit_distance", "cmd_vx", "cmd_vy", "cmd_vz", "cmd_wz"]


def test_output_carries_the_design_columns(model: UamModel) -> None:
    """row() has the timeseries.parquet column names of docs/design.md with consistent values."""
    state, T = reference_scenario(model)
    out = Controller(model, ControllerConfig.section6(stack=2, T_obj_grasp=np.eye(4))).step(0.0, state, [0, 0], T,
                                                                                           np.zeros(3))
    row = out.row()
    assert all(c in row for c in COLUMNS)
    assert [f"cmd_dq{k}" for k in range(1, 7)] == [k for k in row if k.startswith("cmd_dq")]
    assert row["active_tasks"] == "position,orientation,fov" and row["stack"] == "2" and row["phase"] == "approach"
    assert out.v.shape == (10,) and row["cmd_wz"] == out.v[3] and row["vision_ok"] is True
    assert math.isclose(out.e_o_deg, math.degrees(2 * math.asin(out.e_o_norm)))
    assert [d.name for d in out.levels] == ["main", "fov"]
    assert out.levels[0].rank == 2 and not out.hold and not out.gripper_close


def test_marker_loss_holds_the_vehicle_and_resumes_smoothly(model: UamModel) -> None:
    """No object pose: the command decays to hover through (17), the phase and the descent clock freeze,
    the output says so; with the pose back the controller resumes, again without a jump."""
    state, T = reference_scenario(model)
    ctl = Controller(model, ControllerConfig.section6(stack=4, T_obj_grasp=np.eye(4)))
    lost = (3.0, 5.0)
    outs = run_kinematic(model, ctl, state, T, 6.0, vision=lambda t: not lost[0] <= t < lost[1])
    during = [o for o in outs if lost[0] <= o.t < lost[1]]
    assert all(o.hold and not o.vision_ok and "marker lost" in o.status and o.active_tasks == () for o in during)
    assert np.linalg.norm(during[-1].v) < 1e-2 * np.linalg.norm(during[0].v)
    first_hold = outs.index(during[0])
    np.testing.assert_allclose(outs[first_hold].v, outs[first_hold - 1].v, atol=1e-15)  # continuous at the loss
    np.testing.assert_allclose(outs[first_hold + len(during)].v, during[-1].v, atol=1e-15)  # and at the recovery
    jumps = [np.abs(b.v - a.v).max() for a, b in itertools.pairwise(outs)]
    assert max(jumps) < 0.05  # (1 - exp(-dt/tau)) of a command change of ~0.2
    assert all(np.isfinite(o.e_p_norm) for o in during)
    after = [o for o in outs if o.t >= lost[1]]
    assert not after[0].hold and np.linalg.norm(after[-1].v) > 0.05


def test_nothing_seen_yet_means_hover_with_nan_errors(model: UamModel) -> None:
    """Before the first object pose there is no target: zero command, NaN task errors."""
    state, _ = reference_scenario(model)
    out = Controller(model).step(0.0, state, [0.1, 0.0])
    assert out.hold and np.all(out.v == 0.0) and math.isnan(out.e_p_norm) and math.isnan(out.e_s_norm)
    assert math.isfinite(out.e_g_norm) and out.phase == "approach"


def test_descent_clock_pauses_while_the_marker_is_lost(model: UamModel) -> None:
    """The 10 s trajectory counts only frames with a measured object."""
    state, T = reference_scenario(model)
    near = UamState(state.position - model.end_effector_pose(state)[0:3, 3] + [0, 0, 0.10], [0, 0, 0], state.q)
    ctl = Controller(model, ControllerConfig.section6(stack=1, T_obj_grasp=T @ np.linalg.inv(T)))
    R_target = model.end_effector_pose(near)[0:3, 0:3]
    T_obj = make_transform(R_target, np.zeros(3))
    assert ctl.step(0.0, near, [0, 0], T_obj).phase == "grasp"
    for k in range(1, 26):
        ctl.step(0.04 * k, near, [0, 0], T_obj if k < 10 else None)
    assert ctl.phases.elapsed == pytest.approx(0.36)


def test_time_must_not_go_backwards(model: UamModel) -> None:
    state, T = reference_scenario(model)
    ctl = Controller(model)
    ctl.step(1.0, state, [0, 0], T)
    with pytest.raises(InputError, match="backwards"):
        ctl.step(0.5, state, [0, 0], T)
    ctl.reset()
    ctl.step(0.5, state, [0, 0], T)


@pytest.mark.parametrize("bad", [{"stack": 5}, {"tau": 1.5}, {"gain_fov": 0.0}, {"fov_on": 0.1}, {"mode": "fast"},
                                 {"main_task": "quaternion"}, {"order": ("fov",)}, {"joint_on": 0.2},
                                 {"final_phase": "done"}])
def test_configuration_errors_name_the_field(bad: dict[str, object]) -> None:
    """Invalid settings raise ConfigError naming the field."""
    with pytest.raises(ConfigError, match=next(iter(bad))):
        ControllerConfig(**bad)  # type: ignore[arg-type]


def test_run_time_priority_change_and_custom_order(model: UamModel) -> None:
    """A custom order is honoured; set_order() changes it between steps with a (17) transition."""
    state, T = reference_scenario(model)
    ctl = Controller(model, ControllerConfig(order=("main", "cog", "fov"), T_obj_grasp=np.eye(4)))
    a = ctl.step(0.0, state, [0, 0], T, np.zeros(3))
    assert a.active_tasks == ("position", "orientation", "cog", "fov") and a.stack == "custom"
    ctl.set_order(("main", "fov", "cog"))
    b = ctl.step(0.04, state, [0, 0], T, np.zeros(3))
    assert b.active_tasks == ("position", "orientation", "fov", "cog") and b.transition_weight == 1.0
    np.testing.assert_allclose(b.v, a.v, atol=1e-15)


def test_section7_like_plugging_run(model: UamModel) -> None:
    """docs/math.md S.6.4/S.6.6(12): start ~0.41 m and 15.4 deg away, 14 Hz, 5 cm pre-plug; FoV off while
    plugging, the CoG task (0.17/0.13 m) never active, min d_k > 0.2, final accuracy 1 cm / 1 deg."""
    q0 = model.q_initial
    offset = np.array([0.25, 0.20, 0.25])
    state = UamState(np.array([0, 0, 0.05]) + offset - model.arm(q0).T_body_ee[0:3, 3], [0, 0, 0], q0)
    R0 = model.end_effector_pose(state)[0:3, 0:3]
    T_plug = make_transform(expm(skew([0.1, -0.15, 0.2])) @ R0, np.zeros(3))
    for stack in (1, 4):
        ctl = Controller(model, ControllerConfig.section7(stack=stack, T_obj_grasp=np.eye(4)))
        outs = run_kinematic(model, ctl, state, T_plug, 25.0, rate_hz=14.0)
        assert abs(outs[0].e_p_norm - 0.41) < 0.01 and abs(outs[0].e_o_deg - 15.4) < 0.1
        assert outs[-1].done and outs[-1].phase == "done" and outs[-1].e_p_norm < 0.01 and outs[-1].e_o_deg < 1.0
        plug = [o for o in outs if o.phase == "plug"]
        assert plug and not any("fov" in o.active_tasks for o in plug)
        assert plug[-1].t - plug[0].t >= 5.0 - 1e-9
        assert not any("cog" in o.active_tasks for o in outs)
        assert min(o.joint_limit_distance for o in outs) > 0.2
        assert outs[-1].t < 15.0


@pytest.mark.parametrize("main_task", ["scalar", "vector"])
def test_the_controllers_command_is_the_task_classes_through_solve_priority(model: UamModel, main_task: str) -> None:
    """The controller's compiled stack gives the command of the documented API: the task classes, one
    Level per stack level with the controller's rates (cruise saturation), solve_priority."""
    rng = np.random.default_rng(17)
    lo, hi = model.joint_limits
    W = np.r_[np.ones(4), np.full(model.dof, 10.0)]
    promoted = 0
    for trial in range(12):
        c = ControllerConfig.section6(stack=4, T_obj_grasp=np.eye(4), main_task=main_task, joint_weight=10.0)
        ctl = Controller(model, c)
        # near the limits (joints promoted), anywhere, near mid-range (none promoted)
        q = lo + (hi - lo) * (rng.uniform(0.02, 0.2, size=model.dof), rng.uniform(0.0, 1.0, size=model.dof),
                              rng.uniform(0.4, 0.6, size=model.dof))[trial % 3]
        state = UamState(rng.normal(scale=0.3, size=3) + [0, 0, 1.2], np.r_[rng.normal(scale=0.1, size=2), 1.0], q)
        T_obj = make_transform(expm(skew(rng.normal(scale=0.3, size=3))), rng.normal(scale=0.3, size=3))
        centroid = T_obj[0:3, 3] + rng.normal(scale=0.05, size=3)
        varpi = rng.normal(scale=0.1, size=2)
        out = ctl.step(0.0, state, varpi, T_obj, centroid)
        p_t, R_t = out.target_position, T_obj[0:3, 0:3]
        levels = []
        for lvl in out.levels:
            if lvl.name == "main" and main_task == "scalar":
                p = tasks.GripperPosition(p_t).evaluate(model, state)
                o = tasks.GripperOrientation(R_t).evaluate(model, state)
                e_p = math.sqrt(p.sigma)
                rate = [-min(c.gain_position * p.sigma, 2.0 * c.v_cruise * e_p), -c.gain_orientation * o.sigma]
                levels.append(Level(np.vstack([p.J, o.J]), np.vstack([p.Jbar, o.Jbar]), [0.0, 0.0], rate=rate))
            elif lvl.name == "main":
                p = tasks.GripperPositionVector(p_t).evaluate(model, state)
                o = tasks.GripperOrientationVector(R_t).evaluate(model, state)
                k = min(0.5 * c.gain_position, c.v_cruise / math.sqrt(p.sigma))
                levels.append(Level(np.vstack([p.J, o.J]), np.vstack([p.Jbar, o.Jbar]), [0.0] * 6,
                                    rate=np.r_[-k * p.value, -0.5 * c.gain_orientation * o.value]))
            elif lvl.name == "fov":
                fov = tasks.FieldOfView(c.fov_desired).evaluate(model, state, p_world_centroid=centroid)
                levels.append(Level.of(fov, gain=c.gain_fov))
            elif lvl.name == "cog":
                levels.append(Level.of(tasks.CenterOfGravity().evaluate(model, state), gain=c.gain_cog))
            elif lvl.name == "joint_limits":
                mask = np.ones(model.dof, bool)
                mask[list(out.critical_joints)] = False
                levels.append(Level.of(tasks.JointLimits(mask).evaluate(model, state), gain=c.gain_joint_limits))
            else:
                k = int(lvl.name.rsplit("_", 1)[1]) - 1
                levels.append(Level.of(tasks.JointLimit(k).evaluate(model, state), gain=c.gain_joint_extract))
        ref = solve_priority(levels, varpi, weights=W, comp_levels=c.comp_levels, clamp=c.clamp, dls_eps=c.dls_eps,
                             dls_max=c.dls_max, rank_rtol=c.rank_rtol)
        np.testing.assert_allclose(out.law.v, ref.v, rtol=1e-9, atol=1e-12)
        promoted += bool(out.critical_joints)
        for mine, theirs in zip(out.levels, ref.levels, strict=True):
            np.testing.assert_allclose(mine.requested, theirs.requested, rtol=1e-12, atol=1e-15)
    assert 0 < promoted < 12  # both with and without promoted joints
