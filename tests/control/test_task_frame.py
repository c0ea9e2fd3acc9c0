"""The shared per-state frame of the tasks (world Jacobians from Pinocchio's arm Jacobians) and its cache."""

from __future__ import annotations

import dataclasses
import gc

import numpy as np
from control_helpers import assert_jacobians_match, central_differences, perturbed_states, random_rotation, visible_point
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uamtool.control import tasks
from uamtool.geometry import Array, make_transform, rotx
from uamtool.model import UamModel, UamState

MODEL = UamModel.default()
LO, HI = MODEL.joint_limits


def _angular(R_of, model: UamModel, state: UamState, h: float = 1e-6) -> Array:  # type: ignore[no-untyped-def]
    """World angular-velocity Jacobian of the rotation ``R_of(state)``: the skew part of ``R(x+) R(x-)^T``
    over 2h (its rotation vector to O(h^2))."""
    cols = []
    for a, b in perturbed_states(model, state, h):
        D = R_of(a) @ R_of(b).T
        W = 0.5 * (D - D.T)
        cols.append(np.array([W[2, 1], W[0, 2], W[1, 0]]) / (2.0 * h))
    return np.array(cols).T


def test_frame_jacobians_match_central_differences(model: UamModel) -> None:
    """J_ee, J_cam, J_cog move the gripper, the camera and the arm CoG as the forward model does."""
    rng = np.random.default_rng(60)
    for _ in range(20):
        lo, hi = model.joint_limits
        state = UamState(rng.normal(size=3), [*rng.uniform(-0.5, 0.5, 2), rng.uniform(-3, 3)], rng.uniform(lo, hi))
        f = tasks.task_frame(model, state)
        np.testing.assert_allclose(f.J_ee[0:3], central_differences(model, state, lambda s: model.end_effector_pose(s)[0:3, 3]),
                                   atol=1e-7)
        np.testing.assert_allclose(f.J_cam[0:3], central_differences(model, state, lambda s: model.camera_pose(s)[0:3, 3]),
                                   atol=1e-7)
        np.testing.assert_allclose(f.J_cog, central_differences(model, state, lambda s: model.arm_cog(s).world - s.position),
                                   atol=1e-7)
        np.testing.assert_allclose(f.J_ee[3:6], _angular(lambda s: model.end_effector_pose(s)[0:3, 0:3], model, state),
                                   atol=1e-6)
        np.testing.assert_allclose(f.J_cam[3:6], _angular(lambda s: model.camera_pose(s)[0:3, 0:3], model, state),
                                   atol=1e-6)
        np.testing.assert_allclose(f.p_ee, model.end_effector_pose(state)[0:3, 3], atol=1e-15)
        np.testing.assert_allclose(f.R_world_cam, model.camera_pose(state)[0:3, 0:3], atol=1e-15)


@st.composite
def _states(draw: st.DrawFn) -> UamState:
    u = np.array([draw(st.floats(0.0, 1.0)) for _ in range(MODEL.dof)])
    rpy = [draw(st.floats(-0.6, 0.6)), draw(st.floats(-0.6, 0.6)), draw(st.floats(-3.2, 3.2))]
    return UamState([draw(st.floats(-2, 2)) for _ in range(3)], rpy, LO + u * (HI - LO))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(state=_states(), seed=st.integers(0, 2**32 - 1))
def test_every_task_jacobian_matches_central_differences(state: UamState, seed: int) -> None:
    """J and Jbar of every task class, at any state inside the limits, against central differences."""
    rng = np.random.default_rng(seed)
    p, vel, R = rng.normal(size=3), rng.normal(scale=0.1, size=3), random_rotation(rng)
    c = visible_point(MODEL, state, rng)
    mask = rng.uniform(size=MODEL.dof) > 0.3
    task_list = [tasks.GripperPosition(p, vel), tasks.GripperOrientation(R), tasks.CenterOfGravity(),
                 tasks.JointLimits(mask), tasks.JointLimit(int(rng.integers(MODEL.dof))),
                 tasks.GripperPositionVector(p, vel), tasks.GripperOrientationVector(R)]
    for task in task_list:
        assert_jacobians_match(MODEL, state, lambda s, t=task: t.evaluate(MODEL, s), rtol=1e-5)
    fov = tasks.FieldOfView((0.05, -0.1))
    assert_jacobians_match(MODEL, state, lambda s: fov.evaluate(MODEL, s, p_world_centroid=c), rtol=1e-5)


def test_a_mutated_state_is_not_served_from_the_cache(model: UamModel) -> None:
    """The cache is keyed by the state's bytes: changing the arrays in place gives a new frame."""
    s = UamState([0, 0, 1], [0.1, 0, 0], model.q_initial)
    before = tasks.task_frame(model, s).p_ee.copy()
    s.q[0] += 0.2
    s.position[2] += 1.0
    np.testing.assert_allclose(tasks.task_frame(model, s).p_ee, model.end_effector_pose(s)[0:3, 3], atol=1e-15)
    assert np.abs(tasks.task_frame(model, s).p_ee - before).max() > 0.5


def test_caches_never_mix_vehicles() -> None:
    """Per-model caches (frame, joint limits) keep two vehicles, and fresh ones at recycled addresses, apart."""

    def variant(k: int) -> UamModel:
        """The default vehicle with other joint limits and another camera mount."""
        d = UamModel.default().description
        arm = dataclasses.replace(d.arm, q_low=d.arm.q_low - 0.1 * k, q_high=d.arm.q_high + 0.2 * k)
        cam = dataclasses.replace(d.camera, T_body_cam=make_transform(rotx(0.3 * k), [0.1 * k, 0.0, 0.0]))
        return UamModel(dataclasses.replace(d, arm=arm, camera=cam))

    def check(m: UamModel) -> None:
        s = UamState([0, 0, 1], [0.1, 0, 0], m.q_initial)
        lo, hi = m.joint_limits
        np.testing.assert_allclose(tasks.joint_limit_distances(m, m.q_initial),
                                   np.minimum(m.q_initial - lo, hi - m.q_initial) / (hi - lo))
        np.testing.assert_allclose(tasks.task_frame(m, s).R_world_cam, s.R_world_body @ m.T_body_cam[0:3, 0:3],
                                   atol=1e-15)
        np.testing.assert_allclose(tasks.task_frame(m, s).t_cam, s.R_world_body @ m.T_body_cam[0:3, 3], atol=1e-15)

    a, b = UamModel.default(), variant(1)
    for m in (a, b, a, b):
        check(m)
    for k in range(6):  # fresh vehicles, likely at recycled addresses
        m = variant(k)
        check(m)
        del m
        gc.collect()
