"""Joint-limit task, eqs. (40)-(42) corrected, and its per-joint extraction (docs/math.md S.2.5, S.4.3)."""

from __future__ import annotations

import numpy as np
import pytest
from control_helpers import assert_jacobians_match, states

from uamtool.control import tasks
from uamtool.errors import InputError
from uamtool.model import UamModel, UamState


def test_jacobians_match_finite_differences_on_200_random_states(model: UamModel) -> None:
    """J_l = [O_(1x4), -2 e_q^T Lambda_L], Jbar_l = 0, for the full and a masked task."""
    mask = [True, False, True, True, False, True]
    for state in states(model, 200, seed=18):
        for task in (tasks.JointLimits(), tasks.JointLimits(mask=mask)):
            assert_jacobians_match(model, state, lambda s, t=task: t.evaluate(model, s))


def test_extracted_components_sum_to_the_full_task(model: UamModel) -> None:
    """sigma_l = sum_k sigma_lk and J_l = sum_k J_lk; each J_lk has one entry, in column 4 + k."""
    for state in states(model, 20, seed=19):
        full = tasks.JointLimits().evaluate(model, state)
        parts = [tasks.JointLimits.extract(k).evaluate(model, state) for k in range(model.dof)]
        np.testing.assert_allclose(sum(p.sigma for p in parts), full.sigma, rtol=1e-12)
        np.testing.assert_allclose(sum(p.J for p in parts), full.J, rtol=1e-12, atol=1e-15)
        for k, p in enumerate(parts):
            assert np.count_nonzero(p.J) <= 1 and (p.J[0, 4 + k] != 0 or p.error[0] == 0)
            assert_jacobians_match(model, state, lambda s, k=k: tasks.JointLimit(k).evaluate(model, s))


def test_mask_removes_joints_from_the_task(model: UamModel) -> None:
    """Lambda_L <- Lambda_L diag(mask) (docs/math.md S.4.3 item 5)."""
    state = states(model, 1, seed=20)[0]
    mask = np.ones(model.dof, bool)
    mask[2] = False
    tv = tasks.JointLimits(mask).evaluate(model, state)
    assert tv.J[0, 6] == 0.0
    full = tasks.JointLimits().evaluate(model, state)
    np.testing.assert_allclose(tv.sigma, full.sigma - tasks.JointLimit(2).evaluate(model, state).sigma)


def test_distances_are_zero_at_a_limit_and_half_at_mid_range(model: UamModel) -> None:
    """d_k of Fig. 2(e): 0 at a limit, 0.5 at mid-range; min over joints 0.296 at q_initial (S.6.2)."""
    lo, hi = model.joint_limits
    np.testing.assert_allclose(tasks.joint_limit_distances(model, lo), 0.0)
    np.testing.assert_allclose(tasks.joint_limit_distances(model, 0.5 * (lo + hi)), 0.5)
    assert abs(tasks.joint_limit_distances(model, model.q_initial).min() - 0.296) < 5e-4
    state = UamState([0, 0, 0], [0, 0, 0], 0.5 * (lo + hi))
    assert tasks.JointLimits().evaluate(model, state).sigma == 0.0


def test_joint_index_is_checked(model: UamModel) -> None:
    """An out-of-range joint is an InputError, not an IndexError."""
    with pytest.raises(InputError):
        tasks.JointLimit(model.dof).evaluate(model, UamState([0, 0, 0], [0, 0, 0], model.q_initial))
    with pytest.raises(InputError):
        tasks.JointLimit(-1)
