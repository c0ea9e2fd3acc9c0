"""Gripper orientation task, eqs. (22)-(25) corrected (docs/math.md S.2.2)."""

from __future__ import annotations

import math

import numpy as np
from control_helpers import assert_jacobians_match, finite_difference_jacobians, random_rotation, states
from scipy.linalg import expm

from uamtool.control import tasks
from uamtool.geometry import matrix_to_quat, rotation_angle, skew
from uamtool.model import UamModel, UamState


def test_jacobians_match_finite_differences_on_200_random_states(model: UamModel) -> None:
    """J_o = -delta_eta e_o^T [O, e_z, J_qO], Jbar_o = -delta_eta e_o^T [e_x e_y] against FD."""
    rng = np.random.default_rng(13)
    for state in states(model, 200, seed=6):
        task = tasks.GripperOrientation(target=random_rotation(rng))
        assert_jacobians_match(model, state, lambda s, t=task: t.evaluate(model, s))


def test_quaternion_identities_of_s22(model: UamModel) -> None:
    """||e_o|| = sin(theta/2), sigma_o = 1 - delta_eta^2, theta = 2 atan2(||e_o||, |delta_eta|)."""
    rng = np.random.default_rng(14)
    for state in states(model, 50, seed=7):
        R_d = random_rotation(rng)
        task = tasks.GripperOrientation(R_d)
        err = tasks.orientation_error(model, state, task.q_target)
        theta = rotation_angle(R_d @ model.end_effector_pose(state)[0:3, 0:3].T)
        np.testing.assert_allclose(np.linalg.norm(err.e_o), math.sin(theta / 2), atol=1e-12)
        np.testing.assert_allclose(err.e_o @ err.e_o, 1 - err.delta_eta**2, atol=1e-12)
        np.testing.assert_allclose(err.angle, theta, atol=1e-7)


def test_error_points_towards_the_desired_orientation(model: UamModel) -> None:
    """For small errors e_o ~ theta/2 k with R* R_e^T = Rot(k, theta) (docs/math.md S.2.2)."""
    state = UamState([0, 0, 1], [0, 0, 0], model.q_initial)
    R_e = model.end_effector_pose(state)[0:3, 0:3]
    k = np.array([0.03, -0.04, 0.08])
    tv = tasks.GripperOrientation(expm(skew(k)) @ R_e).evaluate(model, state)
    np.testing.assert_allclose(tv.error, k / 2, rtol=2e-3)


def test_sigma_and_jacobian_are_invariant_under_the_double_cover(model: UamModel) -> None:
    """Negating the desired quaternion flips (e_o, delta_eta) but leaves sigma_o and J_o unchanged."""
    rng = np.random.default_rng(15)
    state = states(model, 1, seed=8)[0]
    task = tasks.GripperOrientation(random_rotation(rng))
    a = task.evaluate(model, state)
    task.q_target = -task.q_target
    b = task.evaluate(model, state)
    np.testing.assert_allclose(a.sigma, b.sigma, atol=1e-15)
    np.testing.assert_allclose(a.J, b.J, atol=1e-15)
    np.testing.assert_allclose(a.error, b.error, atol=1e-15)


def test_paper_eq24_literal_is_minus_two_over_delta_eta_times_the_truth(model: UamModel) -> None:
    """Erratum S.7 item 3: (24) prints 2 e_o^T [O, v_z, J_qO] = (-2/delta_eta) J_o."""
    rng = np.random.default_rng(16)
    state = states(model, 1, seed=9)[0]
    task = tasks.GripperOrientation(random_rotation(rng, scale=0.3))
    err = tasks.orientation_error(model, state, task.q_target)
    paper = 2 * err.e_o @ np.hstack([np.zeros((3, 3)), [[0], [0], [1.0]], err.J_qO])
    J_fd, _ = finite_difference_jacobians(model, state, lambda s: task.evaluate(model, s))
    np.testing.assert_allclose(paper, -2 / err.delta_eta * J_fd[0], rtol=1e-5, atol=1e-9)


def test_measured_orientation_replaces_the_kinematic_one(model: UamModel) -> None:
    """The hybrid scheme: a measured R_e enters e_o."""
    state = UamState([0, 0, 1], [0, 0, 0], model.q_initial)
    T = model.end_effector_pose(state)
    task = tasks.GripperOrientation(T[0:3, 0:3])
    T_meas = T.copy()
    T_meas[0:3, 0:3] = expm(skew([0.0, 0.0, 0.02])) @ T[0:3, 0:3]
    assert task.evaluate(model, state).sigma < 1e-20
    np.testing.assert_allclose(task.evaluate(model, state, T_world_ee=T_meas).error, [0, 0, -0.01], rtol=1e-4, atol=1e-12)
    assert matrix_to_quat(np.eye(3))[0] == 1.0
