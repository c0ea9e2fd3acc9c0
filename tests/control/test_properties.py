"""Property tests: no NaN/inf anywhere inside the joint limits, at zero errors and at singularities."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uamtool.control import Level, solve_priority, tasks
from uamtool.control.tasks import TaskValue
from uamtool.model import UamModel, UamState

MODEL = UamModel.default()
LO, HI = MODEL.joint_limits

unit = st.floats(0.0, 1.0, allow_nan=False)
angles = st.floats(-0.6, 0.6, allow_nan=False)


@st.composite
def uam_states(draw: st.DrawFn) -> UamState:
    """States inside the joint limits; a third of them with joints exactly at limits, mid-range or zero."""
    u = np.array([draw(unit) for _ in range(MODEL.dof)])
    special = draw(st.sampled_from(["random", "limits", "zero", "random", "random"]))
    q = LO + u * (HI - LO)
    if special == "limits":
        q = np.where(u > 0.5, HI, LO)
    elif special == "zero":
        q = np.clip(np.zeros(MODEL.dof), LO, HI)  # stretched arm with aligned wrist axes: singular
    rpy = [draw(angles), draw(angles), draw(st.floats(-3.2, 3.2))]
    return UamState([draw(st.floats(-2, 2)) for _ in range(3)], rpy, q)


def stack_for(state: UamState, which: str, noise: float) -> list[TaskValue]:
    """All tasks at ``state``; ``which`` puts some errors exactly at zero."""
    T = MODEL.end_effector_pose(state)
    target = T[0:3, 3] + (0.0 if which in ("zero_p", "zero_all") else noise)
    R_d = T[0:3, 0:3] if which in ("zero_o", "zero_all") else T[0:3, 0:3] @ np.array(
        [[np.cos(noise), -np.sin(noise), 0], [np.sin(noise), np.cos(noise), 0], [0, 0, 1]])
    fov = tasks.FieldOfView((0.0, -0.1))
    T_c = MODEL.camera_pose(state)
    p_cam = np.array([0.0, -0.1, 1.0]) if which in ("zero_c", "zero_all") else np.array([noise, 0.2, 1.0])
    p_world = T_c[0:3, 0:3] @ p_cam + T_c[0:3, 3]
    return [
        tasks.GripperPosition(target).evaluate(MODEL, state),
        tasks.GripperOrientation(R_d).evaluate(MODEL, state),
        fov.evaluate(MODEL, state, p_world_centroid=p_world),
        tasks.CenterOfGravity().evaluate(MODEL, state),
        tasks.JointLimits().evaluate(MODEL, state),
        tasks.JointLimit(1).evaluate(MODEL, state),
        tasks.GripperPositionVector(target).evaluate(MODEL, state),
        tasks.GripperOrientationVector(R_d).evaluate(MODEL, state),
    ]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(state=uam_states(), which=st.sampled_from(["none", "zero_p", "zero_o", "zero_c", "zero_all"]),
       noise=st.floats(-0.3, 0.3), varpi=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
       mode=st.sampled_from(["exact", "robust"]), ss=st.booleans(), duplicate=st.booleans())
def test_tasks_and_law_are_finite_everywhere_inside_the_limits(state: UamState, which: str, noise: float,
                                                               varpi: tuple[float, float], mode: str, ss: bool,
                                                               duplicate: bool) -> None:
    """No NaN/inf in sigma, J, Jbar or v*, including e_p = 0, e_c = 0, singular arms and rank-deficient stacks."""
    values = stack_for(state, which, noise)
    for tv in values:
        assert np.isfinite(tv.sigma) and np.all(np.isfinite(tv.J)) and np.all(np.isfinite(tv.Jbar))
    p, o, c, g, lim, lim2, pv, ov = values
    levels = [Level(np.vstack([p.J, o.J]), np.vstack([p.Jbar, o.Jbar]), np.r_[p.sigma_tilde, o.sigma_tilde])]
    if duplicate:  # rank-deficient stack: the same tasks again, and the vector form of the main task
        levels += [Level(p.J, p.Jbar, p.sigma_tilde), Level(np.vstack([pv.J, ov.J]), np.vstack([pv.Jbar, ov.Jbar]),
                                                             np.r_[pv.sigma_tilde, ov.sigma_tilde])]
    levels += [Level(t.J, t.Jbar, t.sigma_tilde) for t in (c, g, lim, lim2)]
    res = solve_priority(levels, varpi, mode=mode, variant="siciliano-slotine" if ss else "paper",  # type: ignore[arg-type]
                         weights=None if mode == "exact" else [1, 1, 1, 1] + [10] * MODEL.dof)
    assert np.all(np.isfinite(res.v))
    for d in res.levels:
        assert np.all(np.isfinite(d.achieved)) and np.isfinite(d.sigma_min)
    if mode == "robust":
        assert np.linalg.norm(res.v) < 1e3
