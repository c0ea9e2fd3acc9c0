"""The UAM model on Pinocchio against an independent DH product and finite differences (eqs. 18-20, 33-37)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool.geometry import rotx, rotz, rpy_to_matrix
from uamtool.model import UamModel, UamState

MODELS = {name: UamModel.from_file(name) for name in ("section6-quadrotor", "arcas-octorotor")}


def craig(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """RotX(alpha) TransX(a) RotZ(theta) TransZ(d), written as four elementary 4x4 matrices."""
    Rx = np.eye(4); Rx[:3, :3] = rotx(alpha)
    Tx = np.eye(4); Tx[0, 3] = a
    Rz = np.eye(4); Rz[:3, :3] = rotz(theta)
    Tz = np.eye(4); Tz[2, 3] = d
    return Rx @ Tx @ Rz @ Tz


def dh_chain(model: UamModel, q: np.ndarray) -> list[np.ndarray]:
    """Frames {1}..{nu} in the body frame by the plain DH product of Table I."""
    arm = model.description.arm
    T = arm.T_body_arm.copy()
    frames = []
    for (offset, d, a, alpha), qi in zip(arm.dh, q):
        T = T @ craig(qi + offset, d, a, alpha)
        frames.append(T.copy())
    return frames


def joint_configs(model: UamModel):
    lo, hi = model.joint_limits
    return st.lists(st.floats(0.0, 1.0), min_size=model.dof, max_size=model.dof).map(
        lambda u: lo + np.array(u) * (hi - lo))


def so3_log(R: np.ndarray) -> np.ndarray:
    angle = math.acos(max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0))))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w * (0.5 if angle < 1e-12 else angle / (2.0 * math.sin(angle)))


@pytest.mark.parametrize("name", MODELS)
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_forward_kinematics_equals_independent_dh_product(name, data):
    model = MODELS[name]
    q = data.draw(joint_configs(model))
    expected = dh_chain(model, q)[-1] @ model.description.arm.T_flange_ee
    np.testing.assert_allclose(model.arm(q).T_body_ee, expected, atol=1e-12)
    links = model.link_poses(q)
    for got, want in zip(links, dh_chain(model, q)):
        np.testing.assert_allclose(got, want, atol=1e-12)


def test_table_one_stretched_arm_lies_along_x0():
    """docs/math.md S.1.4: at q = 0 frame {6} in {0} is at (-L2+L3+L4+L6, 0, 0) with z6 = x0, x6 = z0, y6 = -y0."""
    model = MODELS["section6-quadrotor"]
    T_arm_6 = np.linalg.inv(model.description.arm.T_body_arm) @ model.arm(np.zeros(6)).T_body_ee
    np.testing.assert_allclose(T_arm_6[:3, 3], [0.47, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T_arm_6[:3, :3], [[0, 0, 1], [0, -1, 0], [1, 0, 0]], atol=1e-12)


@pytest.mark.parametrize("name", MODELS)
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_arm_jacobian_matches_central_differences(name, data):
    """J_q^b = [J_P; J_O] of eq. (20), column by column against central differences (h = 1e-6)."""
    model = MODELS[name]
    q = data.draw(joint_configs(model))
    kin = model.arm(q)
    J, T0 = kin.J_body_ee.copy(), kin.T_body_ee.copy()
    h = 1e-6
    for k in range(model.dof):
        dq = np.zeros(model.dof); dq[k] = h
        Tp, Tm = model.arm(q + dq).T_body_ee.copy(), model.arm(q - dq).T_body_ee.copy()
        lin = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        ang = so3_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
        np.testing.assert_allclose(J[:3, k], lin, atol=1e-6)
        np.testing.assert_allclose(J[3:, k], ang, atol=1e-6)
    np.testing.assert_allclose(model.arm(q).T_body_ee, T0, atol=0)  # cache refreshed correctly


@pytest.mark.parametrize("name", MODELS)
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_arm_cog_is_mass_weighted_sum_of_link_coms_and_its_jacobian_matches_differences(name, data):
    """p_g^b = (1/m) sum m_i p_gi^b (eq. 33); J_g^b (eqs. 35-37 corrected) against central differences."""
    model = MODELS[name]
    arm = model.description.arm
    q = data.draw(joint_configs(model))
    frames = dh_chain(model, q)
    expected = sum(m * (T[:3, :3] @ c + T[:3, 3]) for m, c, T in zip(arm.masses, arm.coms, frames)) / arm.masses.sum()
    kin = model.arm(q)
    np.testing.assert_allclose(kin.p_body_cog, expected, atol=1e-12)
    Jg = kin.J_body_cog.copy()
    h = 1e-6
    for k in range(model.dof):
        dq = np.zeros(model.dof); dq[k] = h
        fd = (model.arm(q + dq).p_body_cog - model.arm(q - dq).p_body_cog) / (2 * h)
        np.testing.assert_allclose(Jg[:, k], fd, atol=1e-6)


def test_reference_initial_configuration_has_the_papers_cog_offset_and_gripper_down():
    """Section VI / docs/math.md S.1.4: 7.60 cm horizontal CoG offset at q0, gripper pointing down."""
    model = MODELS["section6-quadrotor"]
    state = UamState(position=[1, 2, 3], rpy=[0, 0, 0.7], q=model.q_initial)
    cog = model.arm_cog(state)
    assert np.linalg.norm(cog.body[:2]) == pytest.approx(0.0760, abs=5e-4)
    np.testing.assert_allclose(cog.world, state.position + state.R_world_body @ cog.body, atol=1e-15)
    z_ee = model.end_effector_pose(state)[:3, 2]
    assert z_ee[2] < -0.999
    assert model.description.total_mass == pytest.approx(5.0)
    assert MODELS["arcas-octorotor"].description.total_mass == pytest.approx(8.2)


@settings(max_examples=100, deadline=None)
@given(rpy=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-3.1, 3.1)),
       pos=st.tuples(*[st.floats(-5, 5)] * 3))
def test_camera_pose_is_body_pose_times_mount(rpy, pos):
    """Section VI: camera 50 cm ahead of the base, optical axis 30 deg from the downward vertical."""
    model = MODELS["section6-quadrotor"]
    state = UamState(position=pos, rpy=rpy, q=model.q_initial)
    T = model.camera_pose(state)
    R = rpy_to_matrix(rpy)
    np.testing.assert_allclose(T[:3, 3], np.array(pos) + R @ [0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], R @ model.T_body_cam[:3, :3], atol=1e-12)
    z_body = model.T_body_cam[:3, 2]
    assert math.degrees(math.acos(-z_body[2])) == pytest.approx(30.0)
    assert z_body[0] < 0  # tilted back towards the arm workspace


@settings(max_examples=100, deadline=None)
@given(rpy=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-3.1, 3.1)),
       varpi=st.tuples(st.floats(-1, 1), st.floats(-1, 1)), wz=st.floats(-1, 1))
def test_state_derivative_realises_world_frame_angular_velocity(rpy, varpi, wz):
    """docs/math.md S.1.2: R_b(x + h x_dot) R_b(x)^T = exp(h S(omega)) with omega = [varpi, omega_z] in the world frame."""
    model = MODELS["section6-quadrotor"]
    s = UamState([0, 0, 0], rpy, model.q_initial)
    v = np.zeros(model.n_controlled); v[3] = wz
    h = 1e-6
    Rp = UamState.from_vector(s.vector + h * s.derivative(v, varpi)).R_world_body
    Rm = UamState.from_vector(s.vector - h * s.derivative(v, varpi)).R_world_body
    np.testing.assert_allclose(so3_log(Rp @ Rm.T) / (2 * h), [varpi[0], varpi[1], wz], atol=1e-6)
