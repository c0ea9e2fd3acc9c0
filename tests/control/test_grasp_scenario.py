"""Kinematic reproduction of the Section VI grasp (docs/math.md S.6.2) with the default (robust) mode,
checked against what a faithful reproduction must show (docs/math.md S.6.6), for all four stacks."""

from __future__ import annotations

import numpy as np
import pytest
from control_helpers import reference_scenario, run_kinematic

from uamtool.control import Controller, ControllerConfig, ControlOutput
from uamtool.model import UamModel

pytestmark = pytest.mark.slow  # the four stacks of S.6.2 run closed loop once per module (seconds)


class Run:
    """Series of one run."""

    def __init__(self, outs: list[ControlOutput]) -> None:
        self.outs = outs
        self.t = np.array([o.t for o in outs])
        self.e_p = np.array([o.e_p_norm for o in outs])
        self.e_o = np.array([o.e_o_deg for o in outs])
        self.e_s = np.array([o.e_s_norm for o in outs])
        self.e_g = np.array([o.e_g_norm for o in outs])
        self.jl = np.array([o.joint_limit_distance for o in outs])
        self.fov_on = np.array(["fov" in o.active_tasks for o in outs])
        self.t_app = next(o.t for o in outs if o.phase != "approach")
        self.t_grasp = outs[-1].t if outs[-1].done else None


@pytest.fixture(scope="module")
def runs(model: UamModel) -> dict[int, Run]:
    state, T_grasp = reference_scenario(model)
    out = {}
    for stack in (1, 2, 3, 4):
        ctl = Controller(model, ControllerConfig.section6(stack=stack, T_obj_grasp=np.eye(4)))
        out[stack] = Run(run_kinematic(model, ctl, state, T_grasp, duration=40.0))  # type: ignore[arg-type]
    return out


def test_initial_errors_of_s62(runs: dict[int, Run]) -> None:
    """S.6.6(1), S.6.2: ||e_p(0)|| ~ 1.25 m, ||e_c(0)|| = 0.295, ||e_g(0)|| = 7.6 cm, min d_k = 0.296, theta~ 5.4 deg."""
    r = runs[1]
    assert abs(r.e_p[0] - 1.25) < 0.05
    assert abs(r.e_s[0] - 0.295) < 1e-3 and abs(r.e_g[0] - 0.076) < 1e-3 and abs(r.jl[0] - 0.296) < 1e-3
    assert 5.0 < r.e_o[0] < 6.0


@pytest.mark.parametrize("stack", [1, 2, 3, 4])
def test_approach_is_linear_at_cruise_speed_then_exponential(runs: dict[int, Run], stack: int) -> None:
    """S.6.6(2): ||e_p|| falls at 0.10 m/s (within 5 %) while > 0.25 m, then as exp(-lambda t/2)."""
    r = runs[stack]
    sel = (r.e_p > 0.25) & (r.t < r.t_app)
    slope = np.polyfit(r.t[sel], r.e_p[sel], 1)[0]
    assert abs(slope + 0.10) < 0.005
    i = np.flatnonzero((r.e_p < 0.15) & (r.t < r.t_app))[:40]  # exponential part, lambda = 1
    rate = np.polyfit(r.t[i], np.log(r.e_p[i]), 1)[0]
    assert abs(rate + 0.5) < 0.05


@pytest.mark.parametrize("stack", [1, 2, 3, 4])
def test_phases_thresholds_and_grasp(runs: dict[int, Run], stack: int) -> None:
    """S.6.6(3)-(6): approach ends at 2 cm / 2 deg, the descent lasts 10 s, grasp at 1 cm / 1 deg,
    theta~ below 2 deg within 5 s."""
    r = runs[stack]
    i = int(np.flatnonzero(r.t == r.t_app)[0])
    assert r.e_p[i] < 0.02 and r.e_o[i] < 2.0
    assert not (r.e_p[i - 1] < 0.02 and r.e_o[i - 1] < 2.0)
    assert r.t_grasp is not None and r.t_grasp - r.t_app >= 10.0 - 1e-9
    assert r.t_grasp - r.t_app < 10.5
    assert r.e_p[-1] < 0.01 and r.e_o[-1] < 1.0 and r.outs[-1].gripper_close
    assert not any(o.gripper_close for o in r.outs[:-1])
    assert r.t[np.argmax(r.e_o < 2.0)] < 5.0
    np.testing.assert_allclose(r.outs[-1].target_position, 0.0, atol=1e-12)


def test_main_task_timing_is_the_same_in_all_stacks(runs: dict[int, Run]) -> None:
    """S.6.6(7), (11): approach and grasp times within 1 s of each other; no stack degrades the main task."""
    t_app = [runs[k].t_app for k in runs]
    t_grasp = [runs[k].t_grasp for k in runs]
    assert max(t_app) - min(t_app) < 1.0
    assert max(t_grasp) - min(t_grasp) < 1.0  # type: ignore[operator]
    assert abs(t_app[0] - 15.2) < 0.5  # (1.263 - 0.2)/0.1 + 2 ln 10 / lambda


def test_fov_task_off_in_case_1_and_kept_near_the_band_in_cases_2_to_4(runs: dict[int, Run]) -> None:
    """S.6.6(8): case 1 exceeds 0.22; cases 2-4 activate above 0.22, release below 0.18 and, once the
    initial error is inside the band, stay <= 0.26."""
    assert not runs[1].fov_on.any() and runs[1].e_s.max() > 0.22
    for k in (2, 3, 4):
        r = runs[k]
        assert r.fov_on[0]  # 0.295 > 0.22 at t = 0
        inside = int(np.argmax(r.e_s < 0.22))  # once the initial 0.295 is brought into the band
        assert inside > 0 and r.t[inside] < 2.0 and r.e_s[inside:].max() <= 0.26
        assert r.e_s[r.t > 2.0].max() < runs[1].e_s[runs[1].t > 2.0].max()
        on = np.flatnonzero(~r.fov_on[:-1] & r.fov_on[1:]) + 1
        off = np.flatnonzero(r.fov_on[:-1] & ~r.fov_on[1:]) + 1
        assert all(r.e_s[i] > 0.22 for i in on) and all(r.e_s[i] < 0.18 for i in off)


def test_cog_offset_kept_by_base_weighting_and_reduced_by_the_cog_task(runs: dict[int, Run]) -> None:
    """S.6.6(9): cases 1-2 stay near 7.6 cm (W_q = 10); cases 3-4 are clearly reduced, below 0.5 cm at times."""
    for k in (1, 2):
        assert abs(runs[k].e_g.mean() - 0.077) < 0.01
    for k in (3, 4):
        assert runs[k].e_g.mean() < 0.045 and runs[k].e_g.min() < 0.005


def test_joint_limit_task_raises_the_margin_in_case_4(runs: dict[int, Run]) -> None:
    """S.6.6(10): min_k d_k is higher in case 4 than in cases 1-3 at the end, but below 0.5."""
    end4 = runs[4].jl[-1]
    assert all(end4 > runs[k].jl[-1] for k in (1, 2, 3)) and end4 < 0.5
    assert all(runs[k].jl.min() > 0.2 for k in runs)


def test_commands_stay_bounded(runs: dict[int, Run]) -> None:
    """S.6.3: the recommended regularisation keeps ||v|| below about 0.4 throughout."""
    for r in runs.values():
        assert max(np.linalg.norm(o.v) for o in r.outs) < 0.4
        assert not any(o.saturated for o in r.outs)


def test_recommended_preset_matches_the_reference_table_of_s63(model: UamModel) -> None:
    """S.6.3 "recommended" (3-D main task throughout, clamp 0.2, W_q = 10, comp_levels = 1): the approach
    ends at 15.20 s and the grasp at 25.20 s in all four stacks (identical to 0.1 s, S.6.6(7)), with the
    CoG time-means of the table (cases 2 and 4: 9.5 and 3.3 cm)."""
    state, T_grasp = reference_scenario(model)
    cog_mean = {}
    for stack in (1, 2, 3, 4):
        ctl = Controller(model, ControllerConfig.section6(stack=stack, T_obj_grasp=np.eye(4), main_task="vector"))
        r = Run(run_kinematic(model, ctl, state, T_grasp, duration=30.0))  # type: ignore[arg-type]
        assert abs(r.t_app - 15.20) < 0.05 and r.t_grasp is not None and abs(r.t_grasp - 25.20) < 0.05
        cog_mean[stack] = r.e_g.mean()
    assert abs(cog_mean[2] - 0.095) < 0.005 and abs(cog_mean[4] - 0.033) < 0.005
