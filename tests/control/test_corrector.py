"""The one-step corrector of docs/math.md S.3.5 (the "scalar_robust" preset of S.6.3)."""

from __future__ import annotations

import numpy as np
import pytest
from control_helpers import reference_scenario, run_kinematic

from uamtool.control import Controller, ControllerConfig
from uamtool.errors import ConfigError
from uamtool.model import UamModel


def _run(model: UamModel, stack: int, iterations: int) -> list:  # type: ignore[type-arg]
    state, T_grasp = reference_scenario(model)
    config = ControllerConfig.section6(stack=stack, T_obj_grasp=np.eye(4), main_task="scalar", clamp=0.05,
                                       corrector_iterations=iterations)
    return run_kinematic(model, Controller(model, config), state, T_grasp, duration=40.0)


@pytest.mark.slow
@pytest.mark.parametrize("stack", [1, 2, 3, 4])
def test_scalar_robust_preset_grasps_in_every_stack(model: UamModel, stack: int) -> None:
    """S.6.3 "scalar_robust": the approach ends at 15.12 s in every stack and the grasp follows.

    In stack 3 the grasp time is not a property of the controller: from 6.6 s the closed loop
    doubles any rounding difference every step (the lower levels slide along the scalar task's
    level set, S.3.5), so a 1e-13 m change of the start moves the grasp between 25 s and 37 s
    (docs/math.md S.6.3 lists 34.00 s); it must still come within the 40 s run.
    """
    outs = _run(model, stack, 2)
    t_app = next(o.t for o in outs if o.phase != "approach")
    assert abs(t_app - 15.12) < 0.1
    assert outs[-1].done and outs[-1].t < (40.0 if stack == 3 else 30.0)
    assert max(float(np.linalg.norm(o.v)) for o in outs) < 1.0


@pytest.mark.slow
@pytest.mark.parametrize("stack", [3, 4])
def test_without_the_corrector_the_scalar_main_task_stalls(model: UamModel, stack: int) -> None:
    """S.3.5: with the lower levels sliding along the scalar task's level set, the literal scalar main
    task never completes within 40 s at 25 Hz (the effect the corrector removes)."""
    outs = _run(model, stack, 0)
    assert not outs[-1].done


def test_corrector_iterations_are_validated() -> None:
    with pytest.raises(ConfigError, match="corrector_iterations"):
        ControllerConfig.section6(corrector_iterations=-1).validate()
