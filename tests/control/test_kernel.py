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


def test_caches_never_mix_vehicles() -> None:
    """Per-model caches are keyed by object identity, so two vehicles (and a recycled id) stay apart."""
    import dataclasses
    import gc

    from uamtool.control.tasks import joint_limit_distances
    from uamtool.geometry import make_transform, rotx
    from uamtool.model import UamState

    def variant(k: int) -> UamModel:
        """The default vehicle with other joint limits and another camera mount."""
        d = UamModel.default().description
        arm = dataclasses.replace(d.arm, q_low=d.arm.q_low - 0.1 * k, q_high=d.arm.q_high + 0.2 * k)
        cam = dataclasses.replace(d.camera, T_body_cam=make_transform(rotx(0.3 * k), [0.1 * k, 0.0, 0.0]))
        return UamModel(dataclasses.replace(d, arm=arm, camera=cam))

    def check(m: UamModel) -> None:
        s = UamState([0, 0, 1], [0.1, 0, 0], m.q_initial)
        lo, hi = m.joint_limits
        np.testing.assert_allclose(joint_limit_distances(m, m.q_initial),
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


def test_a_recycled_id_never_returns_another_vehicles_limits_or_camera(model: UamModel) -> None:
    """A cache entry left by a dead vehicle whose id is reused by a live one is not returned."""
    from uamtool.control.tasks import base, joint_limits
    from uamtool.model import UamState

    desc = model.description
    stale = np.zeros(model.dof)
    joint_limits._limits[id(desc)] = (object(), (stale, stale + 1.0, stale + 0.5, stale + 1.0))
    base._camera_block[id(desc)] = (object(), np.zeros((3, 4)))
    base._cache.clear()
    lo, hi = model.joint_limits
    d = tasks.joint_limit_distances(model, model.q_initial)
    np.testing.assert_allclose(d, np.minimum(model.q_initial - lo, hi - model.q_initial) / (hi - lo))
    s = UamState([0, 0, 1], [0, 0, 0], model.q_initial)
    np.testing.assert_allclose(tasks.task_frame(model, s).t_cam, model.T_body_cam[0:3, 3], atol=1e-15)
