"""Arm centre-of-gravity task, eqs. (32)-(39) corrected (docs/math.md S.2.4)."""

from __future__ import annotations

import numpy as np
from control_helpers import assert_jacobians_match, finite_difference_jacobians, states

from uamtool.control import tasks
from uamtool.model import UamModel, UamState


def test_jacobians_match_finite_differences_on_200_random_states(model: UamModel) -> None:
    """J_g = [O, 2 e_g^T S(r_g) e_z, -2 e_g^T R_b J_g^b], Jbar_g = 2 e_g^T S(r_g)[e_x e_y] against FD."""
    task = tasks.CenterOfGravity()
    for state in states(model, 200, seed=15):
        assert_jacobians_match(model, state, lambda s: task.evaluate(model, s))


def test_yaw_column_is_identically_zero_and_sigma_ignores_the_base_position(model: UamModel) -> None:
    """Yawing about the vertical through O_b keeps the horizontal offset (S.2.4); sigma_g is o_b-free."""
    task = tasks.CenterOfGravity()
    for state in states(model, 50, seed=16):
        tv = task.evaluate(model, state)
        assert abs(tv.J[0, 3]) < 1e-15
        assert np.all(tv.J[0, 0:3] == 0.0)
        moved = UamState(state.position + [1.0, -2.0, 3.0], state.rpy, state.q)
        assert task.evaluate(model, moved).sigma == tv.sigma


def test_paper_eq38_has_the_wrong_sign_on_the_joint_block(model: UamModel) -> None:
    """Erratum S.7 item 6: (38) prints +2 e_g^T R_b J_g^b on the q_dot block (ratio -1)."""
    state = states(model, 1, seed=17)[0]
    task = tasks.CenterOfGravity()
    tv = task.evaluate(model, state)
    paper_q = 2.0 * tv.error @ (state.R_world_body @ model.arm(state.q).J_body_cog)
    J_fd, _ = finite_difference_jacobians(model, state, lambda s: task.evaluate(model, s))
    np.testing.assert_allclose(paper_q, -J_fd[0, 4:], rtol=1e-6, atol=1e-10)


def test_initial_cog_offset_is_7_6_cm(model: UamModel) -> None:
    """S.1.4/S.6.2: the level base with q_initial has a 7.60 cm horizontal CoG offset."""
    tv = tasks.CenterOfGravity().evaluate(model, UamState([0, 0, 1], [0, 0, 0], model.q_initial))
    assert abs(tv.error_norm - 0.0760) < 5e-5
    assert tv.error[2] == 0.0
