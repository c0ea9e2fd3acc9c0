"""Closed-loop kinematics: the main task follows sigma_0(0) exp(-lambda t) (eq. 7) under roll/pitch
disturbances, in continuous time (docs/math.md S.3.2, S.6.6 item 11), and the controller's continuity
across stack changes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from control_helpers import reference_scenario, run_kinematic
from scipy.integrate import solve_ivp

from uamtool.control import Controller, ControllerConfig, Level, priority_velocity, tasks
from uamtool.model import UamModel, UamState


def varpi_of(t: float) -> np.ndarray:
    """A smooth bounded roll/pitch disturbance of about 0.3 rad/s."""
    return 0.3 * np.array([math.sin(2.1 * t + 0.3), math.cos(1.3 * t) * math.sin(0.7 * t + 1.0)])


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["exact", "robust"])
def test_main_task_decays_at_the_gain_rate_under_roll_pitch_disturbance(model: UamModel, mode: str) -> None:
    """Eq. (7): sigma_p(t) = sigma_p(0) e^(-lambda t) and likewise sigma_o, for any varpi(t).

    Stack [p; o], FoV, CoG (mode="exact": Moore-Penrose inverses, every level compensated; these
    lower levels stay well conditioned over the run) and, in robust mode, the joint-limit task too,
    which passes an algorithmic singularity (||J_l N|| ~ 1e-8) where the exact law would command
    ~1e7 and the damped one keeps the higher levels exact (docs/math.md S.3.2, S.3.4)."""
    state0, T_grasp = reference_scenario(model)
    pos = tasks.GripperPosition([0.3, 0.2, 0.6])
    ori = tasks.GripperOrientation(T_grasp[0:3, 0:3])
    fov, cog, lim = tasks.FieldOfView(), tasks.CenterOfGravity(), tasks.JointLimits()
    lam = np.array([1.0, 1.5])

    def main(s: UamState) -> tuple[tasks.TaskValue, tasks.TaskValue]:
        return pos.evaluate(model, s), ori.evaluate(model, s)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        s = UamState.from_vector(x)
        tp, to = main(s)
        lower = [fov.evaluate(model, s, p_world_centroid=np.zeros(3)), cog.evaluate(model, s)]
        if mode == "robust":
            lower.append(lim.evaluate(model, s))
        levels = [Level(np.vstack([tp.J, to.J]), np.vstack([tp.Jbar, to.Jbar]), np.r_[tp.sigma_tilde, to.sigma_tilde],
                        gain=lam)]
        levels += [Level(tv.J, tv.Jbar, tv.sigma_tilde, 1.0) for tv in lower]
        w = varpi_of(t)
        return s.derivative(priority_velocity(levels, w, mode=mode), w)  # type: ignore[arg-type]

    T = 2.0
    sol = solve_ivp(rhs, (0.0, T), state0.vector, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True)
    assert sol.success
    tp0, to0 = main(state0)
    for t in np.linspace(0.0, T, 21):
        tp, to = main(UamState.from_vector(sol.sol(t)))
        assert abs(tp.sigma / (tp0.sigma * math.exp(-lam[0] * t)) - 1.0) < 1e-7
        assert abs(to.sigma / (to0.sigma * math.exp(-lam[1] * t)) - 1.0) < 1e-6
    assert np.abs(sol.y[3:5]).max() > 0.05  # the disturbance really tilted the base


@pytest.mark.slow
def test_controller_main_task_is_unaffected_by_a_roll_pitch_disturbance(model: UamModel) -> None:
    """S.6.5: with comp_levels = 1 all stacks still grasp under an exogenous varpi of ~0.1 rad/s."""
    state, T_grasp = reference_scenario(model)
    for stack in (2, 4):
        ctl = Controller(model, ControllerConfig.section6(stack=stack, T_obj_grasp=np.eye(4)))
        outs = run_kinematic(model, ctl, state, T_grasp, 40.0, varpi=lambda t: varpi_of(t) / 3)
        assert outs[-1].done and outs[-1].t < 27.0
        assert max(np.linalg.norm(o.v) for o in outs) < 1.0


def test_command_is_continuous_across_stack_changes(model: UamModel) -> None:
    """Eq. (17) in the loop: no jump at a stack change (FoV release, scalar->vector switch) larger than
    the ordinary step-to-step change of the command."""
    state, T_grasp = reference_scenario(model)
    ctl = Controller(model, ControllerConfig.section6(stack=4, T_obj_grasp=np.eye(4)))
    outs = run_kinematic(model, ctl, state, T_grasp, 40.0)
    ident = [(o.active_tasks, o.main_task) for o in outs]
    switches = [i for i in range(1, len(outs)) if ident[i] != ident[i - 1]]
    assert len(switches) >= 2
    jumps = [np.abs(outs[i].v - outs[i - 1].v).max() for i in range(1, len(outs))]
    typical = float(np.percentile(jumps, 99))
    for i in switches:
        assert jumps[i - 1] <= max(typical, 0.02), (i, outs[i].active_tasks)
        assert outs[i].transition_weight == pytest.approx(1.0)
        k = i + round(ctl.config.tau * 25)
        if k < len(outs) and all(ident[j] == ident[i] for j in range(i, k + 1)):
            expected = math.exp(-(outs[k].t - outs[i].t) / ctl.config.tau)
            assert outs[k].transition_weight == pytest.approx(expected, rel=1e-9)
