"""The compiled plant step (uamtool/_native.c plant_advance) gives the Python reference's bits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from uamtool import native
from uamtool.geometry import matrix_to_quat, quat_to_matrix
from uamtool.model import UamModel, UamState
from uamtool.sim.plant import Plant
from uamtool.sim.simulation import perturbed_quaternion
from uamtool.sim.world import build_world

needs_native = pytest.mark.skipif(native.lib is None, reason="uamtool._native is not built (no C compiler at "
                                                             "install, or UAMTOOL_NATIVE=0)")


def _run(model: UamModel, compiled: bool) -> tuple[list[np.ndarray], np.ndarray, int, float]:
    plant = Plant(model, build_world(model.description, {}))
    plant.native = compiled
    assert plant.native == compiled
    plant.reset(UamState([0.1, 0.2, 1.5], [0.0, 0.0, 0.3], model.q_initial))
    rng = np.random.default_rng(7)
    snaps = []
    for i in range(60):  # 60 intervals of 37 steps (not a multiple of the velocity loop's 10)
        plant.command(np.r_[rng.normal(scale=0.3, size=3), rng.normal(scale=0.2), rng.normal(scale=0.2, size=6)])
        if i == 30:  # weak motors: saturation for a while
            plant.flight.max_thrust = 1.02 * plant.flight.hover_thrust
        snaps.append(plant.advance(37, np.array([0, 5, 5, 20, 37], dtype=np.int64)))
    return snaps, plant.flight.state_array(), plant.saturated_steps, plant.time


@needs_native
@pytest.mark.parametrize("name", ["section6-quadrotor", "arcas-octorotor"])
def test_compiled_plant_equals_the_python_plant_bit_for_bit(name: str) -> None:
    """2.2 s of flight with random commands and a saturating spell: every snapshot, the flight
    controller's state, the saturation count and the clock are identical."""
    model = UamModel.from_file(name)
    a, b = _run(model, True), _run(model, False)
    for x, y in zip(a[0], b[0], strict=True):
        assert np.array_equal(x, y)
    assert np.array_equal(a[1], b[1])
    assert a[2] == b[2] > 0
    assert a[3] == b[3] == pytest.approx(60 * 37 * 1e-3)


def test_advance_snapshots_are_the_states_before_the_listed_steps() -> None:
    model = UamModel.default()
    plant = Plant(model, build_world(model.description, {}))
    plant.reset(UamState([0, 0, 1.5], [0, 0, 0], model.q_initial))
    plant.command(np.r_[0.2, 0.0, 0.0, 0.0, 0.1 * np.ones(model.dof)])
    ref = Plant(model, build_world(model.description, {}))
    ref.reset(UamState([0, 0, 1.5], [0, 0, 0], model.q_initial))
    ref.command(np.r_[0.2, 0.0, 0.0, 0.0, 0.1 * np.ones(model.dof)])
    snaps = plant.advance(12, np.array([0, 3, 12], dtype=np.int64))
    nq, nv = plant.m.nq, plant.m.nv
    for k in range(13):
        if k in (0, 3, 12):
            row = snaps[[0, 3, 12].index(k)]
            assert np.array_equal(row[:nq], ref.d.qpos) and np.array_equal(row[nq:nq + nv], ref.d.qvel)
            assert np.array_equal(row[nq + nv:], ref.d.sensordata)
        if k < 12:
            ref.step()


@settings(max_examples=200, deadline=None)
@given(q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1),
       w=st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3))
def test_mocap_noise_quaternion_is_the_small_rotation_times_the_true_attitude(q: list[float], w: list[float]) -> None:
    got = perturbed_quaternion(q, w)
    R = Rotation.from_rotvec(w).as_matrix() @ quat_to_matrix(q)
    ref = matrix_to_quat(R)
    np.testing.assert_allclose(got * np.sign(got @ ref), ref, atol=1e-12)  # w = 0: both signs are w >= 0
    assert got[0] >= 0.0 and abs(np.linalg.norm(got) - 1.0) < 1e-15


@needs_native
def test_simulation_with_the_compiled_plant_equals_the_python_plant() -> None:
    """The closed loop (ideal vision, grasp stack 4, 3 s): every sensor sample and command is identical."""
    from uamtool.sim.scenario import load_scenario
    from uamtool.sim.simulation import Simulation

    class Sink:
        def __init__(self) -> None:
            self.items: list[tuple[str, float, np.ndarray]] = []

        def sensor(self, kind: str, t: float, value: object) -> None:
            parts = value if isinstance(value, tuple) else (value,)
            self.items.append((kind, t, np.concatenate([np.ravel(v) for v in parts])))

        def frame(self, rec: object) -> None:
            self.items.append(("frame", rec.result.t, rec.result.command))  # type: ignore[attr-defined]

    out = []
    for compiled in (True, False):
        sim = Simulation(load_scenario("grasp").with_overrides({"duration": 3.0}), stack="4", vision="ideal", seed=3)
        sim.plant.native = compiled
        sink = Sink()
        summary = sim.run(sink)
        out.append((sink.items, summary.physics_steps, summary.frames))
    (a, steps_a, frames_a), (b, steps_b, frames_b) = out
    assert (steps_a, frames_a) == (steps_b, frames_b) == (3000, 74)
    assert len(a) == len(b) and all(x[0] == y[0] and x[1] == y[1] and np.array_equal(x[2], y[2])
                                    for x, y in zip(a, b, strict=True))
    kinds = [x[0] for x in a]
    assert (kinds.count("imu"), kinds.count("mocap"), kinds.count("joints")) == (749, 300, 150)


@needs_native
def test_advance_rejects_offsets_out_of_order() -> None:
    model = UamModel.default()
    plant = Plant(model, build_world(model.description, {}))
    plant.reset(UamState([0, 0, 1.5], [0, 0, 0], model.q_initial))
    for bad in ([3, 1], [0, 11], [-1]):
        with pytest.raises(ValueError, match="snapshot offsets"):
            plant.advance(10, np.array(bad, dtype=np.int64))
