"""3-D gripper orientation task (docs/math.md S.2.6)."""

from __future__ import annotations

import numpy as np
from control_helpers import assert_jacobians_match, random_rotation, states

from uamtool.control import tasks
from uamtool.model import UamModel


def test_jacobians_match_finite_differences_on_200_random_states(model: UamModel) -> None:
    """M = -1/2 (delta_eta I + S(e_o)), J = [O, M e_z, M J_qO], Jbar = M [e_x e_y] against FD."""
    rng = np.random.default_rng(17)
    for state in states(model, 200, seed=10):
        task = tasks.GripperOrientationVector(target=random_rotation(rng, scale=1.0))
        assert_jacobians_match(model, state, lambda s, t=task: t.evaluate(model, s))


def test_hemisphere_is_fixed_so_the_error_is_the_shortest_rotation(model: UamModel) -> None:
    """The flip rule: the vector error is the same for Q* and -Q*, with delta_eta >= 0."""
    rng = np.random.default_rng(18)
    state = states(model, 1, seed=11)[0]
    task = tasks.GripperOrientationVector(random_rotation(rng))
    a = task.evaluate(model, state)
    task.q_target = -task.q_target
    b = task.evaluate(model, state)
    np.testing.assert_allclose(a.value, b.value, atol=1e-15)
    np.testing.assert_allclose(a.J, b.J, atol=1e-15)
