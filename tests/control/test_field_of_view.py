"""Camera field-of-view task, eqs. (26)-(31) corrected, with the 0.5 m / 30 deg camera (docs/math.md S.2.3)."""

from __future__ import annotations

import numpy as np
import pytest
from control_helpers import assert_jacobians_match, finite_difference_jacobians, states, visible_point

from uamtool.control import tasks
from uamtool.errors import InputError
from uamtool.geometry import invert
from uamtool.model import UamModel, UamState


def test_jacobians_match_finite_differences_on_200_random_states(model: UamModel) -> None:
    """J_c = -2 e_c^T [L_p R_c^T, A_w e_z, O], Jbar_c = -2 e_c^T A_w [e_x e_y] for a static point."""
    rng = np.random.default_rng(19)
    task = tasks.FieldOfView(desired=(0.0, -0.1))
    for state in states(model, 200, seed=12):
        p = visible_point(model, state, rng)
        assert_jacobians_match(model, state, lambda s, p=p: task.evaluate(model, s, p_world_centroid=p))


def test_camera_frame_and_world_frame_measurements_agree(model: UamModel) -> None:
    """p_cam_centroid is the point in the optical frame of model.camera_pose(state)."""
    rng = np.random.default_rng(20)
    state = states(model, 1, seed=13)[0]
    p = visible_point(model, state, rng)
    p_cam = (invert(model.camera_pose(state)) @ np.append(p, 1.0))[0:3]
    task = tasks.FieldOfView()
    a, b = task.evaluate(model, state, p_cam_centroid=p_cam), task.evaluate(model, state, p_world_centroid=p)
    np.testing.assert_allclose(a.J, b.J, atol=1e-14)
    np.testing.assert_allclose(a.error, task.desired - p_cam[0:2] / p_cam[2], atol=1e-14)


def test_paper_jacobian_without_lever_arm_is_wrong_for_the_offset_camera(model: UamModel) -> None:
    """Erratum S.7 item 4: dropping the lever-arm term -L_p R_c^T S(R_b t_bc) breaks the omega columns."""
    rng = np.random.default_rng(21)
    state = states(model, 1, seed=14)[0]
    p = visible_point(model, state, rng)
    task = tasks.FieldOfView()
    _, Jb_fd = finite_difference_jacobians(model, state, lambda s: task.evaluate(model, s, p_world_centroid=p))
    tv = task.evaluate(model, state, p_world_centroid=p)
    # the translation block alone times the lever arm is what the paper leaves out
    t_w = state.R_world_body @ model.T_body_cam[0:3, 3]
    lever = np.cross(t_w, tv.J[0, 0:3])
    assert np.abs(lever[0:2]).max() > 1e-3
    np.testing.assert_allclose(tv.Jbar[0], Jb_fd[0], rtol=1e-6, atol=1e-9)
    assert np.abs((tv.Jbar[0] - lever[0:2]) - Jb_fd[0]).max() > 1e-3


def test_initial_fov_error_of_the_reference_scenario(model: UamModel) -> None:
    """docs/math.md S.6.2: ||e_c(0)|| = 0.295 with s_c* = (0, -0.1) and the bar centre at the origin."""
    kin = model.arm(model.q_initial)
    state = UamState(np.array([0.70, 0.45, 1.05]) - kin.T_body_ee[0:3, 3], [0, 0, 0], model.q_initial)
    tv = tasks.FieldOfView((0.0, -0.1)).evaluate(model, state, p_world_centroid=np.zeros(3))
    assert abs(tv.error_norm - 0.295) < 5e-4


def test_point_at_or_behind_the_image_plane_stays_finite(model: UamModel) -> None:
    """No inf/NaN at z_c <= 0 (the depth is floored at MIN_DEPTH)."""
    state = UamState([0, 0, 1], [0, 0, 0], model.q_initial)
    for p_cam in ([0.1, 0.1, 0.0], [0.1, 0.1, -1.0]):
        tv = tasks.FieldOfView().evaluate(model, state, p_cam_centroid=p_cam)
        assert np.all(np.isfinite(tv.J)) and np.isfinite(tv.sigma)


def test_needs_exactly_one_measurement(model: UamModel) -> None:
    """The centroid is an input: one of p_cam_centroid / p_world_centroid."""
    state = UamState([0, 0, 1], [0, 0, 0], model.q_initial)
    with pytest.raises(InputError):
        tasks.FieldOfView().evaluate(model, state)
