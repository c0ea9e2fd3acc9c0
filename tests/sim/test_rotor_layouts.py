"""Rotor layouts (uamtool/model/rotors.py): the geometry of each named layout and of explicit
positions, its validation, and the simulator flying every one of them.

Oracles: MuJoCo's own actuator model gives the wrench the mixer's thrusts apply to the base (the
allocation matrix is checked against it too), and the closed loop itself shows each layout hovering.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from uamtool.errors import ConfigError
from uamtool.model import UamModel, UamState
from uamtool.model.description import VehicleDescription, builtin_path, parse_description
from uamtool.model.rotors import ROTOR_LAYOUTS
from uamtool.sim.plant import Plant
from uamtool.sim.world import build_world

from sim_helpers import mujoco_wrench

SECTION6 = tomllib.loads(builtin_path("section6-quadrotor").read_text(encoding="utf-8"))


def _description(**rotors: object) -> VehicleDescription:
    """The section6 vehicle with these ``[rotors]`` keys instead of its own geometry keys."""
    doc = dict(SECTION6)
    kept = {k: v for k, v in SECTION6["rotors"].items() if k not in ("layout", "arm_length")}
    doc["rotors"] = {**kept, **rotors}
    return parse_description(doc, source="vehicle.toml")


def _named(layout: str) -> VehicleDescription:
    return _description(layout=layout, arm_length=0.3)


def _plant(desc: VehicleDescription) -> Plant:
    return Plant(UamModel(desc), build_world(desc, {}))


HEX_X = [[0.3 * math.cos(math.radians(a)), 0.3 * math.sin(math.radians(a)), 0.0] for a in range(30, 360, 60)]


@pytest.mark.parametrize("layout", ROTOR_LAYOUTS)
def test_named_layouts_have_their_rotors_on_the_circle_with_counter_rotating_neighbours(layout: str) -> None:
    r = _named(layout).rotors
    n, first_deg, per_arm = ROTOR_LAYOUTS[layout]
    assert r.count == n and r.positions.shape == (n, 3) and r.spin.shape == (n,)
    np.testing.assert_allclose(np.hypot(r.positions[:, 0], r.positions[:, 1]), 0.3, atol=1e-15)
    azimuth = np.degrees(np.arctan2(r.positions[::per_arm, 1], r.positions[::per_arm, 0])) % 360.0
    np.testing.assert_allclose(azimuth, first_deg + 360.0 / (n // per_arm) * np.arange(n // per_arm), atol=1e-12)
    assert set(r.spin) == {1.0, -1.0} and r.spin.sum() == 0.0  # no net drag torque at equal thrusts
    arm_spin = r.spin[::per_arm]
    assert np.all(arm_spin[1:] != arm_spin[:-1])  # neighbouring arms counter-rotate
    if per_arm == 2:  # a coaxial pair: the same arm, above and below the base origin
        np.testing.assert_array_equal(r.positions[0::2, :2], r.positions[1::2, :2])
        np.testing.assert_array_equal(r.spin[0::2], -r.spin[1::2])
        assert np.all(r.positions[0::2, 2] > 0) and np.all(r.positions[1::2, 2] == -r.positions[0::2, 2])


def test_builtin_vehicles_keep_their_rotor_geometry() -> None:
    """The shipped datasets were flown with these positions and spins (front-left CCW)."""
    a = 0.3 / math.sqrt(2.0)
    quad = UamModel.from_file("section6-quadrotor").description.rotors
    np.testing.assert_allclose(quad.positions, [[a, a, 0], [-a, a, 0], [-a, -a, 0], [a, -a, 0]], atol=1e-15)
    np.testing.assert_array_equal(quad.spin, [1, -1, 1, -1])
    octo = UamModel.from_file("arcas-octorotor").description
    h = 0.2 * octo.base.size[2]
    assert octo.rotors.layout == "octo-coaxial-x" and octo.rotors.count == 8
    np.testing.assert_allclose(octo.rotors.positions[:2, 2], [h, -h], atol=1e-15)
    np.testing.assert_array_equal(octo.rotors.spin, [1, -1, -1, 1, 1, -1, -1, 1])


def test_explicit_positions_give_the_same_vehicle_as_the_named_layout() -> None:
    named, listed = _named("hex-x").rotors, _description(positions=HEX_X, spin=[1, -1, 1, -1, 1, -1]).rotors
    assert listed.layout == "explicit" and listed.arm_length == pytest.approx(0.3)
    np.testing.assert_allclose(listed.positions, named.positions, atol=1e-15)
    np.testing.assert_array_equal(listed.spin, named.spin)


@pytest.mark.parametrize(("rotors", "message"), [
    ({"positions": HEX_X, "spin": [1, -1, 1, -1, 1]}, r"rotors\.spin: must have 6 entries .*got 5"),
    ({"positions": HEX_X, "spin": [1, -1, 1, -1, 1, 0.5]}, r"rotors\.spin\[5\]: must be \+1 .* or -1 .*got 0\.5"),
    ({"positions": HEX_X[:3], "spin": [1, -1, 1]}, r"rotors\.positions: must have at least 4 rotors, got 3"),
    ({"positions": HEX_X, "spin": [1] * 6}, r"rotors\.positions: .*allocation rank 3 < 4"),  # no yaw authority
    ({"positions": [[x, 0.0, 0.0] for x in (-0.3, -0.1, 0.1, 0.3)], "spin": [1, -1, 1, -1]},
     r"rotors\.positions: .*allocation rank 3 < 4"),  # all on one line: no roll torque
    ({"positions": HEX_X}, r"rotors\.spin: missing required field"),
    ({"positions": HEX_X, "spin": [1, -1] * 3, "arm_length": 0.3}, r"rotors\.arm_length: only with rotors\.layout"),
    ({"layout": "hex-x"}, r"rotors\.arm_length: missing required field \(layout 'hex-x'\)"),
    ({"layout": "hex-x", "arm_length": 0.3, "spin": [1] * 6}, r"rotors\.spin: only with rotors\.positions"),
    ({"layout": "hex-x", "arm_length": 0.3, "positions": HEX_X},
     r"vehicle\.toml: rotors: give either layout .* not both"),
    ({}, r"rotors: give either layout \(a name: quad-x, quad-plus, .*\) or positions .* not neither"),
    ({"layout": "hexa"}, r"rotors\.layout: must be one of"),
    ({"positions": [[0.3, 0.0]] * 4, "spin": [1, -1, 1, -1]}, r"rotors\.positions\[0\]: must have 3 entries"),
])
def test_bad_rotor_tables_give_one_error_naming_the_key(rotors: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        _description(**rotors)


@pytest.mark.parametrize("layout", [*ROTOR_LAYOUTS, "explicit"])
def test_mixer_thrusts_reproduce_the_commanded_wrench(layout: str) -> None:
    """[collective, torques] -> mixer -> thrusts (unsaturated) -> the same wrench, in MuJoCo's actuators
    and through the geometry's allocation matrix, to 1e-9."""
    desc = (_description(positions=[[0.25, 0.2, 0.02], [-0.3, 0.22, 0.0], [-0.28, -0.25, -0.01], [0.2, -0.3, 0.0],
                                    [0.0, 0.35, 0.05]], spin=[1, -1, 1, -1, -1])
            if layout == "explicit" else _named(layout))
    plant = _plant(desc)
    fc = plant.flight
    np.testing.assert_array_equal(fc.allocation, desc.rotors.allocation)
    rng = np.random.default_rng(3)
    for _ in range(20):
        w = np.r_[fc.mass * 9.81 * rng.uniform(0.8, 1.2), rng.normal(scale=0.2, size=3)]
        f = fc.mixer @ w
        assert np.all(f > 0.0) and np.all(f < fc.max_thrust)
        np.testing.assert_allclose(desc.rotors.allocation @ f, w, rtol=0, atol=1e-9)
        np.testing.assert_allclose(mujoco_wrench(plant, f), w, rtol=0, atol=1e-9)


@pytest.mark.parametrize("layout", [*ROTOR_LAYOUTS, "explicit"])
def test_every_layout_hovers_within_1_cm_for_10_s(layout: str) -> None:
    """Ideal state feedback, zero velocity command, the arm at q_initial (its CoG off the base axis, the
    torque the autopilot's feed-forward cancels): every 10 ms of 10 s the base is within 1 cm of where it
    started and its yaw within 1 deg, with no rotor saturated. (10 s of flight: about 0.4 s here.)"""
    desc = (_description(positions=HEX_X[:5] + [[0.0, -0.3, 0.0]], spin=[1, -1, 1, -1, 1, -1])
            if layout == "explicit" else _named(layout))
    plant = _plant(desc)
    start, yaw = np.array([0.0, 0.0, 1.5]), 0.3
    plant.reset(UamState(start, [0.0, 0.0, yaw], plant.model.q_initial))
    plant.command(np.zeros(4 + plant.model.dof))
    snaps = plant.advance(10_000, np.arange(0, 10_001, 10, dtype=np.int64))
    drift = np.linalg.norm(snaps[:, 0:3] - start, axis=1)
    assert drift.max() < 0.01, f"{layout}: drifted {drift.max() * 100:.2f} cm"
    q = snaps[:, 3:7]  # (w, x, y, z)
    yaws = np.arctan2(2 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 2] ** 2 + q[:, 3] ** 2))
    assert np.degrees(np.abs(yaws - yaw)).max() < 1.0
    assert plant.saturated_steps == 0
