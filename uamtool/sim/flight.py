"""Flight control below the task layer: velocity loop, attitude loop, rotor mixer.

The task-priority law commands only ``[o_b_dot, omega_z]`` (world frame). Roll and pitch are not
commanded by it: they come out of this controller and the vehicle dynamics, and the measured
rates are fed back to the law as ϖ (Section III of the paper; MATH.md S.1.3).

* Velocity loop: the velocity reference follows the command with a slew (acceleration) limit, a
  position reference integrates it (so a zero command holds position),
  ``a = k_p (p_ref - p) + k_v (v_ref - v)``, tilt-limited; thrust vector
  ``F = m (a + g e_z)``; desired attitude from ``F`` and the integrated yaw reference.
* Attitude loop (every physics step, 1 kHz): geometric SO(3) PD with an integral term
  (Lee, Leok, McClamroch 2010), plus the feed-forward of the gravity torque of the arm's CoG
  offset from the measured joint positions, as UAM autopilots do.
* Mixer: least-squares allocation of [collective, torques] to rotor thrusts, clipped to
  ``[0, max_thrust]``; saturation is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uamtool.geometry import Array

__all__ = ["FlightController", "FlightGains"]

GRAVITY = 9.81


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


class FlightController:
    """Velocity + attitude control of a multirotor with the given rotor geometry.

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
        self.gains = gains or FlightGains()
        self.mass = mass
        self.inertia = np.asarray(inertia, dtype=float)
        self.max_thrust = max_thrust
        p = np.asarray(rotor_positions, dtype=float)
        A = np.vstack([np.ones(len(p)), p[:, 1], -p[:, 0], np.asarray(rotor_spin) * torque_coefficient])
        self.allocation = A
        self.mixer = np.linalg.pinv(A)
        self._mixer_rows = self.mixer.tolist()
        self.hover_thrust = mass * GRAVITY / len(p)
        self.p_ref: Array | None = None
        self.yaw_ref = 0.0
        self.v_cmd = np.zeros(3)
        self.v_ref = np.zeros(3)
        self.wz_cmd = 0.0
        self._int0 = self._int1 = 0.0
        self.R_des = np.eye(3)
        self.collective = mass * GRAVITY
        self.saturated = False

    def reset(self, position: Array, yaw: float) -> None:
        self.p_ref = np.array(position, dtype=float)
        self.v_ref = np.zeros(3)
        self.yaw_ref = yaw
        self._int0 = self._int1 = 0.0

    def set_command(self, v_world: Array, omega_z: float) -> None:
        """The task layer's output: base velocity in the world (m/s) and yaw rate about world z (rad/s)."""
        self.v_cmd = np.asarray(v_world, dtype=float).copy()
        self.wz_cmd = float(omega_z)

    def velocity_loop(self, position: Array, velocity: Array, R: Array, dt: float) -> None:
        """Update the desired attitude and collective thrust (run at the velocity-loop rate)."""
        g = self.gains
        if self.p_ref is None:
            self.reset(position, math.atan2(R[1, 0], R[0, 0]))
        # scalar arithmetic, in the order uamtool/_native.c repeats it (same bits on both paths)
        vc, vr, pr = self.v_cmd.tolist(), self.v_ref.tolist(), self.p_ref.tolist()
        pos, vel = position.tolist(), velocity.tolist()
        dv = [vc[i] - vr[i] for i in range(3)]
        n = math.sqrt(dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2])
        step = g.max_accel * dt
        if n <= step:
            vr = list(vc)
        else:
            k = step / n
            vr = [vr[i] + dv[i] * k for i in range(3)]
        pr = [pr[i] + vr[i] * dt for i in range(3)]
        err = [pr[i] - pos[i] for i in range(3)]
        n = math.sqrt(err[0] * err[0] + err[1] * err[1] + err[2] * err[2])
        if n > g.max_pos_error:  # never let the reference run away from the vehicle
            k = g.max_pos_error / n
            err = [e * k for e in err]
            pr = [pos[i] + err[i] for i in range(3)]
        self.v_ref, self.p_ref = np.array(vr), np.array(pr)
        self.yaw_ref += self.wz_cmd * dt
        a = [g.k_pos * err[i] + g.k_vel * (vr[i] - vel[i]) for i in range(3)]
        # tilt limit: horizontal acceleration at most g tan(max_tilt)
        a_h_max = GRAVITY * math.tan(math.radians(g.max_tilt_deg))
        ah = math.sqrt(a[0] * a[0] + a[1] * a[1])
        if ah > a_h_max:
            k = a_h_max / ah
            a[0], a[1] = a[0] * k, a[1] * k
        # desired attitude (Lee et al.): b3 along the thrust vector, b1 towards the yaw reference
        fx, fy, fz = self.mass * a[0], self.mass * a[1], self.mass * (a[2] + GRAVITY)
        nf = math.sqrt(fx * fx + fy * fy + fz * fz)
        b3 = (fx / nf, fy / nf, fz / nf)
        c, s = math.cos(self.yaw_ref), math.sin(self.yaw_ref)
        b2 = (-b3[2] * s, b3[2] * c, b3[0] * s - b3[1] * c)  # b3 x (c, s, 0)
        n2 = math.sqrt(b2[0] ** 2 + b2[1] ** 2 + b2[2] ** 2)
        b2 = (b2[0] / n2, b2[1] / n2, b2[2] / n2)
        b1 = (b2[1] * b3[2] - b2[2] * b3[1], b2[2] * b3[0] - b2[0] * b3[2], b2[0] * b3[1] - b2[1] * b3[0])
        self.R_des = np.array([[b1[0], b2[0], b3[0]], [b1[1], b2[1], b3[1]], [b1[2], b2[2], b3[2]]])
        self.collective = fx * float(R[0, 2]) + fy * float(R[1, 2]) + fz * float(R[2, 2])

    def attitude_loop(self, R: Array, omega_body: Array, dt: float, torque_ff: Array | None = None) -> list[float]:
        """Rotor thrusts (N,) for the current attitude and body rates (run every physics step).

        ``R`` is the 3x3 attitude (or its 9 entries row-major), ``omega_body`` the body rates,
        ``torque_ff`` (body frame, N m) is added to the PD torque: the autopilot's compensation
        of the gravity torque of the arm's CoG offset, computed from the measured joint positions.
        Scalar arithmetic throughout: this runs at 1 kHz and dominates the simulator's cost.
        """
        g = self.gains
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = np.asarray(R, dtype=float).reshape(9).tolist()
        d00, d01, d02, d10, d11, d12, d20, d21, d22 = self._R_des_list
        # M = Rd^T R; e_R = vee(M - M^T) / 2
        m01 = d00 * r01 + d10 * r11 + d20 * r21
        m02 = d00 * r02 + d10 * r12 + d20 * r22
        m10 = d01 * r00 + d11 * r10 + d21 * r20
        m12 = d01 * r02 + d11 * r12 + d21 * r22
        m20 = d02 * r00 + d12 * r10 + d22 * r20
        m21 = d02 * r01 + d12 * r11 + d22 * r21
        m22 = d02 * r02 + d12 * r12 + d22 * r22
        e0, e1, e2 = 0.5 * (m21 - m12), 0.5 * (m02 - m20), 0.5 * (m10 - m01)
        wz = self.wz_cmd
        w0, w1, w2 = (float(x) for x in omega_body)
        ew0, ew1, ew2 = w0 - m20 * wz, w1 - m21 * wz, w2 - m22 * wz  # omega - R^T Rd [0, 0, wz]
        lim = g.max_int
        i0 = min(lim, max(-lim, self._int0 + e0 * dt))
        i1 = min(lim, max(-lim, self._int1 + e1 * dt))
        self._int0, self._int1 = i0, i1
        a0 = -g.k_att * e0 - g.k_rate * ew0 - g.k_att_int * i0
        a1 = -g.k_att * e1 - g.k_rate * ew1 - g.k_att_int * i1
        a2 = -g.k_yaw * e2 - g.k_yaw_rate * ew2
        j00, j01, j02, j10, j11, j12, j20, j21, j22 = self._J_list
        jw0 = j00 * w0 + j01 * w1 + j02 * w2
        jw1 = j10 * w0 + j11 * w1 + j12 * w2
        jw2 = j20 * w0 + j21 * w1 + j22 * w2
        t0 = j00 * a0 + j01 * a1 + j02 * a2 + w1 * jw2 - w2 * jw1
        t1 = j10 * a0 + j11 * a1 + j12 * a2 + w2 * jw0 - w0 * jw2
        t2 = j20 * a0 + j21 * a1 + j22 * a2 + w0 * jw1 - w1 * jw0
        if torque_ff is not None:
            f0, f1, f2 = (float(x) for x in torque_ff)
            t0, t1, t2 = t0 + f0, t1 + f1, t2 + f2
        c = self.collective
        hi = self.max_thrust
        f = [m0 * c + m1 * t0 + m2 * t1 + m3 * t2 for m0, m1, m2, m3 in self._mixer_rows]
        self.saturated = min(f) < 0.0 or max(f) > hi
        if self.saturated:
            f = [min(hi, max(0.0, x)) for x in f]
        return f

    # -- the compiled plant step (uamtool/_native.c plant_advance) reads and writes these arrays --
    def param_array(self, dt: float, velocity_loop_every: int, weight: float) -> Array:
        """Gains, mass, timing, inertia and mixer in the layout of ``_native.c`` (``FP_*``)."""
        g = self.gains
        a_h_max = GRAVITY * math.tan(math.radians(g.max_tilt_deg))
        return np.array([g.k_pos, g.k_vel, a_h_max, g.max_pos_error, g.max_accel, g.k_att, g.k_rate, g.k_att_int,
                         g.k_yaw, g.k_yaw_rate, g.max_int, self.mass, weight, dt, velocity_loop_every,
                         len(self._mixer_rows), *self._J_list, *(x for row in self._mixer_rows for x in row)])

    def state_array(self) -> Array:
        """The evolving state in the layout of ``_native.c`` (``FS_*``)."""
        assert self.p_ref is not None
        return np.array([*self.p_ref.tolist(), *self.v_ref.tolist(), *self.v_cmd.tolist(), self.wz_cmd, self.yaw_ref,
                         self._int0, self._int1, *self._R_des_list, self.collective, float(self.saturated),
                         self.max_thrust])

    def load_state_array(self, x: Array) -> None:
        """The inverse of :meth:`state_array` (``max_thrust`` and the command are inputs: not read back)."""
        k = x.tolist()
        self.p_ref, self.v_ref = np.array(k[0:3]), np.array(k[3:6])
        self.yaw_ref, self._int0, self._int1 = k[10], k[11], k[12]
        self._R_des_list = k[13:22]
        self._R_des = np.array(self._R_des_list).reshape(3, 3)
        self.collective, self.saturated = k[22], k[23] != 0.0

    @property
    def int_att(self) -> Array:
        """The attitude integrator (roll, pitch), rad s."""
        return np.array([self._int0, self._int1])

    @property
    def inertia(self) -> Array:
        return self._J

    @inertia.setter
    def inertia(self, J: Array) -> None:
        self._J = np.asarray(J, dtype=float)
        self._J_list = self._J.reshape(9).tolist()

    @property
    def R_des(self) -> Array:
        return self._R_des

    @R_des.setter
    def R_des(self, R: Array) -> None:
        self._R_des = np.asarray(R, dtype=float)
        self._R_des_list = self._R_des.reshape(9).tolist()
