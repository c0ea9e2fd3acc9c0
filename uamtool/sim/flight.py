"""Flight control below the task layer: velocity loop, attitude loop, rotor mixer.

The task-priority law commands only ``[o_b_dot, omega_z]`` (world frame). Roll and pitch are not
commanded by it: they come out of this controller and the vehicle dynamics, and the measured
rates are fed back to the law as ϖ (Section III of the paper; docs/math.md S.1.3).

* Velocity loop: the velocity reference follows the command with a slew (acceleration) limit, a
  position reference integrates it (so a zero command holds position),
  ``a = k_p (p_ref - p) + k_v (v_ref - v)``, tilt-limited; thrust vector
  ``F = m (a + g e_z)``; desired attitude from ``F`` and the integrated yaw reference.
* Attitude loop (every physics step, 1 kHz): geometric SO(3) PD with an integral term
  (Lee, Leok, McClamroch 2010), plus the feed-forward of the gravity torque of the arm's CoG
  offset from the measured joint positions, as UAM autopilots do.
* Mixer: least-squares allocation of [collective, torques] to rotor thrusts, clipped to
  ``[0, max_thrust]``; saturation is reported.

The loops are written once, here, as functions of plain float64 arrays (:func:`velocity_loop`,
:func:`attitude_loop`, and :func:`control_step`, one physics step's part with the feed-forward):
the parameter vector ``p`` (slots ``P_*``) and the evolving state ``x`` (slots ``X_*``) that
:class:`FlightController` owns. numba compiles these same functions (their ``.py_func`` is the
interpreted original), and :class:`PhysicsLoop` runs them at 1 kHz as MuJoCo's control callback
(a numba ``@cfunc`` installed as ``mjcb_control`` around ``mj_step(m, d, nstep=n)``).

Compilation: everything is ``cache=True``. The first run after a change of this file compiles
for about 5 s on a 2-core machine (9 s under load) and writes numba's cache (``__pycache__``
beside this file, or numba's user cache directory when that is read-only); every later process
loads it in about 0.3 s, on the first physics step. All compiled code sits in this one file because
numba invalidates a cache only when its own source file changes. With ``NUMBA_DISABLE_JIT=1`` the
same functions run interpreted between ``mj_step1`` and ``mj_step2`` (slow; same results).
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from llvmlite import binding as llvm
from llvmlite import ir
from numba import carray, cfunc, config, njit, types
from numba.extending import intrinsic

from uamtool.geometry import Array

__all__ = ["FlightController", "FlightGains", "PhysicsLoop", "attitude_loop", "control_step", "velocity_loop"]

GRAVITY = 9.81

# -- the parameter vector p: gains, mass, thrust limit, inertia (row-major), mixer (rows of 4) --
P_K_POS, P_K_VEL, P_A_H_MAX, P_MAX_POS_ERROR, P_MAX_ACCEL = 0, 1, 2, 3, 4
P_K_ATT, P_K_RATE, P_K_ATT_INT, P_K_YAW, P_K_YAW_RATE, P_MAX_INT = 5, 6, 7, 8, 9, 10
P_MASS, P_MAX_THRUST, P_INERTIA, P_MIXER = 11, 12, 13, 22  # P_INERTIA: 9 slots; P_MIXER: 4 per rotor

# -- the state vector x: references, command, integrator, desired attitude, thrust, saturation --
X_P_REF, X_V_REF, X_V_CMD, X_WZ_CMD, X_YAW_REF, X_INT = 0, 3, 6, 9, 10, 11  # X_INT: roll, pitch
X_R_DES, X_COLLECTIVE, X_SATURATED, X_SIZE = 13, 22, 23, 24  # X_R_DES: 9 slots, row-major


@dataclass(frozen=True)
class FlightGains:
    """Gains of the velocity and attitude loops (attitude gains are per unit inertia)."""

    k_pos: float = 1.5  # 1/s^2
    k_vel: float = 2.5  # 1/s
    max_tilt_deg: float = 25.0
    max_pos_error: float = 0.25  # m, the position reference is kept this close to the vehicle
    max_accel: float = 0.3  # m/s^2, slew limit of the velocity reference (bounds the tilt a command step causes)
    k_att: float = 150.0  # 1/s^2
    k_rate: float = 22.0  # 1/s
    k_att_int: float = 150.0  # 1/s^3
    k_yaw: float = 40.0
    k_yaw_rate: float = 10.0
    max_int: float = 0.2  # rad s


@njit(cache=True)
def velocity_loop(x: Array, p: Array, position: Array, velocity: Array, R: Array, dt: float) -> None:
    """Update the desired attitude and the collective thrust in ``x`` (run at the velocity-loop rate).

    Args:
        x: the state vector (``X_*`` slots), updated in place.
        p: the parameter vector (``P_*`` slots).
        position, velocity: the base's, in the world (3,).
        R: the base attitude, its 9 entries row-major.
        dt: the velocity loop's period (s).
    """
    dv0, dv1, dv2 = x[X_V_CMD] - x[X_V_REF], x[X_V_CMD + 1] - x[X_V_REF + 1], x[X_V_CMD + 2] - x[X_V_REF + 2]
    n = math.sqrt(dv0 * dv0 + dv1 * dv1 + dv2 * dv2)
    step = p[P_MAX_ACCEL] * dt
    if n <= step:
        for i in range(3):
            x[X_V_REF + i] = x[X_V_CMD + i]
    else:
        k = step / n
        x[X_V_REF] += dv0 * k
        x[X_V_REF + 1] += dv1 * k
        x[X_V_REF + 2] += dv2 * k
    for i in range(3):
        x[X_P_REF + i] += x[X_V_REF + i] * dt
    e0, e1, e2 = x[X_P_REF] - position[0], x[X_P_REF + 1] - position[1], x[X_P_REF + 2] - position[2]
    n = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if n > p[P_MAX_POS_ERROR]:  # never let the reference run away from the vehicle
        k = p[P_MAX_POS_ERROR] / n
        e0, e1, e2 = e0 * k, e1 * k, e2 * k
        x[X_P_REF], x[X_P_REF + 1], x[X_P_REF + 2] = position[0] + e0, position[1] + e1, position[2] + e2
    x[X_YAW_REF] += x[X_WZ_CMD] * dt
    kp, kv = p[P_K_POS], p[P_K_VEL]
    a0 = kp * e0 + kv * (x[X_V_REF] - velocity[0])
    a1 = kp * e1 + kv * (x[X_V_REF + 1] - velocity[1])
    a2 = kp * e2 + kv * (x[X_V_REF + 2] - velocity[2])
    # tilt limit: horizontal acceleration at most g tan(max_tilt)
    ah = math.sqrt(a0 * a0 + a1 * a1)
    if ah > p[P_A_H_MAX]:
        k = p[P_A_H_MAX] / ah
        a0, a1 = a0 * k, a1 * k
    # desired attitude (Lee et al.): b3 along the thrust vector, b1 towards the yaw reference
    m = p[P_MASS]
    fx, fy, fz = m * a0, m * a1, m * (a2 + GRAVITY)
    nf = math.sqrt(fx * fx + fy * fy + fz * fz)
    b30, b31, b32 = fx / nf, fy / nf, fz / nf
    c, s = math.cos(x[X_YAW_REF]), math.sin(x[X_YAW_REF])
    b20, b21, b22 = -b32 * s, b32 * c, b30 * s - b31 * c  # b3 x (c, s, 0)
    n2 = math.sqrt(b20 * b20 + b21 * b21 + b22 * b22)
    b20, b21, b22 = b20 / n2, b21 / n2, b22 / n2
    b10, b11, b12 = b21 * b32 - b22 * b31, b22 * b30 - b20 * b32, b20 * b31 - b21 * b30
    d = X_R_DES  # columns b1, b2, b3
    x[d], x[d + 1], x[d + 2] = b10, b20, b30
    x[d + 3], x[d + 4], x[d + 5] = b11, b21, b31
    x[d + 6], x[d + 7], x[d + 8] = b12, b22, b32
    x[X_COLLECTIVE] = fx * R[2] + fy * R[5] + fz * R[8]


@njit(cache=True)
def attitude_loop(x: Array, p: Array, R: Array, omega: Array, torque_ff: Array, dt: float, f: Array) -> bool:
    """Rotor thrusts into ``f`` for the current attitude and body rates (run every physics step).

    Args:
        x: the state vector, updated in place (integrator, ``X_SATURATED``).
        p: the parameter vector.
        R: the base attitude, its 9 entries row-major.
        omega: the body rates (3,), rad/s.
        torque_ff: added to the PD torque (body frame, N m): the autopilot's compensation of the
            gravity torque of the arm's CoG offset, computed from the measured joint positions.
        dt: the physics step (s).
        f: out, one thrust per rotor (N).

    Returns:
        Whether a rotor was outside ``[0, max_thrust]`` before clipping (saturation).
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R[0], R[1], R[2], R[3], R[4], R[5], R[6], R[7], R[8]
    d = X_R_DES
    d00, d01, d02, d10, d11, d12, d20, d21, d22 = x[d], x[d + 1], x[d + 2], x[d + 3], x[d + 4], x[d + 5], x[d + 6], \
        x[d + 7], x[d + 8]
    # M = Rd^T R; e_R = vee(M - M^T) / 2
    m01 = d00 * r01 + d10 * r11 + d20 * r21
    m02 = d00 * r02 + d10 * r12 + d20 * r22
    m10 = d01 * r00 + d11 * r10 + d21 * r20
    m12 = d01 * r02 + d11 * r12 + d21 * r22
    m20 = d02 * r00 + d12 * r10 + d22 * r20
    m21 = d02 * r01 + d12 * r11 + d22 * r21
    m22 = d02 * r02 + d12 * r12 + d22 * r22
    e0, e1, e2 = 0.5 * (m21 - m12), 0.5 * (m02 - m20), 0.5 * (m10 - m01)
    wz = x[X_WZ_CMD]
    w0, w1, w2 = omega[0], omega[1], omega[2]
    ew0, ew1, ew2 = w0 - m20 * wz, w1 - m21 * wz, w2 - m22 * wz  # omega - R^T Rd [0, 0, wz]
    lim = p[P_MAX_INT]
    i0 = min(lim, max(-lim, x[X_INT] + e0 * dt))
    i1 = min(lim, max(-lim, x[X_INT + 1] + e1 * dt))
    x[X_INT], x[X_INT + 1] = i0, i1
    a0 = -p[P_K_ATT] * e0 - p[P_K_RATE] * ew0 - p[P_K_ATT_INT] * i0
    a1 = -p[P_K_ATT] * e1 - p[P_K_RATE] * ew1 - p[P_K_ATT_INT] * i1
    a2 = -p[P_K_YAW] * e2 - p[P_K_YAW_RATE] * ew2
    j = P_INERTIA
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = p[j], p[j + 1], p[j + 2], p[j + 3], p[j + 4], p[j + 5], p[j + 6], \
        p[j + 7], p[j + 8]
    jw0 = j00 * w0 + j01 * w1 + j02 * w2
    jw1 = j10 * w0 + j11 * w1 + j12 * w2
    jw2 = j20 * w0 + j21 * w1 + j22 * w2
    t0 = j00 * a0 + j01 * a1 + j02 * a2 + w1 * jw2 - w2 * jw1 + torque_ff[0]  # J alpha + omega x J omega
    t1 = j10 * a0 + j11 * a1 + j12 * a2 + w2 * jw0 - w0 * jw2 + torque_ff[1]
    t2 = j20 * a0 + j21 * a1 + j22 * a2 + w0 * jw1 - w1 * jw0 + torque_ff[2]
    c, hi = x[X_COLLECTIVE], p[P_MAX_THRUST]
    saturated = False
    for k in range(len(f)):
        mk = P_MIXER + 4 * k
        fk = p[mk] * c + p[mk + 1] * t0 + p[mk + 2] * t1 + p[mk + 3] * t2
        saturated = saturated or fk < 0.0 or fk > hi
        f[k] = fk
    if saturated:
        for k in range(len(f)):
            f[k] = min(hi, max(0.0, f[k]))
    x[X_SATURATED] = 1.0 if saturated else 0.0
    return saturated


@njit(cache=True)
def control_step(step: int, qpos: Array, qvel: Array, R: Array, com: Array, x: Array, p: Array, dt: float,
                 velocity_loop_every: int, thrusts: Array) -> bool:
    """The flight controller's part of physics step ``step``: the rotor thrusts into ``thrusts``.

    Args:
        step: the physics step's number since the plant's reset (the velocity loop runs at the
            multiples of ``velocity_loop_every``).
        qpos, qvel: MuJoCo's, at the current state (the base's free joint first).
        R: the base's orientation at the current state, its 9 entries row-major (``xmat``).
        com: the centre of mass of the base's subtree (the whole vehicle), world (3,).
        x, p: the flight controller's state and parameters.
        dt: the physics step (s).
        velocity_loop_every: the velocity loop's period in physics steps.
        thrusts: out, one per rotor (N).

    Returns:
        Whether the mixer saturated.
    """
    if step % velocity_loop_every == 0:
        velocity_loop(x, p, qpos[0:3], qvel[0:3], R, dt * velocity_loop_every)
    # the feed-forward of the arm's gravity torque: r x (M g e_z) in the world, R^T of it in B
    w = p[P_MASS] * GRAVITY
    tx, ty = (com[1] - qpos[1]) * w, -(com[0] - qpos[0]) * w
    tff = np.empty(3)
    tff[0], tff[1], tff[2] = R[0] * tx + R[3] * ty, R[1] * tx + R[4] * ty, R[2] * tx + R[5] * ty
    return attitude_loop(x, p, R, qvel[3:6], tff, dt, thrusts)


class FlightController:
    """Velocity + attitude control of a multirotor with the given rotor geometry.

    Holds the parameter vector :attr:`p` and the state vector :attr:`x` that :func:`velocity_loop`
    and :func:`attitude_loop` read and write; the properties name their slots.

    Args:
        rotor_positions: (N, 3) rotor positions in the body frame (m).
        rotor_spin: (N,) +1 counter-clockwise seen from above, -1 clockwise.
        torque_coefficient: drag torque per unit thrust (m).
        max_thrust: per-rotor thrust limit (N).
        mass: total vehicle mass including the arm (kg).
        inertia: (3, 3) rotational inertia about the base origin, body axes (kg m^2).
    """

    def __init__(self, rotor_positions: Array, rotor_spin: Array, torque_coefficient: float, max_thrust: float,
                 mass: float, inertia: Array, gains: FlightGains | None = None) -> None:
        g = self.gains = gains or FlightGains()
        pos = np.asarray(rotor_positions, dtype=float)
        self.n_rotors = len(pos)
        #: (4, N) thrusts -> [collective, roll, pitch, yaw torques]
        self.allocation = np.vstack([np.ones(self.n_rotors), pos[:, 1], -pos[:, 0],
                                     np.asarray(rotor_spin) * torque_coefficient])
        self.mixer = np.linalg.pinv(self.allocation)
        self.hover_thrust = mass * GRAVITY / self.n_rotors
        a_h_max = GRAVITY * math.tan(math.radians(g.max_tilt_deg))
        self.p = np.zeros(P_MIXER + 4 * self.n_rotors)
        self.p[:P_INERTIA] = (g.k_pos, g.k_vel, a_h_max, g.max_pos_error, g.max_accel, g.k_att, g.k_rate,
                              g.k_att_int, g.k_yaw, g.k_yaw_rate, g.max_int, mass, max_thrust)
        self.p[P_MIXER:] = self.mixer.reshape(-1)
        self.inertia = inertia
        self.x = np.zeros(X_SIZE)
        self.x[X_R_DES:X_R_DES + 9] = np.eye(3).reshape(-1)
        self.x[X_COLLECTIVE] = mass * GRAVITY
        self.initialized = False

    def reset(self, position: Array, yaw: float) -> None:
        """Hold ``position`` and ``yaw`` from rest: references there, integrator empty."""
        self.x[X_P_REF:X_P_REF + 3] = position
        self.x[X_V_REF:X_V_REF + 3] = 0.0
        self.x[X_YAW_REF] = yaw
        self.x[X_INT:X_INT + 2] = 0.0
        self.initialized = True

    def set_command(self, v_world: Array, omega_z: float) -> None:
        """The task layer's output: base velocity in the world (m/s) and yaw rate about world z (rad/s)."""
        self.x[X_V_CMD:X_V_CMD + 3] = v_world
        self.x[X_WZ_CMD] = omega_z

    def velocity_loop(self, position: Array, velocity: Array, R: Array, dt: float) -> None:
        """:func:`velocity_loop` on this controller (``R`` 3x3 or its 9 entries row-major)."""
        R9 = np.ascontiguousarray(R, dtype=float).reshape(9)
        if not self.initialized:
            self.reset(position, math.atan2(R9[3], R9[0]))
        velocity_loop(self.x, self.p, np.asarray(position, dtype=float), np.asarray(velocity, dtype=float), R9, dt)

    def attitude_loop(self, R: Array, omega_body: Array, dt: float, torque_ff: Array | None = None) -> Array:
        """:func:`attitude_loop` on this controller: the (N,) rotor thrusts."""
        f = np.empty(self.n_rotors)
        tff = np.zeros(3) if torque_ff is None else np.asarray(torque_ff, dtype=float)
        attitude_loop(self.x, self.p, np.ascontiguousarray(R, dtype=float).reshape(9),
                      np.asarray(omega_body, dtype=float), tff, dt, f)
        return f

    @property
    def mass(self) -> float:
        return float(self.p[P_MASS])

    @property
    def max_thrust(self) -> float:
        """Per-rotor thrust limit (N); lowered for a weak-motor fault."""
        return float(self.p[P_MAX_THRUST])

    @max_thrust.setter
    def max_thrust(self, value: float) -> None:
        self.p[P_MAX_THRUST] = value

    @property
    def inertia(self) -> Array:
        """(3, 3) rotational inertia about the base origin (kg m^2), a view into :attr:`p`."""
        return self.p[P_INERTIA:P_INERTIA + 9].reshape(3, 3)

    @inertia.setter
    def inertia(self, J: Array) -> None:
        self.p[P_INERTIA:P_INERTIA + 9] = np.asarray(J, dtype=float).reshape(9)

    @property
    def p_ref(self) -> Array:
        return self.x[X_P_REF:X_P_REF + 3].copy()

    @property
    def v_ref(self) -> Array:
        return self.x[X_V_REF:X_V_REF + 3].copy()

    @property
    def v_cmd(self) -> Array:
        return self.x[X_V_CMD:X_V_CMD + 3].copy()

    @property
    def wz_cmd(self) -> float:
        return float(self.x[X_WZ_CMD])

    @property
    def yaw_ref(self) -> float:
        return float(self.x[X_YAW_REF])

    @property
    def int_att(self) -> Array:
        """The attitude integrator (roll, pitch), rad s."""
        return self.x[X_INT:X_INT + 2].copy()

    @property
    def R_des(self) -> Array:
        """The desired attitude of the last velocity-loop run (3, 3)."""
        return self.x[X_R_DES:X_R_DES + 9].reshape(3, 3).copy()

    @property
    def collective(self) -> float:
        """The collective thrust of the last velocity-loop run (N)."""
        return float(self.x[X_COLLECTIVE])

    @property
    def saturated(self) -> bool:
        """Whether the last attitude-loop run clipped a rotor's thrust."""
        return bool(self.x[X_SATURATED])


# -- the loops inside MuJoCo's step: the control callback --------------------------------------
# The context the callback reads (int64): addresses and sizes of the arrays it works on, counters.
(C_QPOS, C_QVEL, C_CTRL, C_XMAT, C_COM, C_SENSORS, C_X, C_P, C_CONSTS, C_SNAP_AT, C_SNAPS,
 C_NQ, C_NV, C_NSENSORS, C_NROTORS, C_BASE, C_EVERY, C_NSNAP, C_NSTEPS,
 C_STEP, C_K, C_NEXT_SNAP, C_SATURATED_STEPS, C_SIZE) = range(24)

_CONTEXT = np.zeros(C_SIZE, dtype=np.int64)  # one per process, as mjcb_control is
_CONTEXT_LOCK = threading.Lock()
_CONTEXT_SYMBOL = "uamtool_sim_flight_context"
llvm.add_symbol(_CONTEXT_SYMBOL, _CONTEXT.ctypes.data)  # the compiled callback refers to _CONTEXT by this name


@intrinsic
def _context_address(typingctx):  # noqa: ANN001, ANN202 - numba's intrinsic protocol
    """The address of ``_CONTEXT``: the external symbol registered above, resolved when the code is
    loaded (so the compiled callback holds no address and numba can cache it)."""

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        symbol = builder.module.globals.get(_CONTEXT_SYMBOL)
        if symbol is None:
            symbol = ir.GlobalVariable(builder.module, ir.IntType(64), _CONTEXT_SYMBOL)
            symbol.linkage = "external"
        return builder.ptrtoint(symbol, ir.IntType(64))

    return types.int64(), codegen


@intrinsic
def _pointer(typingctx, address):  # noqa: ANN001, ANN202
    """An integer address as a ``void*`` (for :func:`numba.carray`)."""
    if not isinstance(address, types.Integer):
        return None

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        return builder.inttoptr(args[0], context.get_value_type(types.voidptr))

    return types.voidptr(address), codegen


@njit(cache=True)
def _doubles(address: int, n: int) -> Array:
    return carray(_pointer(address), n, np.float64)


@njit(cache=True)
def _on_control(ctx: Array) -> None:
    """One call of the control callback: the snapshots due before this step, then :func:`control_step`."""
    k = ctx[C_K]
    if k >= ctx[C_NSTEPS]:  # not one of the steps PhysicsLoop.run asked for: leave everything alone
        return
    nq, nv, ns = ctx[C_NQ], ctx[C_NV], ctx[C_NSENSORS]
    qpos, qvel = _doubles(ctx[C_QPOS], nq), _doubles(ctx[C_QVEL], nv)
    nsnap, j = ctx[C_NSNAP], ctx[C_NEXT_SNAP]
    if j < nsnap:
        snap_at = carray(_pointer(ctx[C_SNAP_AT]), nsnap, np.int64)
        if snap_at[j] == k:
            snaps = carray(_pointer(ctx[C_SNAPS]), (nsnap, nq + nv + ns), np.float64)
            sensors = _doubles(ctx[C_SENSORS], ns)
            while j < nsnap and snap_at[j] == k:
                snaps[j, 0:nq] = qpos
                snaps[j, nq:nq + nv] = qvel
                snaps[j, nq + nv:] = sensors
                j += 1
            ctx[C_NEXT_SNAP] = j
    base = ctx[C_BASE]
    R = _doubles(ctx[C_XMAT] + 8 * 9 * base, 9)
    com = _doubles(ctx[C_COM] + 8 * 3 * base, 3)
    x, p = _doubles(ctx[C_X], X_SIZE), _doubles(ctx[C_P], P_MIXER + 4 * ctx[C_NROTORS])
    ctrl = _doubles(ctx[C_CTRL], ctx[C_NROTORS])
    dt = _doubles(ctx[C_CONSTS], 1)[0]
    if control_step(ctx[C_STEP] + k, qpos, qvel, R, com, x, p, dt, ctx[C_EVERY], ctrl):
        ctx[C_SATURATED_STEPS] += 1
    ctx[C_K] = k + 1


@functools.cache
def _callback() -> object:
    """The ``mjcb_control`` callback as the ctypes function pointer ``mujoco.set_mjcb_control`` takes
    (compiled on first use, then loaded from numba's cache)."""

    @cfunc(types.void(types.voidptr, types.voidptr), cache=True)
    def on_control(m, d):  # noqa: ANN001, ANN202 - MuJoCo's mjfGeneric(const mjModel*, mjData*)
        _on_control(carray(_pointer(_context_address()), C_SIZE, np.int64))

    return on_control.ctypes


class PhysicsLoop:
    """MuJoCo physics steps with a :class:`FlightController` run inside each (``mjcb_control``).

    :meth:`run` installs the compiled control callback, calls ``mujoco.mj_step(m, d, nstep=n)``
    and restores the previous callback (also on errors): ``mjcb_control`` is process-global, so it
    is ours only for the duration of that call, and a lock keeps two loops of one process from
    stepping at once. MuJoCo calls the callback in each step after the position and velocity
    stages (kinematics, centres of mass, sensors of those stages at the current state) and before
    the actuation (with the model's ``implicitfast`` integrator, once per step). It finds the arrays
    through their public numpy views (``d.qpos``, ``d.ctrl``, ...: their ``.ctypes.data``
    addresses), which live as long as ``d``, and through this loop's own buffers.

    Args:
        m, d: the model and its data (rotor thrust actuators first in ``ctrl``).
        base_id: the id of the multirotor's body (free joint first in ``qpos``).
        flight: the controller whose ``x`` and ``p`` the loops update.
        velocity_loop_every: the velocity loop's period in physics steps.
    """

    def __init__(self, m: mujoco.MjModel, d: mujoco.MjData, base_id: int, flight: FlightController,
                 velocity_loop_every: int) -> None:
        self.m, self.d = m, d
        self._consts = np.array([float(m.opt.timestep)])
        self._arrays = (d.qpos, d.qvel, d.ctrl, d.xmat, d.subtree_com, d.sensordata, flight.x, flight.p, self._consts)
        if not all(a.flags.c_contiguous and a.dtype == np.float64 for a in self._arrays):
            raise ValueError("PhysicsLoop needs C-contiguous float64 arrays")
        self._context = np.zeros(C_SIZE, dtype=np.int64)
        self._context[C_QPOS:C_CONSTS + 1] = [a.ctypes.data for a in self._arrays]
        self._context[C_NQ:C_EVERY + 1] = (m.nq, m.nv, m.nsensordata, flight.n_rotors, base_id, velocity_loop_every)
        self._row = m.nq + m.nv + m.nsensordata
        self._reserve(16)

    def _reserve(self, n: int) -> None:
        """Snapshot buffers for ``n`` rows (the callback writes into them: their addresses go into the context)."""
        self._snap_at = np.zeros(n, dtype=np.int64)
        self._snaps = np.zeros((n, self._row))
        self._context[C_SNAP_AT], self._context[C_SNAPS] = self._snap_at.ctypes.data, self._snaps.ctypes.data

    def run(self, step: int, nsteps: int, snap_at: Sequence[int]) -> tuple[Array, int]:
        """Physics steps ``step .. step + nsteps - 1`` and the snapshots ``[qpos, qvel, sensordata]``
        before the steps at the offsets ``snap_at`` (increasing, within ``0..nsteps``; ``nsteps`` =
        after the last).

        A snapshot before a step is taken when the callback runs in it, so its ``sensordata``
        holds the position- and velocity-stage sensors (the gyro) of the current state and the
        acceleration-stage ones (the accelerometer) of the previous step; a snapshot at ``nsteps``
        holds ``sensordata`` as the last step left it.

        Returns:
            ``(snapshots, saturated)``: one row per offset, and in how many steps the mixer saturated.
        """
        n = len(snap_at)
        if n > len(self._snap_at):
            self._reserve(2 * n)
        offsets = self._snap_at[:n]
        offsets[:] = snap_at
        if not _offsets_increase_within(offsets, nsteps):
            raise ValueError(f"snapshot offsets must increase within 0..{nsteps}, got {offsets.tolist()}")
        if config.DISABLE_JIT:
            taken, saturated = self._run_interpreted(step, nsteps, offsets)
        else:
            with _CONTEXT_LOCK:
                ctx = _CONTEXT
                ctx[:] = self._context
                ctx[C_NSNAP], ctx[C_NSTEPS], ctx[C_STEP] = n, nsteps, step
                if nsteps > 0:
                    previous = mujoco.get_mjcb_control()
                    mujoco.set_mjcb_control(_callback())
                    try:
                        mujoco.mj_step(self.m, self.d, nstep=nsteps)
                    finally:
                        mujoco.set_mjcb_control(previous)
                done, taken, saturated = ctx[C_K], ctx[C_NEXT_SNAP], ctx[C_SATURATED_STEPS]
            if done != nsteps:
                raise RuntimeError(f"the control callback ran {done} times in {nsteps} physics steps")
        snaps = self._snaps[:n].copy()
        if taken < n:  # after the last step
            qpos, qvel, sensordata = self._arrays[0], self._arrays[1], self._arrays[5]
            nq, nv = qpos.shape[0], qvel.shape[0]
            snaps[taken:, :nq], snaps[taken:, nq:nq + nv], snaps[taken:, nq + nv:] = qpos, qvel, sensordata
        return snaps, int(saturated)

    def _run_interpreted(self, step: int, nsteps: int, offsets: Array) -> tuple[int, int]:
        """:meth:`run` with numba switched off (``NUMBA_DISABLE_JIT=1``, for debugging): the same
        functions, interpreted, between ``mj_step1`` and ``mj_step2``, where MuJoCo would call the
        callback (no callback is installed meanwhile)."""
        m, d, ctx = self.m, self.d, self._context
        x, p, dt = self._arrays[6], self._arrays[7], float(self._consts[0])
        base, every, n_rotors = int(ctx[C_BASE]), int(ctx[C_EVERY]), int(ctx[C_NROTORS])
        nq, nv = m.nq, m.nv
        thrusts = np.empty(n_rotors)
        j = saturated = 0
        previous = mujoco.get_mjcb_control()
        mujoco.set_mjcb_control(None)
        try:
            for k in range(nsteps):
                mujoco.mj_step1(m, d)
                while j < len(offsets) and offsets[j] == k:
                    row = self._snaps[j]
                    row[:nq], row[nq:nq + nv], row[nq + nv:] = d.qpos, d.qvel, d.sensordata
                    j += 1
                saturated += control_step(step + k, d.qpos, d.qvel, d.xmat[base], d.subtree_com[base], x, p, dt,
                                          every, thrusts)
                d.ctrl[:n_rotors] = thrusts
                mujoco.mj_step2(m, d)
        finally:
            mujoco.set_mjcb_control(previous)
        return j, saturated


@njit(cache=True)
def _offsets_increase_within(offsets: Array, nsteps: int) -> bool:
    last = 0
    for k in offsets:
        if k < last or k > nsteps:
            return False
        last = k
    return True
