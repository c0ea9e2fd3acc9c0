"""Physics sanity of the simulated vehicle below the task layer (issue 5)."""

from __future__ import annotations

import numpy as np
import pytest

from uamtool.model import UamModel, UamState
from uamtool.sim.plant import Plant
from uamtool.sim.world import build_world


@pytest.mark.parametrize("name", ["section6-quadrotor", "arcas-octorotor"])
def test_hover_with_the_arm_still_holds_position_within_1cm_for_10s(name):
    model = UamModel.from_file(name)
    plant = Plant(model, build_world(model.description, {}))
    start = UamState([0.3, -0.2, 1.5], [0.0, 0.0, 0.4], model.q_initial)
    plant.reset(start)
    worst = 0.0
    for _ in range(10_000):
        plant.step()
        worst = max(worst, float(np.linalg.norm(plant.truth().position - start.position)))
    assert worst < 0.01
    assert abs(plant.yaw() - 0.4) < np.radians(0.5)


def test_velocity_command_is_tracked_and_roll_pitch_come_from_the_dynamics():
    """A forward velocity command tilts the vehicle by itself (roll/pitch are not commanded), then it cruises."""
    model = UamModel.default()
    plant = Plant(model, build_world(model.description, {}))
    plant.reset(UamState([0, 0, 1.5], [0, 0, 0], model.q_initial))
    plant.command(np.r_[0.1, 0.0, 0.0, 0.0, np.zeros(model.dof)])
    max_pitch_rate = 0.0
    for _ in range(5000):
        plant.step()
        max_pitch_rate = max(max_pitch_rate, abs(plant.truth().omega_body[1]))
    truth = plant.truth()
    assert truth.velocity[0] == pytest.approx(0.1, abs=0.005)
    assert abs(truth.velocity[1]) < 0.005 and abs(truth.velocity[2]) < 0.005
    assert max_pitch_rate > 1e-3  # the vehicle pitched to accelerate: varpi is not zero


def test_joint_rate_command_moves_the_servos_and_thrust_saturation_is_reported():
    model = UamModel.default()
    plant = Plant(model, build_world(model.description, {}))
    plant.reset(UamState([0, 0, 1.5], [0, 0, 0], model.q_initial))
    plant.command(np.r_[0.0, 0.0, 0.0, 0.0, 0.2, np.zeros(model.dof - 1)])
    for _ in range(2000):
        plant.step()
    assert plant.truth().q[0] == pytest.approx(model.q_initial[0] + 0.4, abs=0.02)
    plant.flight.max_thrust = 1.05 * plant.flight.hover_thrust  # weak motors: a 1 m/s climb saturates them
    plant.command(np.r_[0.0, 0.0, 1.0, 0.0, np.zeros(model.dof)])
    saturated = False
    for _ in range(3000):
        plant.step()
        saturated |= plant.flight.saturated
    assert saturated
    assert np.all(np.isfinite(plant.truth().position))
