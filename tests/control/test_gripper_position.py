"""Gripper position task, eqs. (18)-(21) corrected (docs/math.md S.2.1)."""

from __future__ import annotations

import numpy as np
from control_helpers import assert_jacobians_match, finite_difference_jacobians, states

from uamtool.control import tasks
from uamtool.geometry import skew
from uamtool.model import UamModel, UamState


def test_jacobians_match_finite_differences_on_200_random_states(model: UamModel) -> None:
    """J_p and Jbar_p (docs/math.md S.2.1) against central differences along x_dot(x, v, varpi)."""
    rng = np.random.default_rng(11)
    for state in states(model, 200, seed=1):
        task = tasks.GripperPosition(target=rng.normal(size=3))
        assert_jacobians_match(model, state, lambda s, t=task: t.evaluate(model, s))


def test_paper_eq19_literal_has_the_wrong_sign_on_the_translation_and_joint_blocks(model: UamModel) -> None:
    """Erratum S.7 item 2: (19) as printed is -1 times the truth on the o_b_dot and q_dot blocks."""
    state = states(model, 1, seed=2)[0]
    task = tasks.GripperPosition(target=[0.3, -0.2, 0.1])
    tv = task.evaluate(model, state)
    e = tv.error
    R = state.R_world_body
    kin = model.arm(state.q)
    r_e = R @ kin.T_body_ee[0:3, 3]
    paper = 2.0 * e @ np.hstack([np.eye(3), (skew(r_e) @ [0, 0, 1.0])[:, None], R @ kin.J_body_ee[0:3]])
    J_fd, _ = finite_difference_jacobians(model, state, lambda s: task.evaluate(model, s))
    np.testing.assert_allclose(paper[0:3], -J_fd[0, 0:3], rtol=1e-6)
    np.testing.assert_allclose(paper[4:], -J_fd[0, 4:], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(paper[3], J_fd[0, 3], rtol=1e-6, atol=1e-9)


def test_measured_gripper_pose_replaces_the_kinematic_position(model: UamModel) -> None:
    """Hybrid scheme (Section V-A): e_p uses the measured o_e, the Jacobian the kinematics."""
    state = UamState([0, 0, 1], [0, 0, 0], model.q_initial)
    T = model.end_effector_pose(state)
    T[0:3, 3] += [0.01, 0.0, 0.0]
    task = tasks.GripperPosition(target=np.zeros(3))
    measured = task.evaluate(model, state, T_world_ee=T)
    kinematic = task.evaluate(model, state)
    np.testing.assert_allclose(measured.error, kinematic.error - [0.01, 0.0, 0.0], atol=1e-15)
    assert measured.sigma == float(measured.error @ measured.error)


def test_feedforward_is_the_time_derivative_of_sigma_for_a_moving_target(model: UamModel) -> None:
    """docs/math.md S.3.8: d sigma_p / dt = 2 e_p . o_e*_dot."""
    state = states(model, 1, seed=3)[0]
    p0, vel, h = np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.0, -0.01]), 1e-6
    tv = tasks.GripperPosition(p0, target_velocity=vel).evaluate(model, state)
    s_plus = tasks.GripperPosition(p0 + h * vel).evaluate(model, state).sigma
    s_minus = tasks.GripperPosition(p0 - h * vel).evaluate(model, state).sigma
    np.testing.assert_allclose(tv.dsigma_dt[0], (s_plus - s_minus) / (2 * h), rtol=1e-6)


def test_zero_error_gives_zero_jacobian_without_nan(model: UamModel) -> None:
    """At e_p = 0 the scalar task is satisfied and its Jacobian vanishes (S.3.4)."""
    state = UamState([0, 0, 1], [0.1, -0.1, 0.3], model.q_initial)
    tv = tasks.GripperPosition(model.end_effector_pose(state)[0:3, 3]).evaluate(model, state)
    assert tv.sigma < 1e-28
    assert np.all(np.isfinite(tv.J)) and np.abs(tv.J).max() < 1e-13
