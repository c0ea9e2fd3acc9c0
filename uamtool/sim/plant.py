"""The simulated UAM: MuJoCo physics with the flight controller and arm servos attached.

:class:`Plant` owns ``MjModel``/``MjData``. Every physics step (1 kHz) runs the attitude loop,
and every ``velocity_loop_every`` steps the velocity loop, of :mod:`uamtool.sim.flight`. Commands
from the task layer arrive through :meth:`Plant.command`: world-frame base velocity and yaw rate go
to the flight controller, joint rates go to the arm servos, which integrate them into their
position references inside MuJoCo (``intvelocity`` actuators, clamped to the joint limits).

The loops run inside MuJoCo's step, compiled, without a Python call per step
(:class:`uamtool.sim.flight.PhysicsLoop`): :meth:`Plant.advance` runs one camera-frame interval
in one ``mj_step(m, d, nstep=n)`` call and returns the state snapshots the sensors need.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from uamtool.geometry import Array, matrix_to_quat, quat_to_matrix
from uamtool.model import UamModel, UamState
from uamtool.sim.flight import FlightController, FlightGains, PhysicsLoop
from uamtool.sim.world import GRIPPER_OPEN, World

__all__ = ["GroundTruth", "Plant"]


class GroundTruth:
    """The true vehicle state read from MuJoCo (world frame unless named otherwise)."""

    __slots__ = ("R_world_body", "omega_body", "position", "q", "q_dot", "velocity")

    def __init__(self, position: Array, R_world_body: Array, velocity: Array, omega_body: Array, q: Array, q_dot: Array):
        self.position, self.R_world_body, self.velocity = position, R_world_body, velocity
        self.omega_body, self.q, self.q_dot = omega_body, q, q_dot


class Plant:
    """MuJoCo UAM with flight control (velocity + attitude loops) and joint position servos."""

    def __init__(self, model: UamModel, world: World, gains: FlightGains | None = None,
                 velocity_loop_every: int = 10) -> None:
        self.model = model
        self.world = world
        self.m = world.compile()
        self.d = mujoco.MjData(self.m)
        self.dt = float(self.m.opt.timestep)
        self.nu_arm = model.dof
        self.n_rotors = len(world.rotor_positions)
        self.velocity_loop_every = velocity_loop_every
        self._steps = 0
        self.q_dot_cmd = np.zeros(model.dof)
        self.gripper_closed = False
        self._base_id = self.m.body("base").id
        mass = float(self.m.body_subtreemass[self._base_id])
        self.saturated_steps = 0  # physics steps with a rotor at its thrust limit (the driver reads and resets it)
        self.flight = FlightController(world.rotor_positions, world.rotor_spin, model.description.rotors.torque_coefficient,
                                       model.description.rotors.max_thrust, mass, self._base_inertia(), gains)
        self.arm_qpos = slice(7, 7 + model.dof)
        self.arm_qvel = slice(6, 6 + model.dof)
        self.servo_ctrl = slice(self.n_rotors, self.n_rotors + model.dof)
        adr = self.m.actuator_actadr[self.n_rotors]
        self.servo_act = slice(int(adr), int(adr) + model.dof)  # the servos' integrated position references
        self.finger_ctrl = slice(self.n_rotors + model.dof, self.n_rotors + model.dof + 2)
        self._loop = PhysicsLoop(self.m, self.d, self._base_id, self.flight, velocity_loop_every)

    def _base_inertia(self) -> Array:
        """Rotational inertia of the whole vehicle about the base origin, body axes, at the current q."""
        mujoco.mj_forward(self.m, self.d)
        M = np.zeros((self.m.nv, self.m.nv))
        mujoco.mj_fullM(self.m, self.d, M)
        return M[3:6, 3:6].copy()

    @property
    def time(self) -> float:
        return float(self.d.time)

    def reset(self, state: UamState) -> None:
        """Place the vehicle at ``state`` at rest, the servos holding q, hovering."""
        mujoco.mj_resetData(self.m, self.d)
        self.d.qpos[0:3] = state.position
        self.d.qpos[3:7] = matrix_to_quat(state.R_world_body)
        self.d.qpos[self.arm_qpos] = state.q
        self.q_dot_cmd[:] = 0.0
        self.d.ctrl[self.servo_ctrl] = 0.0
        self.d.act[self.servo_act] = state.q
        self.d.ctrl[self.finger_ctrl] = GRIPPER_OPEN
        self.flight.inertia = self._base_inertia()
        self.flight.reset(state.position, float(state.rpy[2]))
        self.flight.set_command(np.zeros(3), 0.0)
        hover = self.flight.hover_thrust
        self.d.ctrl[: self.n_rotors] = hover
        self.d.act[: self.n_rotors] = hover  # motor filters start at hover thrust
        mujoco.mj_forward(self.m, self.d)
        self._steps = 0

    def command(self, v: Array) -> None:
        """Apply the task layer's ``v* = [o_b_dot (3), omega_z, q_dot (nu)]`` (world-frame ω_z)."""
        v = np.asarray(v, dtype=float)
        self.flight.set_command(v[0:3], float(v[3]))
        self.q_dot_cmd = v[4:].copy()
        self.d.ctrl[self.servo_ctrl] = self.q_dot_cmd

    def close_gripper(self, closed: bool = True) -> None:
        self.gripper_closed = closed
        self.d.ctrl[self.finger_ctrl] = 0.0 if closed else GRIPPER_OPEN

    def truth(self) -> GroundTruth:
        d = self.d
        R = quat_to_matrix(d.qpos[3:7])
        return GroundTruth(d.qpos[0:3].copy(), R, d.qvel[0:3].copy(), d.qvel[3:6].copy(),
                           d.qpos[self.arm_qpos].copy(), d.qvel[self.arm_qvel].copy())

    def step(self) -> None:
        """One physics step (:meth:`advance` of one step without snapshots)."""
        self.advance(1, ())

    def sync_kinematics(self) -> None:
        """Positions and orientations of bodies, geoms, sites and cameras at the current qpos.

        Within a step MuJoCo computes the kinematics before integrating, so after it ``xpos`` and
        ``xmat`` belong to the previous state; a reader of them (the renderer) calls this first.
        """
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_camlight(self.m, self.d)

    def advance(self, nsteps: int, snap_at: Sequence[int]) -> Array:
        """``nsteps`` physics steps with the flight loops; returns the snapshots ``[qpos, qvel,
        sensordata]`` taken before the steps at the offsets ``snap_at`` (increasing, ``nsteps`` =
        after the last; what the gyro and accelerometer columns hold: :meth:`PhysicsLoop.run`).
        """
        snaps, saturated = self._loop.run(self._steps, nsteps, snap_at)
        self._steps += nsteps
        self.saturated_steps += saturated
        return snaps

    @property
    def q_ref(self) -> Array:
        """The arm servos' position references (rad)."""
        return self.d.act[self.servo_act].copy()

    def yaw(self) -> float:
        R = quat_to_matrix(self.d.qpos[3:7])
        return math.atan2(R[1, 0], R[0, 0])

