"""The controller's fused task kernel equals the task classes (to 1e-12)."""

from __future__ import annotations

import numpy as np
from control_helpers import random_rotation, states, visible_point

from uamtool.control import tasks
from uamtool.control.kernel import TaskKernel
from uamtool.model import UamModel

ROWS = ["position", "orientation", "fov", "cog", "joint_limits", "joint_limit_3", "position_vector",
        "orientation_vector"]


def test_kernel_rows_equal_the_task_classes_on_100_random_states(model: UamModel) -> None:
    """sigma (value), J, Jbar and the feed-forward of every row, with and without a joint mask."""
    rng = np.random.default_rng(40)
    kernel = TaskKernel(model, fov_desired=(0.05, -0.1))
    mask = np.array([True, True, False, True, True, True])
    for state in states(model, 100, seed=41):
        p, vel, R = rng.normal(size=3), rng.normal(scale=0.1, size=3), random_rotation(rng)
        c = visible_point(model, state, rng)
        ori = tasks.GripperOrientation(R)
        kv = kernel.evaluate(state, p, ori.q_target, vel, c)
        J, Jb, value, ff = kernel.assemble(kv, ROWS, joint_mask=mask)
        ref = [tasks.GripperPosition(p, vel).evaluate(model, state), ori.evaluate(model, state),
               tasks.FieldOfView((0.05, -0.1)).evaluate(model, state, p_world_centroid=c),
               tasks.CenterOfGravity().evaluate(model, state), tasks.JointLimits(mask).evaluate(model, state),
               tasks.JointLimit(2).evaluate(model, state),
               tasks.GripperPositionVector(p, vel).evaluate(model, state),
               tasks.GripperOrientationVector(R).evaluate(model, state)]
        np.testing.assert_allclose(J, np.vstack([t.J for t in ref]), atol=1e-12)
        np.testing.assert_allclose(Jb, np.vstack([t.Jbar for t in ref]), atol=1e-12)
        np.testing.assert_allclose(value, np.concatenate([t.value for t in ref]), atol=1e-12)
        np.testing.assert_allclose(ff, np.concatenate([t.dsigma_dt for t in ref]), atol=1e-12)
        assert abs(kv.e_s_norm - ref[2].error_norm) < 1e-12 and abs(kv.e_g_norm - ref[3].error_norm) < 1e-12
        np.testing.assert_allclose(kv.d, tasks.joint_limit_distances(model, state.q), atol=1e-12)
        np.testing.assert_allclose(kv.e_o, ref[7].value, atol=1e-12)
