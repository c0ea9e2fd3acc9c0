"""The flight loops below the task layer (uamtool/sim/flight.py) against independent oracles.

* the mixer's thrusts produce the commanded wrench in MuJoCo's own actuator model;
* the attitude loop's torque is the matrix form of the geometric PD (Lee et al.) it expands;
* a small attitude step follows the linear closed loop its gains define;
* saturation is reported and the thrusts are clipped to the rotor limits;
* the compiled functions equal their own ``.py_func`` (the same source, interpreted: a compile check).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from uamtool.model import UamModel, UamState
from uamtool.sim.flight import (X_COLLECTIVE, X_INT, X_R_DES, FlightController, FlightGains, attitude_loop,
                                control_step, velocity_loop)
from uamtool.sim.plant import Plant
from uamtool.sim.world import build_world

from sim_helpers import mujoco_wrench

VEHICLES = ["section6-quadrotor", "arcas-octorotor"]


def _plant(name: str, **kwargs: int) -> Plant:
    model = UamModel.from_file(name)
    return Plant(model, build_world(model.description, {}), **kwargs)


@pytest.mark.parametrize("name", VEHICLES)
def test_mixer_thrusts_give_the_commanded_wrench_in_mujoco(name: str) -> None:
    plant = _plant(name)
    fc = plant.flight
    rng = np.random.default_rng(1)
    for _ in range(20):
        w = np.r_[fc.mass * 9.81 * rng.uniform(0.8, 1.2), rng.normal(scale=0.3, size=3)]
        f = fc.mixer @ w
        assert np.all(f > 0.0) and np.all(f < fc.max_thrust)
        np.testing.assert_allclose(mujoco_wrench(plant, f), w, rtol=0, atol=1e-9)


def _vee(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


@pytest.mark.parametrize("name", VEHICLES)
def test_attitude_loop_torque_is_the_geometric_pd_and_the_thrusts_apply_it(name: str) -> None:
    """tau = J a + w x J w + tau_ff, a = -k_R e_R - k_w e_w - k_I int(e_R) (roll, pitch), with
    e_R = vee(Rd^T R - R^T Rd) / 2 and e_w = w - R^T Rd [0, 0, w_z]: the matrix form against the
    loop's scalar expansion, then MuJoCo's actuators as the judge of the thrusts."""
    plant = _plant(name)
    fc, g = plant.flight, FlightGains()
    rng = np.random.default_rng(2)
    for _ in range(20):
        R = Rotation.from_rotvec(rng.normal(scale=0.01, size=3)).as_matrix()
        Rd = Rotation.from_rotvec(rng.normal(scale=0.01, size=3)).as_matrix()
        w, tff, wz = rng.normal(scale=0.02, size=3), rng.normal(scale=0.05, size=3), rng.normal(scale=0.02)
        integral = rng.normal(scale=0.01, size=2)
        fc.x[X_R_DES:X_R_DES + 9] = Rd.reshape(9)
        fc.x[X_INT:X_INT + 2] = integral
        fc.set_command(np.zeros(3), wz)
        collective = fc.mass * 9.81
        fc.x[X_COLLECTIVE] = collective
        dt = 1e-3
        f = fc.attitude_loop(R, w, dt, tff)
        assert not fc.saturated
        e_R = 0.5 * _vee(Rd.T @ R - R.T @ Rd)
        e_w = w - R.T @ Rd @ np.array([0.0, 0.0, wz])
        i = integral + e_R[:2] * dt
        np.testing.assert_allclose(fc.int_att, i, atol=1e-15)
        k_R = np.array([g.k_att, g.k_att, g.k_yaw])
        k_w = np.array([g.k_rate, g.k_rate, g.k_yaw_rate])
        a = -k_R * e_R - k_w * e_w - g.k_att_int * np.r_[i, 0.0]
        J = fc.inertia
        tau = J @ a + np.cross(w, J @ w) + tff
        np.testing.assert_allclose(mujoco_wrench(plant, f), np.r_[collective, tau], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", VEHICLES)
def test_small_attitude_step_follows_the_linear_closed_loop_of_the_gains(name: str) -> None:
    """A 1.7 deg roll step, the velocity loop frozen after its first run (level attitude held): the
    roll angle follows theta''' = -k_R theta' - k_w theta'' - k_I theta (per unit inertia) within
    10 % of the step, over 3 s, in the full multibody plant with motor lags and the arm."""
    plant = _plant(name, velocity_loop_every=10**9)
    step = 0.03
    plant.reset(UamState([0.0, 0.0, 1.5], [step, 0.0, 0.0], plant.model.q_initial))
    t, roll = [], []
    for _ in range(150):
        plant.advance(20, np.zeros(0, dtype=np.int64))
        R = plant.truth().R_world_body
        t.append(plant.time)
        roll.append(np.arctan2(R[2, 1], R[2, 2]))
    g = FlightGains()
    sol = solve_ivp(lambda _, y: [y[1], y[2], -g.k_att * y[1] - g.k_rate * y[2] - g.k_att_int * y[0]],
                    (0.0, t[-1]), [0.0, step, 0.0], t_eval=t, rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(np.array(roll) - sol.y[1])) < 0.1 * step
    assert abs(roll[-1]) < 0.1 * step  # settled
    assert plant.saturated_steps == 0


def test_saturation_is_reported_and_thrusts_are_clipped_to_the_rotor_limits() -> None:
    plant = _plant("section6-quadrotor")
    fc = plant.flight
    f = fc.attitude_loop(np.eye(3), np.zeros(3), 1e-3, np.zeros(3))
    assert not fc.saturated and np.allclose(f, fc.hover_thrust)  # level, at rest: hover
    f = fc.attitude_loop(np.eye(3), np.array([0.0, 0.0, 50.0]), 1e-3, np.zeros(3))  # spinning: a yaw torque too large
    assert fc.saturated
    assert np.all(f >= 0.0) and np.all(f <= fc.max_thrust) and (f.min() == 0.0 or f.max() == fc.max_thrust)
    fc.max_thrust = 0.9 * fc.hover_thrust  # weak motors: even hover saturates
    f = fc.attitude_loop(np.eye(3), np.zeros(3), 1e-3, np.zeros(3))
    assert fc.saturated and np.all(f == fc.max_thrust)


def test_plant_counts_the_saturated_physics_steps() -> None:
    plant = _plant("section6-quadrotor")
    plant.reset(UamState([0.0, 0.0, 1.5], [0.0, 0.0, 0.0], plant.model.q_initial))
    plant.advance(500, np.zeros(0, dtype=np.int64))
    assert plant.saturated_steps == 0
    plant.flight.max_thrust = 0.95 * plant.flight.hover_thrust
    plant.advance(100, np.zeros(0, dtype=np.int64))
    assert plant.saturated_steps == 100


def test_compiled_loops_equal_their_python_source() -> None:
    """numba's compilation of the loops gives the bits of the same functions run by Python."""
    rng = np.random.default_rng(3)
    plant = _plant("arcas-octorotor")
    fc: FlightController = plant.flight
    p = fc.p.copy()
    for _ in range(200):
        x = fc.x.copy()
        x[:X_COLLECTIVE] = rng.normal(scale=0.3, size=X_COLLECTIVE)
        x[X_R_DES:X_R_DES + 9] = Rotation.from_rotvec(rng.normal(scale=0.3, size=3)).as_matrix().reshape(9)
        x[X_COLLECTIVE] = fc.mass * 9.81 * rng.uniform(0.5, 1.5)
        R = Rotation.from_rotvec(rng.normal(scale=0.3, size=3)).as_matrix().reshape(9)
        pos, vel, w, tff = (rng.normal(size=3) for _ in range(4))
        dt = float(rng.uniform(1e-3, 1e-2))
        runs = []
        for fn in (velocity_loop, velocity_loop.py_func):
            y = x.copy()
            fn(y, p, pos, vel, R, dt)
            runs.append(y)
        assert np.array_equal(runs[0], runs[1])
        runs = []
        for fn in (attitude_loop, attitude_loop.py_func):
            y, f = x.copy(), np.empty(fc.n_rotors)
            sat = fn(y, p, R, w, tff, dt, f)
            runs.append((y, f, sat))
        assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
        assert runs[0][2] == runs[1][2]
        qpos, qvel, com = rng.normal(size=plant.m.nq), rng.normal(size=plant.m.nv), rng.normal(size=3)
        step, runs = int(rng.integers(0, 3)), []
        for fn in (control_step, control_step.py_func):
            y, f = x.copy(), np.empty(fc.n_rotors)
            sat = fn(step, qpos, qvel, R, com, y, p, dt, 2, f)
            runs.append((y, f, sat))
        assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


def test_a_yaw_rate_command_turns_the_vehicle_at_that_rate_about_world_z() -> None:
    """The yaw reference integrates omega_z; after the transient the heading turns at the commanded rate."""
    plant = _plant("section6-quadrotor")
    plant.reset(UamState([0.0, 0.0, 1.5], [0.0, 0.0, 0.1], plant.model.q_initial))
    plant.command(np.r_[0.0, 0.0, 0.0, 0.2, np.zeros(plant.model.dof)])
    plant.advance(2000, np.zeros(0, dtype=np.int64))
    yaw0 = plant.yaw()
    plant.advance(1000, np.zeros(0, dtype=np.int64))
    assert plant.yaw() - yaw0 == pytest.approx(0.2, abs=0.005)
    assert np.linalg.norm(plant.truth().position - [0.0, 0.0, 1.5]) < 0.01
