"""Helpers shared by the simulator tests."""

from __future__ import annotations

import mujoco
import numpy as np

from uamtool.sim.plant import Plant


def mujoco_wrench(plant: Plant, thrusts: np.ndarray) -> np.ndarray:
    """[collective, body torque] that MuJoCo's actuators apply to the base for these rotor thrusts
    (base level at the origin: the free joint's generalized force is the world force and the body torque)."""
    m, d = plant.m, plant.d
    mujoco.mj_resetData(m, d)
    d.qpos[2] = 1.0
    d.act[:plant.n_rotors] = thrusts  # the motor filters' states are the thrusts
    mujoco.mj_forward(m, d)
    f = d.qfrc_actuator[:6]
    assert abs(f[0]) < 1e-12 and abs(f[1]) < 1e-12
    return np.r_[f[2], f[3:6]]
