"""Plant.advance: the physics steps in one mj_step call with the flight loops as MuJoCo's control
callback, the state snapshots the sensors read, and the process-global callback left as found."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from uamtool.geometry import matrix_to_quat, quat_to_matrix
from uamtool.model import UamModel, UamState
from uamtool.sim import flight
from uamtool.sim.plant import Plant
from uamtool.sim.simulation import perturbed_quaternion
from uamtool.sim.world import build_world

NO_SNAPSHOTS = np.zeros(0, dtype=np.int64)


def _hovering_plant() -> Plant:
    model = UamModel.default()
    plant = Plant(model, build_world(model.description, {}))
    plant.reset(UamState([0, 0, 1.5], [0, 0, 0], model.q_initial))
    plant.command(np.r_[0.2, 0.0, 0.0, 0.0, 0.1 * np.ones(model.dof)])
    return plant


def test_advance_snapshots_are_the_states_before_the_listed_steps_and_steps_match_single_steps() -> None:
    """One advance of 12 steps = 12 single steps (the velocity loop's phase included); the snapshots
    hold qpos, qvel and the accelerometer (the sensor the simulator reads) before the listed steps."""
    plant, ref = _hovering_plant(), _hovering_plant()
    snaps = plant.advance(12, np.array([0, 3, 3, 12], dtype=np.int64))
    nq, nv = plant.m.nq, plant.m.nv
    accel = slice(nq + nv + 3, nq + nv + 6)
    rows = {0: [0], 3: [1, 2], 12: [3]}
    for k in range(13):
        for r in rows.get(k, []):
            assert np.array_equal(snaps[r, :nq], ref.d.qpos) and np.array_equal(snaps[r, nq:nq + nv], ref.d.qvel)
            assert np.array_equal(snaps[r, accel], ref.d.sensordata[3:6])
        if k < 12:
            ref.step()
    assert np.array_equal(plant.d.qpos, ref.d.qpos) and np.array_equal(plant.flight.x, ref.flight.x)
    assert plant.time == ref.time == pytest.approx(0.012)


def test_advance_rejects_offsets_out_of_order() -> None:
    plant = _hovering_plant()
    for bad in ([3, 1], [0, 11], [-1]):
        with pytest.raises(ValueError, match="snapshot offsets"):
            plant.advance(10, np.array(bad, dtype=np.int64))
    assert plant.time == 0.0


def test_advance_restores_the_previous_control_callback_and_does_not_call_it() -> None:
    calls = []

    def foreign(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        calls.append(1)

    plant = _hovering_plant()
    other = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body>'
                                           '</worldbody></mujoco>')
    od = mujoco.MjData(other)
    previous = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(foreign)
    try:
        plant.advance(20, NO_SNAPSHOTS)
        assert mujoco.get_mjcb_control() is foreign and not calls
        # another model stepped afterwards gets the callback that was there, and the plant's loops stay out of it
        x = plant.flight.x.copy()
        mujoco.mj_step(other, od, nstep=3)
        assert len(calls) == 3 and np.array_equal(plant.flight.x, x)
    finally:
        mujoco.set_mjcb_control(previous)


def test_advance_restores_the_callback_when_the_step_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    plant = _hovering_plant()
    previous = mujoco.get_mjcb_control()

    def failing_step(m: mujoco.MjModel, d: mujoco.MjData, nstep: int = 1) -> None:
        assert mujoco.get_mjcb_control() is not previous  # the plant's callback is installed
        raise mujoco.FatalError("simulated failure")

    monkeypatch.setattr(flight.mujoco, "mj_step", failing_step)
    with pytest.raises(mujoco.FatalError):
        plant.advance(5, NO_SNAPSHOTS)
    assert mujoco.get_mjcb_control() is previous


@settings(max_examples=200, deadline=None)
@given(q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1),
       w=st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3))
def test_mocap_noise_quaternion_is_the_small_rotation_times_the_true_attitude(q: list[float], w: list[float]) -> None:
    got = perturbed_quaternion(q, w)
    R = Rotation.from_rotvec(w).as_matrix() @ quat_to_matrix(q)
    ref = matrix_to_quat(R)
    np.testing.assert_allclose(got * np.sign(got @ ref), ref, atol=1e-12)  # w = 0: both signs are w >= 0
    assert got[0] >= 0.0 and abs(np.linalg.norm(got) - 1.0) < 1e-15


def _random_flight(plant: Plant) -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    snaps = []
    for i in range(40):  # intervals of 37 steps (not a multiple of the velocity loop's 10), a saturating spell
        plant.command(np.r_[rng.normal(scale=0.3, size=3), rng.normal(scale=0.2), rng.normal(scale=0.2, size=6)])
        if i == 20:
            plant.flight.max_thrust = 1.02 * plant.flight.hover_thrust
        snaps.append(plant.advance(37, [0, 5, 5, 20, 37]))
    return [*snaps, plant.flight.x.copy(), np.array([plant.saturated_steps, plant.time])]


def test_the_callback_in_mj_step_equals_the_loops_between_mj_step1_and_mj_step2(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """MuJoCo calls the control callback where mj_step1 ends: the same bits as running the loops there by hand
    (the path numba's NUMBA_DISABLE_JIT=1 takes)."""
    runs = []
    for disabled in (False, True):
        monkeypatch.setattr(flight.config, "DISABLE_JIT", disabled)
        plant = _hovering_plant()
        runs.append(_random_flight(plant))
    assert runs[1][-1][0] > 0  # it saturated
    assert all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))


@pytest.mark.slow  # a fresh interpreter
def test_the_loops_interpreted_by_python_give_the_compiled_bits(tmp_path: Path) -> None:
    """NUMBA_DISABLE_JIT=1: the flight loops' Python source itself runs, and gives the same bits."""
    code = ("import numpy as np, sys; sys.path.insert(0, %r); from test_plant import _hovering_plant, _random_flight;"
            "np.save(sys.argv[1], np.concatenate([np.ravel(a) for a in _random_flight(_hovering_plant())]))")
    out = tmp_path / "interpreted.npy"
    subprocess.run([sys.executable, "-c", code % str(Path(__file__).parent), str(out)], check=True,
                   env={**os.environ, "NUMBA_DISABLE_JIT": "1"})
    mine = np.concatenate([np.ravel(a) for a in _random_flight(_hovering_plant())])
    assert np.array_equal(np.load(out), mine)


@pytest.mark.parametrize("arm", ["uam5", "uam7"])
def test_the_servos_of_an_arm_of_any_length_integrate_their_own_joint_rates(arm: str) -> None:
    """Plant.command's ``q_dot`` part drives joint i's servo and nothing else: after 0.3 s each servo's position
    reference moved by rate_i * t exactly (MuJoCo's integrated activation), and each joint follows its own."""
    model = UamModel.from_file(Path(__file__).resolve().parents[1] / "model" / "data" / f"{arm}.toml")
    plant = Plant(model, build_world(model.description, {}))
    plant.reset(UamState([0, 0, 1.5], [0, 0, 0], model.q_initial))
    rates = 0.05 * (np.arange(model.dof) + 1) * (-1.0) ** np.arange(model.dof)
    plant.command(np.r_[0.0, 0.0, 0.0, 0.0, rates])
    plant.advance(300, NO_SNAPSHOTS)
    np.testing.assert_allclose(plant.q_ref - model.q_initial, rates * 0.3, atol=1e-12)
    followed = (plant.truth().q - model.q_initial) / (rates * 0.3)  # the servos lag a little (kv / kp), gravity
    assert np.all((followed > 0.7) & (followed < 1.0)), followed
    assert plant.arm_qpos == slice(7, 7 + model.dof) and plant.servo_ctrl.stop - plant.servo_ctrl.start == model.dof
