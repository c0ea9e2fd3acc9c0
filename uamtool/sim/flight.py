"""Flight control below the task layer: velocity loop, attitude loop, rotor mixer.

The task-priority law commands only ``[o_b_dot, omega_z]`` (world frame). Roll and pitch are not
commanded by it: they come out of this controller and the vehicle dynamics, and the measured
rates are fed back to the law as ϖ (Section III of the paper; MATH.md S.1.3).

* Velocity loop: a position reference integrates the commanded velocity (so a zero command
  holds position), ``a = k_p (p_ref - p) + k_v (v* - v)``, tilt-limited; thrust vector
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
        self.hover_thrust = mass * GRAVITY / len(p)
        self.p_ref: Array | None = None
        self.yaw_ref = 0.0
        self.v_cmd = np.zeros(3)
        self.wz_cmd = 0.0
        self.int_att = np.zeros(2)
        self.R_des = np.eye(3)
        self.collective = mass * GRAVITY
        self.saturated = False

    def reset(self, position: Array, yaw: float) -> None:
        self.p_ref = np.array(position, dtype=float)
        self.yaw_ref = yaw
        self.int_att[:] = 0.0

    def set_command(self, v_world: Array, omega_z: float) -> None:
        """The task layer's output: base velocity in the world (m/s) and yaw rate about world z (rad/s)."""
        self.v_cmd = np.asarray(v_world, dtype=float).copy()
        self.wz_cmd = float(omega_z)

    def velocity_loop(self, position: Array, velocity: Array, R: Array, dt: float) -> None:
        """Update the desired attitude and collective thrust (run at the velocity-loop rate)."""
        g = self.gains
        if self.p_ref is None:
            self.reset(position, math.atan2(R[1, 0], R[0, 0]))
        self.p_ref = self.p_ref + self.v_cmd * dt
        err = self.p_ref - position
        n = np.linalg.norm(err)
        if n > g.max_pos_error:  # never let the reference run away from the vehicle
            err *= g.max_pos_error / n
            self.p_ref = position + err
        self.yaw_ref += self.wz_cmd * dt
        a = g.k_pos * err + g.k_vel * (self.v_cmd - velocity)
        # tilt limit: horizontal acceleration at most g tan(max_tilt)
        a_h_max = GRAVITY * math.tan(math.radians(g.max_tilt_deg))
        ah = np.hypot(a[0], a[1])
        if ah > a_h_max:
            a[:2] *= a_h_max / ah
        F = self.mass * (a + np.array([0.0, 0.0, GRAVITY]))
        b3 = F / np.linalg.norm(F)
        b1c = np.array([math.cos(self.yaw_ref), math.sin(self.yaw_ref), 0.0])
        b2 = np.cross(b3, b1c)
        b2 /= np.linalg.norm(b2)
        self.R_des = np.column_stack([np.cross(b2, b3), b2, b3])
        self.collective = float(F @ R[:, 2])

    def attitude_loop(self, R: Array, omega_body: Array, dt: float, torque_ff: Array | None = None) -> Array:
        """Rotor thrusts (N,) for the current attitude and body rates (run every physics step).

        ``torque_ff`` (body frame, N m) is added to the PD torque: the autopilot's compensation of the
        gravity torque of the arm's CoG offset, computed from the measured joint positions.
        Written with scalar arithmetic: it runs at 1 kHz and dominates the simulator's cost.
        """
        g = self.gains
        Rd = self.R_des
        # E = Rd^T R - R^T Rd is skew; e_R = vee(E) / 2
        M = Rd.T @ R
        e0 = 0.5 * (M[2, 1] - M[1, 2])
        e1 = 0.5 * (M[0, 2] - M[2, 0])
        e2 = 0.5 * (M[1, 0] - M[0, 1])
        # desired body rate: R^T Rd [0, 0, wz] = M^T [0, 0, wz]
        wz = self.wz_cmd
        w0, w1, w2 = float(omega_body[0]), float(omega_body[1]), float(omega_body[2])
        ew0, ew1, ew2 = w0 - M[2, 0] * wz, w1 - M[2, 1] * wz, w2 - M[2, 2] * wz
        lim = g.max_int
        i0 = min(lim, max(-lim, self.int_att[0] + e0 * dt))
        i1 = min(lim, max(-lim, self.int_att[1] + e1 * dt))
        self.int_att[0], self.int_att[1] = i0, i1
        acc = np.array([-g.k_att * e0 - g.k_rate * ew0 - g.k_att_int * i0,
                        -g.k_att * e1 - g.k_rate * ew1 - g.k_att_int * i1,
                        -g.k_yaw * e2 - g.k_yaw_rate * ew2])
        J = self.inertia
        Jw = J @ omega_body
        tau = J @ acc
        tau[0] += w1 * Jw[2] - w2 * Jw[1]
        tau[1] += w2 * Jw[0] - w0 * Jw[2]
        tau[2] += w0 * Jw[1] - w1 * Jw[0]
        if torque_ff is not None:
            tau += torque_ff
        wrench = np.array([self.collective, tau[0], tau[1], tau[2]])
        f = self.mixer @ wrench
        lo, hi = f.min(), f.max()
        self.saturated = bool(lo < 0.0 or hi > self.max_thrust)
        return np.clip(f, 0.0, self.max_thrust) if self.saturated else f
