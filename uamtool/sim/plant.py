"""The simulated UAM: MuJoCo physics with the flight controller and arm servos attached.

:class:`Plant` owns ``MjModel``/``MjData``. Each :meth:`step` runs the attitude loop and one
physics step (1 kHz); the velocity loop runs every ``velocity_loop_every`` steps. Commands
from the task layer arrive through :meth:`command`: world-frame base velocity and yaw rate go
to the flight controller, joint rates go to the arm servos, which integrate them into their
position references inside MuJoCo (``intvelocity`` actuators, clamped to the joint limits).
"""

from __future__ import annotations

import math

import numpy as np

from uamtool.geometry import Array, matrix_to_quat, quat_to_matrix
from uamtool.model import UamModel, UamState
from uamtool.native import lib as _native
from uamtool.native import mujoco_functions
from uamtool.sim.flight import FlightController, FlightGains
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
        import mujoco

        self._mj = mujoco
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
        self._weight = mass * 9.81
        self._R_base = self.d.xmat[self._base_id]
        self.saturated_steps = 0  # physics steps with a rotor at its thrust limit (the driver reads and resets it)
        self.flight = FlightController(world.rotor_positions, world.rotor_spin, model.description.rotors.torque_coefficient,
                                       model.description.rotors.max_thrust, mass, self._base_inertia(), gains)
        self.arm_qpos = slice(7, 7 + model.dof)
        self.arm_qvel = slice(6, 6 + model.dof)
        self.servo_ctrl = slice(self.n_rotors, self.n_rotors + model.dof)
        adr = self.m.actuator_actadr[self.n_rotors]
        self.servo_act = slice(int(adr), int(adr) + model.dof)  # the servos' integrated position references
        self.finger_ctrl = slice(self.n_rotors + model.dof, self.n_rotors + model.dof + 2)
        self.native = True

    def _base_inertia(self) -> Array:
        """Rotational inertia of the whole vehicle about the base origin, body axes, at the current q."""
        mj = self._mj
        mj.mj_forward(self.m, self.d)
        M = np.zeros((self.m.nv, self.m.nv))
        mj.mj_fullM(self.m, self.d, M)
        return M[3:6, 3:6].copy()

    @property
    def time(self) -> float:
        return float(self.d.time)

    def reset(self, state: UamState) -> None:
        """Place the vehicle at ``state`` at rest, the servos holding q, hovering."""
        mj = self._mj
        mj.mj_resetData(self.m, self.d)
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
        mj.mj_forward(self.m, self.d)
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
        """One physics step: mj_step1, velocity loop (every N steps), attitude loop, mj_step2.

        mj_step1 computes the kinematics and centres of mass at the current state, which the
        loops read (``xmat``, ``subtree_com``); after mj_step2 they belong to the previous state,
        so a reader of ``xpos``/``xmat`` (the renderer) calls :meth:`sync_kinematics` first.
        """
        d = self.d
        self._mj.mj_step1(self.m, d)
        R = self._R_base.reshape(3, 3)  # MuJoCo's base orientation at the current qpos
        if self._steps % self.velocity_loop_every == 0:
            self.flight.velocity_loop(d.qpos[0:3], d.qvel[0:3], R, self.dt * self.velocity_loop_every)
        cx, cy, _ = (d.subtree_com[self._base_id] - d.qpos[0:3]).tolist()
        w = self._weight
        tx, ty = cy * w, -cx * w  # r x (M g e_z) in the world; R^T of it in B
        r = R.reshape(9).tolist()
        torque_ff = (r[0] * tx + r[3] * ty, r[1] * tx + r[4] * ty, r[2] * tx + r[5] * ty)
        d.ctrl[: self.n_rotors] = self.flight.attitude_loop(r, d.qvel[3:6].tolist(), self.dt, torque_ff)
        self.saturated_steps += self.flight.saturated
        self._mj.mj_step2(self.m, d)
        self._steps += 1

    def sync_kinematics(self) -> None:
        """Positions and orientations of bodies, geoms, sites and cameras at the current qpos."""
        self._mj.mj_kinematics(self.m, self.d)
        self._mj.mj_camlight(self.m, self.d)

    def advance(self, nsteps: int, snap_at: Array) -> Array:
        """:meth:`step` ``nsteps`` times; returns the snapshots ``[qpos, qvel, sensordata]`` taken
        before the steps at the offsets ``snap_at`` (increasing int64, ``nsteps`` = after the last).

        Runs in ``uamtool._native.plant_advance`` when it is built (the same arithmetic in C:
        ``tests/sim/test_native_plant.py`` checks that both give the same bits), else in Python.
        """
        d = self.d
        nq, nv = self.m.nq, self.m.nv
        snaps = np.empty((len(snap_at), nq + nv + self.m.nsensordata))
        if self.native:
            x = self.flight.state_array()
            self.saturated_steps += _native.plant_advance(  # type: ignore[union-attr]
                self._m_addr, self._d_addr, *self._mj_fns, self._base_id, nsteps, self._steps, d.qpos, d.qvel,
                d.ctrl, d.xmat, d.subtree_com, d.sensordata,
                self.flight.param_array(self.dt, self.velocity_loop_every, self._weight), x, snap_at, snaps)
            self.flight.load_state_array(x)
            self._steps += nsteps
            return snaps
        at = snap_at.tolist()
        j = 0
        for k in range(nsteps + 1):
            while j < len(at) and at[j] == k:
                snaps[j, :nq], snaps[j, nq:nq + nv], snaps[j, nq + nv:] = d.qpos, d.qvel, d.sensordata
                j += 1
            if k < nsteps:
                self.step()
        return snaps

    @property
    def native(self) -> bool:
        """True when :meth:`advance` runs compiled (set False to run the Python reference)."""
        return self._native

    @native.setter
    def native(self, on: bool) -> None:
        fns = mujoco_functions() if on and _native is not None else None
        self._native = fns is not None
        if fns is not None:
            self._mj_fns = fns
            self._m_addr, self._d_addr = int(self.m._address), int(self.d._address)

    @property
    def q_ref(self) -> Array:
        """The arm servos' position references (rad)."""
        return self.d.act[self.servo_act].copy()

    def yaw(self) -> float:
        R = quat_to_matrix(self.d.qpos[3:7])
        return math.atan2(R[1, 0], R[0, 0])
