"""3-D gripper position task (docs/math.md S.2.6)."""

from __future__ import annotations

import numpy as np
from control_helpers import assert_jacobians_match, states

from uamtool.control import tasks
from uamtool.model import UamModel


def test_jacobians_match_finite_differences_on_200_random_states(model: UamModel) -> None:
    """J = [-I, S(r_e) e_z, -J_qP], Jbar = S(r_e)[e_x e_y] against central differences."""
    rng = np.random.default_rng(12)
    for state in states(model, 200, seed=4):
        task = tasks.GripperPositionVector(target=rng.normal(size=3))
        assert_jacobians_match(model, state, lambda s, t=task: t.evaluate(model, s))


def test_value_is_the_error_and_sigma_its_squared_norm(model: UamModel) -> None:
    """sigma of the vector task is e_p (3 rows); TaskValue.sigma reports ||e_p||^2."""
    state = states(model, 1, seed=5)[0]
    tv = tasks.GripperPositionVector([0.1, 0.2, 0.3], target_velocity=[0, 0, -0.01]).evaluate(model, state)
    ref = tasks.GripperPosition([0.1, 0.2, 0.3]).evaluate(model, state)
    np.testing.assert_allclose(tv.value, ref.error)
    np.testing.assert_allclose(tv.sigma, ref.sigma)
    np.testing.assert_allclose(tv.dsigma_dt, [0, 0, -0.01])
    assert tv.J.shape == (3, model.n_controlled) and tv.Jbar.shape == (3, 2)
