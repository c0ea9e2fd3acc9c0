"""The control core on arms of any length: a 5-DoF and a 7-DoF DH vehicle (docs/math.md S.2.7 checks,
the stack manager's joint promotion and a kinematic closed loop of docs/math.md S.6.2)."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from control_helpers import (assert_jacobians_match, random_rotation, reference_scenario, run_kinematic, states,
                             visible_point)

from uamtool.control import Controller, ControllerConfig, Level, solve_priority, tasks
from uamtool.model import UamModel, UamState
from uamtool.model.description import parse_description

#: The Section VI vehicle description (a copy of the shipped section6 document without the rotors' and
#: the object's comments); :func:`vehicle` cuts or extends its arm.
SECTION6 = """
name = "section6-quadrotor"
description = "Section VI simulated quadrotor"

[base]
mass = 3.85
inertia = [0.075, 0.075, 0.13]
size = [0.40, 0.40, 0.10]

[rotors]
layout = "quad-x"
arm_length = 0.30
max_thrust = 30.0
torque_coefficient = 0.016
time_constant = 0.02

[arm]
mount_translation = [0.0, 0.0, -0.10]
mount_rpy_deg = [180.0, 0.0, 0.0]
lengths = { L2 = 0.03, L3 = 0.20, L4 = 0.20, L6 = 0.10 }
dh = [
  { theta_offset_deg = 0.0,  d = 0.0,  a = 0.0,   alpha_deg = 0.0 },
  { theta_offset_deg = 0.0,  d = 0.0,  a = "-L2", alpha_deg = 90.0 },
  { theta_offset_deg = 90.0, d = 0.0,  a = "L3",  alpha_deg = 0.0 },
  { theta_offset_deg = 0.0,  d = "L4", a = 0.0,   alpha_deg = 90.0 },
  { theta_offset_deg = 0.0,  d = 0.0,  a = 0.0,   alpha_deg = -90.0 },
  { theta_offset_deg = 0.0,  d = "L6", a = 0.0,   alpha_deg = 90.0 },
]
masses = [0.15, 0.25, 0.20, 0.20, 0.10, 0.25]
coms = [[-0.015, 0.0, 0.0], [0.10, 0.0, 0.0], [0.0, -0.10, 0.0], [0.0, 0.0, 0.01], [0.0, -0.05, 0.0], [0.0, 0.0, 0.04]]
q_low_deg = [-90.0, 0.0, -150.0, -150.0, -110.0, -170.0]
q_high_deg = [90.0, 180.0, 30.0, 150.0, 110.0, 170.0]
q_initial_deg = [10.0, 76.54, -23.24, 0.0, 36.65, 30.0]
max_joint_rate = 2.0
tool_translation = [0.0, 0.0, 0.0]
tool_rpy_deg = [0.0, 0.0, 0.0]

[camera]
mount_translation = [0.5, 0.0, 0.0]
mount_rpy_deg = [150.0, 0.0, -90.0]
width = 640
height = 480
fx = 525.0
fy = 525.0
cx = 319.5
cy = 239.5
distortion = [0.0, 0.0, 0.0, 0.0, 0.0]
rate_hz = 25.0

[objects.target]
dictionary = "DICT_4X4_50"
size = [0.52, 0.03, 0.03]
grasp_translation = [0.0, 0.0, 0.0]
grasp_rpy_deg = [180.0, 0.0, 0.0]
markers = [
  { id = 1, size = 0.12, translation = [-0.19, 0.0, 0.016], rpy_deg = [0.0, 0.0, 0.0] },
  { id = 2, size = 0.12, translation = [0.19, 0.0, 0.016], rpy_deg = [0.0, 0.0, 0.0] },
]
"""

_PER_JOINT = ("dh", "masses", "coms", "q_low_deg", "q_high_deg", "q_initial_deg")


def vehicle(dof: int) -> UamModel:
    """The Section VI vehicle with its arm cut after joint ``dof`` (dof < 6, the wrist roll and beyond
    go, the gripper is frame {dof}) or extended by a wrist joint 5 cm further (dof = 7)."""
    doc = tomllib.loads(SECTION6)
    arm = doc["arm"]
    if dof <= 6:
        for key in _PER_JOINT:
            arm[key] = arm[key][:dof]
    else:
        for _ in range(dof - 6):
            arm["dh"].append({"theta_offset_deg": 0.0, "d": 0.05, "a": 0.0, "alpha_deg": -90.0})
            arm["masses"].append(0.05)
            arm["coms"].append([0.0, 0.0, 0.01])
            arm["q_low_deg"].append(-170.0)
            arm["q_high_deg"].append(170.0)
            arm["q_initial_deg"].append(15.0)
    doc["name"] = f"section6-{dof}dof"
    return UamModel(parse_description(doc))


@pytest.fixture(scope="module", params=[5, 7])
def arm_model(request: pytest.FixtureRequest) -> UamModel:
    model = vehicle(request.param)
    assert model.dof == request.param and model.n_controlled == 4 + request.param
    return model


def test_the_vehicles_are_the_section6_chain_cut_or_extended(model: UamModel) -> None:
    """Sanity of the test vehicles: the 6-DoF copy is the shipped vehicle (same gripper pose), the
    5-DoF one's gripper is frame {5} of it."""
    six, five = vehicle(6), vehicle(5)
    q = six.q_initial
    np.testing.assert_allclose(six.arm(q).T_body_ee, model.arm(q).T_body_ee, atol=1e-15)
    np.testing.assert_allclose(five.arm(q[:5]).T_body_ee, model.link_poses(q)[4], atol=1e-12)


def test_task_jacobians_match_finite_differences(arm_model: UamModel) -> None:
    """docs/math.md S.2.7 on an arm of 5 or 7 joints: J and Jbar of every task against central
    differences of the task function along the forward model."""
    rng = np.random.default_rng(50 + arm_model.dof)
    nu = arm_model.dof
    for state in states(arm_model, 4, seed=51 + nu):
        point = visible_point(arm_model, state, rng)
        target, R = rng.normal(size=3), random_rotation(rng)
        mask = rng.random(nu) > 0.3
        checks = [
            lambda s, t=target: tasks.GripperPosition(t).evaluate(arm_model, s),
            lambda s, R=R: tasks.GripperOrientation(R).evaluate(arm_model, s),
            lambda s, p=point: tasks.FieldOfView().evaluate(arm_model, s, p_world_centroid=p),
            lambda s: tasks.CenterOfGravity().evaluate(arm_model, s),
            lambda s, m=mask: tasks.JointLimits(m).evaluate(arm_model, s),
            lambda s: tasks.JointLimit(nu - 1).evaluate(arm_model, s),
            lambda s, t=target: tasks.GripperPositionVector(t).evaluate(arm_model, s),
            lambda s, R=R: tasks.GripperOrientationVector(R).evaluate(arm_model, s),
        ]
        for evaluate in checks:
            tv = evaluate(state)
            assert tv.J.shape == (tv.rows, 4 + nu) and tv.Jbar.shape == (tv.rows, 2)
            assert_jacobians_match(arm_model, state, evaluate, rtol=1e-6)


def test_the_law_meets_the_main_task_rate_on_any_arm(arm_model: UamModel) -> None:
    """The composed API (task classes, Level.of, solve_priority) on 4 + nu columns: the main task's
    rate is exactly the requested one in both modes (docs/math.md S.3.2 item 1)."""
    rng = np.random.default_rng(60 + arm_model.dof)
    for state in states(arm_model, 5, seed=61):
        tp = tasks.GripperPosition(rng.normal(size=3)).evaluate(arm_model, state)
        to = tasks.GripperOrientation(random_rotation(rng)).evaluate(arm_model, state)
        main = Level.of(tp, to, gain=1.5, name="main")
        lower = [Level.of(tasks.FieldOfView().evaluate(arm_model, state,
                                                      p_world_centroid=visible_point(arm_model, state, rng))),
                 Level.of(tasks.CenterOfGravity().evaluate(arm_model, state)),
                 Level.of(tasks.JointLimits().evaluate(arm_model, state))]
        w = rng.normal(scale=0.2, size=2)
        for mode in ("exact", "robust"):
            v = solve_priority([main, *lower], w, mode=mode).v
            assert v.shape == (4 + arm_model.dof,)
            achieved = np.asarray(main.J) @ v + np.asarray(main.Jbar) @ w
            np.testing.assert_allclose(achieved, main.requested_rate(), rtol=1e-9, atol=1e-12)


def test_controller_step_on_any_arm(arm_model: UamModel) -> None:
    """One step of the stack-4 controller: the command, the joint distances and the recorded columns
    have the arm's length."""
    nu = arm_model.dof
    state, T_grasp = reference_scenario(arm_model)
    ctl = Controller(arm_model, ControllerConfig.section6(stack=4, T_obj_grasp=np.eye(4)))
    out = ctl.step(0.0, state, [0.0, 0.0], T_grasp, np.zeros(3))
    assert out.v.shape == (4 + nu,) and np.all(np.isfinite(out.v))
    assert out.joint_distances.shape == (nu,)
    row = out.row()
    assert [k for k in row if k.startswith("cmd_dq")] == [f"cmd_dq{k + 1}" for k in range(nu)]
    assert [d.name for d in out.levels] == ["main", "fov", "cog", "joint_limits"][:len(out.levels)]


def test_the_last_joint_near_its_limit_is_promoted(arm_model: UamModel) -> None:
    """docs/math.md S.4.3 on joint nu (joint 7 on the 7-DoF arm): within the margin of its limit it
    becomes the top level ``joint_limit_<nu>``, and its rate moves it away from the limit."""
    nu = arm_model.dof
    state, T_grasp = reference_scenario(arm_model)
    lo, hi = arm_model.joint_limits
    q = state.q.copy()
    q[nu - 1] = lo[nu - 1] + 0.05 * (hi[nu - 1] - lo[nu - 1])
    near = UamState(state.position, state.rpy, q)
    ctl = Controller(arm_model, ControllerConfig.section6(stack=4, T_obj_grasp=np.eye(4)))
    out = ctl.step(0.0, near, [0.0, 0.0], T_grasp, np.zeros(3))
    assert out.critical_joints == (nu - 1,)
    assert out.levels[0].name == f"joint_limit_{nu}"
    assert out.v[4 + nu - 1] > 0.0


def test_kinematic_closed_loop_grasps_on_any_arm(arm_model: UamModel) -> None:
    """docs/math.md S.6.2 with a 5- or 7-joint arm: the stack-4 controller in the kinematic loop reaches
    the grasp (1 cm / 1 deg, the done rule) within 40 s from 1.26 m away, with bounded commands (about
    0.7 s of test time per arm)."""
    state, T_grasp = reference_scenario(arm_model)
    ctl = Controller(arm_model, ControllerConfig.section6(stack=4, T_obj_grasp=np.eye(4)))
    outs = run_kinematic(arm_model, ctl, state, T_grasp, 40.0)
    assert outs[-1].done, (outs[-1].e_p_norm, outs[-1].e_o_deg)
    assert outs[-1].e_p_norm < 0.01 and outs[-1].e_o_deg < 1.0
    assert max(float(np.abs(o.v).max()) for o in outs) < 2.0
