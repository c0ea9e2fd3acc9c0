"""The compiled control hot paths (uamtool/_native.c) equal their Python references."""

from __future__ import annotations

import numpy as np
import pytest
from control_helpers import random_rotation, states, visible_point
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool import native
from uamtool.control import _robust
from uamtool.control.kernel import TaskKernel
from uamtool.control.tasks.gripper_orientation import quat_wxyz
from uamtool.geometry import make_transform
from uamtool.model import UamModel

pytestmark = pytest.mark.skipif(native.lib is None, reason="uamtool._native is not built (no C compiler at install, "
                                                           "or UAMTOOL_NATIVE=0)")

ROWS = ["position", "orientation", "fov", "cog", "joint_limits", "joint_limit_2", "position_vector",
        "orientation_vector"]


def _kernels(model: UamModel) -> tuple[TaskKernel, TaskKernel]:
    fast, ref = TaskKernel(model, (0.05, -0.1)), TaskKernel(model, (0.05, -0.1))
    ref.native = False
    assert fast.native
    return fast, ref


def test_kernel_evaluate_and_assemble_equal_the_python_kernel(model: UamModel) -> None:
    """Every field of KernelValues and every assembled row, with and without the optional inputs."""
    fast, ref = _kernels(model)
    rng = np.random.default_rng(50)
    mask = np.array([True, False, True, True, False, True])
    for i, state in enumerate(states(model, 150, seed=51)):
        p, vel = rng.normal(size=3), rng.normal(scale=0.1, size=3)
        q_t = quat_wxyz(random_rotation(rng).tolist())
        centroid = visible_point(model, state, rng) if i % 3 else None
        T_m = make_transform(random_rotation(rng), rng.normal(size=3)) if i % 4 == 0 else None
        v_t = vel if i % 2 else None
        a = fast.evaluate(state, p, q_t, v_t, centroid, T_m)
        b = ref.evaluate(state, p, q_t, v_t, centroid, T_m)
        assert a.buf is not None and b.buf is None
        for name in ("e_p", "v_target", "e_o", "fov_base", "e_g", "r_e", "e_q", "d", "arm_blocks"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-13, err_msg=name)
        for name in ("delta_eta", "r_g_z", "e_p_norm", "e_o_norm", "e_o_deg", "e_g_norm"):
            assert abs(getattr(a, name) - getattr(b, name)) < 1e-12, name
        assert (a.e_c is None) == (b.e_c is None) == (centroid is None)
        rows = ROWS if centroid is not None else [r for r in ROWS if r != "fov"]
        for jm in (None, mask):
            for x, y in zip(fast.assemble(a, rows, jm), ref.assemble(b, rows, jm), strict=True):
                np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)


def test_kernel_errors_match(model: UamModel) -> None:
    fast, _ = _kernels(model)
    s = states(model, 1, seed=52)[0]
    kv = fast.evaluate(s, np.zeros(3), (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(KeyError, match="without a marker centroid"):
        fast.assemble(kv, ["position", "fov"])
    for bad in ("joint_limit_7", "joint_limit_0", "wobble"):
        with pytest.raises(KeyError, match="unknown task row"):
            fast.assemble(kv, [bad])


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m_lower=st.integers(0, 5), mu0=st.sampled_from([1, 2, 3, 6]),
       ss=st.booleans(), ncomp=st.integers(0, 4), clamp=st.sampled_from([None, 0.05, 0.2, 10.0]),
       scale=st.sampled_from([1e-3, 0.03, 1.0, 30.0]), dependent=st.sampled_from([None, 0.0, 0.01]))
def test_gram_full_rank_equals_the_python_reference(seed: int, m_lower: int, mu0: int, ss: bool, ncomp: int,
                                                    clamp: float | None, scale: float, dependent: float | None) -> None:
    """v*, every per-level fact and the None verdict (not positive definite) are the same.

    ``dependent``: the last row is half the first plus that much noise (0: dependent, the None
    verdict; 0.01: a pivot below the damping threshold).
    """
    rng = np.random.default_rng(seed)
    m, n = mu0 + m_lower, 12  # m <= 11 < n: random rows are independent
    J = rng.normal(scale=scale, size=(m, n))
    if dependent is not None and m > 1:
        J[-1] = J[0] * 0.5 + dependent * scale * rng.normal(size=n)
    Jb, r, w = rng.normal(size=(m, 2)), rng.normal(scale=0.2, size=m), rng.normal(scale=0.3, size=2)
    args = (J, Jb, r, mu0, w, ss, ncomp, clamp, 0.05, 0.05, 1e-10)
    a, b = _robust._gram_full_rank_native(*args), _robust._gram_full_rank(*args)
    if dependent == 0.0 and m > 1:
        # exactly dependent: the pivot is rounding (~1e-8, the Gram matrix squares it) next to the
        # 1e-7 threshold, so either verdict is right; a result must still be finite
        assert all(x is None or np.all(np.isfinite(x[0])) for x in (a, b))
        return
    assert (a is None) == (b is None)
    if a is None or b is None:
        return
    np.testing.assert_allclose(a[0], b[0], rtol=1e-10, atol=1e-12)
    for x, y in zip(a[1], b[1], strict=True):
        assert (x.rows, x.rank, x.damped, x.clamped) == (y.rows, y.rank, y.damped, y.clamped)
        sx = x.sigma_min() if callable(x.sigma_min) else x.sigma_min
        sy = y.sigma_min() if callable(y.sigma_min) else y.sigma_min
        assert abs(sx - sy) <= 1e-10 * max(1.0, abs(sy))
        assert abs(x.contribution_norm - y.contribution_norm) <= 1e-10 * max(1.0, y.contribution_norm)


def test_controller_equals_the_python_reference_along_the_grasp(model: UamModel,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Two controllers, compiled and Python, fed the same inputs along the kinematic grasp of MATH.md
    S.6.2 (stack 4, the compiled one closing the loop, random varpi): the same commands and phases."""
    from uamtool.control import Controller, ControllerConfig
    from uamtool.model import UamState

    config = ControllerConfig.section6(stack=4, T_obj_grasp=np.eye(4))
    fast, ref = Controller(model, config), Controller(model, config)
    ref.kernel.native = False
    q0 = model.q_initial
    state = UamState(np.array([0.70, 0.45, 1.05]) - model.arm(q0).T_body_ee[0:3, 3], [0, 0, 0], q0)
    T_goal = make_transform(model.end_effector_pose(state)[0:3, 0:3], np.zeros(3))
    rng = np.random.default_rng(53)
    phases = set()
    for k in range(700):
        varpi = rng.normal(scale=0.05, size=2)
        a = fast.step(k * 0.04, state, varpi, T_goal, np.zeros(3))
        monkeypatch.setattr(_robust, "_native", None)
        b = ref.step(k * 0.04, state, varpi, T_goal, np.zeros(3))
        monkeypatch.setattr(_robust, "_native", native.lib)
        # rounding only: the Gram/Cholesky form squares the conditioning, so on the steps with the
        # 6-row vector main task and a damped pivot (~1e-3) the two differ by up to 4e-8, less than
        # either differs from the per-level SVD path (2e-7 on step 583)
        assert np.abs(a.v - b.v).max() < 1e-7, (k, [(lv.sigma_min, lv.damped) for lv in a.levels])
        assert (a.phase, a.active_tasks, a.done) == (b.phase, b.active_tasks, b.done)
        phases.add(a.phase)
        state = state.advanced(a.v, varpi, 0.04)
    assert {"approach", "grasp"} <= phases


def test_kernel_takes_strided_and_list_inputs(model: UamModel) -> None:
    """Views with strides, tuples and lists are accepted and give the Python kernel's values."""
    fast, ref = _kernels(model)
    s = states(model, 1, seed=54)[0]
    big = np.arange(40.0) * 0.01
    args = (big[::4][:3], np.array([1.0, 0, 0, 0, 0, 0, 0, 0])[::2], [0.01, 0.0, -0.02], big[::5][:3] + 1.0,
            np.asfortranarray(model.end_effector_pose(s)))
    a, b = fast.evaluate(s, *args), ref.evaluate(s, *args)
    np.testing.assert_allclose(a.e_p, b.e_p, atol=1e-13)
    assert abs(a.e_s_norm - b.e_s_norm) < 1e-12
