"""All tasks of one control step at once: the controller's hot path.

The task classes of :mod:`uamtool.control.tasks` are the reference (one task, one
:class:`~uamtool.control.tasks.TaskValue`, documented formulas). :class:`TaskKernel` computes the
same sigma, J and Jbar for every task of the stack from one :func:`~uamtool.control.tasks.task_frame`
with scalar arithmetic and a single matrix product for all joint columns, because a camera-rate
controller on a small onboard computer should not spend its budget on small-array overheads.
``tests/control/test_kernel.py`` checks it against the task classes to 1e-12.

Rows it can assemble (names as in the stack): ``position``, ``orientation``, ``fov``, ``cog``,
``joint_limits`` (with a joint mask), ``joint_limit_<k>`` (1-based k), ``position_vector``
(3 rows), ``orientation_vector`` (3 rows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.tasks.base import task_frame
from uamtool.control.tasks.field_of_view import MIN_DEPTH
from uamtool.control.tasks.gripper_orientation import quat_wxyz
from uamtool.control.tasks.joint_limits import _limits_of
from uamtool.geometry import Array
from uamtool.model import UamModel, UamState
from uamtool.native import lib as _native

__all__ = ["KernelValues", "TaskKernel"]


@dataclass(slots=True)
class KernelValues:
    """Errors and gradients of every task at one state (floats; SI units).

    ``e_p`` (m), ``e_o`` (hemisphere-fixed) and ``delta_eta`` (>= 0), ``e_c`` (None without a
    centroid), ``e_g`` (m, horizontal), ``e_q`` (rad, (nu,)), the joint distances ``d``, the FoV
    gradients, and the norms ``e_p_norm``, ``e_o_norm``, ``e_o_deg`` (theta~ =
    2 atan2(||e_o||, delta_eta)), ``e_s_norm`` (NaN without a centroid), ``e_g_norm``
    (MATH.md S.2). ``arm_blocks`` is :attr:`TaskFrame.arm_blocks`; ``buf`` the same values in
    the layout of ``uamtool/_native.c`` (compiled path only).
    """

    arm_blocks: Array
    e_p: tuple[float, float, float]
    v_target: tuple[float, float, float]
    e_o: tuple[float, float, float]
    delta_eta: float
    e_c: tuple[float, float] | None
    fov_base: tuple[float, float, float, float, float, float]
    e_g: tuple[float, float]
    r_e: tuple[float, float, float]
    r_g_z: float
    e_q: Array
    d: Array

    e_p_norm: float
    e_o_norm: float
    e_o_deg: float
    e_s_norm: float
    e_g_norm: float
    buf: Array | None = None


class TaskKernel:
    """Evaluate the tasks of a stack together (see the module docstring).

    Args:
        model: the vehicle.
        fov_desired: ``s_c*`` of the FoV task.
    """

    def __init__(self, model: UamModel, fov_desired: ArrayLike = (0.0, -0.1)) -> None:
        self.model = model
        self.nu = model.dof
        self.n = 4 + model.dof
        self.sx, self.sy = (float(x) for x in np.asarray(fov_desired, dtype=float).reshape(2))
        lo, hi, self.q_mid, self.w_l = _limits_of(model)
        self.range = hi - lo
        T_bc = model.description.camera.T_body_cam
        self._cam = np.ascontiguousarray(np.c_[T_bc[0:3, 3:4], T_bc[0:3, 0:3]], dtype=float)
        self._fov = np.array([self.sx, self.sy])
        self._codes: dict[tuple[str, ...], tuple[Array, int]] = {}
        self.native = _native is not None  # False: the Python reference (tests compare the two)

    def evaluate(self, state: UamState, p_target: ArrayLike, q_target: ArrayLike, v_target: ArrayLike | None = None,
                 p_world_centroid: ArrayLike | None = None, T_world_ee: ArrayLike | None = None) -> KernelValues:
        """Errors and gradients of all tasks.

        Args:
            state: the state.
            p_target: (3,) ``o_e*`` (m). q_target: (4,) unit quaternion (w, x, y, z) of ``R_e*``.
            v_target: (3,) ``o_e*_dot`` (m/s) or None.
            p_world_centroid: (3,) marker centroid in the world, or None (no FoV).
            T_world_ee: (4, 4) measured gripper pose for e_p and e_o, or None (kinematics).
        """
        if self.native:
            return self._evaluate_native(state, p_target, q_target, v_target, p_world_centroid, T_world_ee)
        f = task_frame(self.model, state)
        # columns of f.vectors: R_world_ee (0:3) | r_e | r_g | t_cam | R_world_cam (6:9)
        V0, V1, V2 = f.vectors.tolist()
        ox, oy, oz = state.position.tolist()
        rex, rey, rez = V0[3], V1[3], V2[3]
        px, py, pz = np.asarray(p_target, dtype=float).tolist()
        if T_world_ee is None:
            Wl = [V0[0:3], V1[0:3], V2[0:3]]
            e_p = (px - ox - rex, py - oy - rey, pz - oz - rez)
        else:
            T_m = np.asarray(T_world_ee, dtype=float)
            Wl = T_m[0:3, 0:3].tolist()
            mx, my, mz = T_m[0:3, 3].tolist()
            e_p = (px - mx, py - my, pz - mz)
        vt = (0.0, 0.0, 0.0) if v_target is None else tuple(np.asarray(v_target, dtype=float).tolist())
        we, xe, ye, ze = quat_wxyz(Wl)
        wd, xd, yd, zd = np.asarray(q_target, dtype=float).tolist()
        e_o = (we * xd - wd * xe - (yd * ze - zd * ye), we * yd - wd * ye - (zd * xe - xd * ze),
               we * zd - wd * ze - (xd * ye - yd * xe))
        de = we * wd + xe * xd + ye * yd + ze * zd
        if de < 0.0:
            e_o, de = (-e_o[0], -e_o[1], -e_o[2]), -de
        e_c, fov_base = None, (0.0,) * 6
        if p_world_centroid is not None:
            Rc = [V0[6:9], V1[6:9], V2[6:9]]
            tx, ty, tz = V0[5], V1[5], V2[5]
            qx, qy, qz = np.asarray(p_world_centroid, dtype=float).tolist()
            dx, dy, dz = qx - ox - tx, qy - oy - ty, qz - oz - tz
            cx = Rc[0][0] * dx + Rc[1][0] * dy + Rc[2][0] * dz
            cy = Rc[0][1] * dx + Rc[1][1] * dy + Rc[2][1] * dz
            cz = Rc[0][2] * dx + Rc[1][2] * dy + Rc[2][2] * dz
            iz = 1.0 / max(cz, MIN_DEPTH)
            X, Y = cx * iz, cy * iz
            ex, ey = self.sx - X, self.sy - Y
            hp = (2.0 * ex * iz, 2.0 * ey * iz, -2.0 * iz * (ex * X + ey * Y))
            ho = (-2.0 * (ex * X * Y + ey * (1.0 + Y * Y)), 2.0 * (ex * (1.0 + X * X) + ey * X * Y),
                  -2.0 * (ex * Y - ey * X))
            gb = [Rc[i][0] * hp[0] + Rc[i][1] * hp[1] + Rc[i][2] * hp[2] for i in range(3)]
            go = [Rc[i][0] * ho[0] + Rc[i][1] * ho[1] + Rc[i][2] * ho[2] for i in range(3)]
            fov_base = (gb[0], gb[1], gb[2], go[0] + ty * gb[2] - tz * gb[1], go[1] + tz * gb[0] - tx * gb[2],
                        go[2] + tx * gb[1] - ty * gb[0])
            e_c = (ex, ey)
        rgx, rgy, rgz = V0[4], V1[4], V2[4]
        e_q = self.q_mid - state.q
        d = 0.5 - np.abs(e_q) / self.range
        e_o_norm = math.sqrt(e_o[0] * e_o[0] + e_o[1] * e_o[1] + e_o[2] * e_o[2])
        return KernelValues(f.arm_blocks, e_p, vt, e_o, de, e_c, fov_base, (-rgx, -rgy), (rex, rey, rez), rgz, e_q, d,
                            math.sqrt(e_p[0] * e_p[0] + e_p[1] * e_p[1] + e_p[2] * e_p[2]), e_o_norm,
                            math.degrees(2.0 * math.atan2(e_o_norm, de)),
                            math.nan if e_c is None else math.hypot(e_c[0], e_c[1]), math.hypot(rgx, rgy))

    def _evaluate_native(self, state: UamState, p_target: ArrayLike, q_target: ArrayLike,
                         v_target: ArrayLike | None, p_world_centroid: ArrayLike | None,
                         T_world_ee: ArrayLike | None) -> KernelValues:
        """:meth:`evaluate` by ``_native.kernel_evaluate`` (the same formulas in C)."""
        arm = self.model.arm(state.q)
        nu = self.nu
        R = np.empty(9)
        blocks = np.empty((9, nu))
        V = np.empty(27)
        buf = np.empty(30)
        eqd = np.empty(2 * nu)
        c = np.ascontiguousarray  # float64, C order: what the C code reads (a view may be strided)
        f64 = np.float64
        _native.kernel_evaluate(  # type: ignore[union-attr]
            nu, c(state.rpy, f64), c(state.position, f64), c(state.q, f64), arm.J_body_ee, arm.J_body_cog,
            arm.T_body_ee, arm.p_body_cog, self._cam, c(p_target, f64), c(q_target, f64),
            _EMPTY3 if v_target is None else c(v_target, f64),
            _EMPTY if p_world_centroid is None else c(p_world_centroid, f64),
            _EMPTY if T_world_ee is None else c(T_world_ee, f64), self._fov, self.q_mid, self.range, R, blocks, V,
            buf, eqd)
        k = buf.tolist()
        has_c = k[12] != 0.0
        return KernelValues(blocks, (k[0], k[1], k[2]), (k[3], k[4], k[5]), (k[6], k[7], k[8]), k[9],
                            (k[10], k[11]) if has_c else None, tuple(k[13:19]), (k[19], k[20]),  # type: ignore[arg-type]
                            (k[21], k[22], k[23]), k[24], eqd[:nu], eqd[nu:], k[25], k[26], k[27], k[28], k[29], buf)

    def assemble(self, kv: KernelValues, rows: list[str], joint_mask: Array | None = None
                 ) -> tuple[Array, Array, list[float], list[float]]:
        """``(J (m, n), Jbar (m, 2), value (m,), dvalue_dt (m,))`` for the named rows, in order.

        ``value`` is sigma for the scalar tasks and the error components for the vector ones.
        """
        if kv.buf is not None and self.native:
            return self._assemble_native(kv, rows, joint_mask)
        nu, n = self.nu, self.n
        # one list per row: 4 base columns | 9 coefficients of [J_qP; J_qO; J_g] | 2 of Jbar
        X: list[list[float]] = []
        value: list[float] = []
        ff: list[float] = []
        joint_rows: list[tuple[int, Array]] = []
        epx, epy, epz = kv.e_p
        eox, eoy, eoz = kv.e_o
        rx, ry, rz = kv.r_e
        for name in rows:
            if name == "position":
                ax, ay, az = -2.0 * epx, -2.0 * epy, -2.0 * epz
                X.append([ax, ay, az, 2 * (epx * ry - epy * rx), ax, ay, az, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                          2 * (epy * rz - epz * ry), 2 * (epz * rx - epx * rz)])
                value.append(epx * epx + epy * epy + epz * epz)
                vx, vy, vz = kv.v_target
                ff.append(2 * (epx * vx + epy * vy + epz * vz))
            elif name == "orientation":
                k = -kv.delta_eta
                gx, gy, gz = k * eox, k * eoy, k * eoz
                X.append([0.0, 0.0, 0.0, gz, 0.0, 0.0, 0.0, gx, gy, gz, 0.0, 0.0, 0.0, gx, gy])
                value.append(eox * eox + eoy * eoy + eoz * eoz)
                ff.append(0.0)
            elif name == "fov":
                if kv.e_c is None:
                    raise KeyError("fov row requested without a marker centroid")
                b = kv.fov_base
                X.append([b[0], b[1], b[2], b[5], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, b[3], b[4]])
                value.append(kv.e_c[0] ** 2 + kv.e_c[1] ** 2)
                ff.append(0.0)
            elif name == "cog":
                ex, ey = kv.e_g
                X.append([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -2 * ex, -2 * ey, 0.0,
                          2 * ey * kv.r_g_z, -2 * ex * kv.r_g_z])
                value.append(ex * ex + ey * ey)
                ff.append(0.0)
            elif name == "joint_limits" or name.startswith("joint_limit_"):
                if name == "joint_limits":
                    wv = self.w_l if joint_mask is None else self.w_l * joint_mask
                else:
                    wv = np.zeros(nu)
                    j = int(name.rsplit("_", 1)[1]) - 1
                    wv[j] = self.w_l[j]
                we = wv * kv.e_q
                joint_rows.append((len(X), -2.0 * we))
                X.append([0.0] * 15)
                value.append(float(kv.e_q @ we))
                ff.append(0.0)
            elif name == "position_vector":
                S = ((0.0, -rz, ry), (rz, 0.0, -rx), (-ry, rx, 0.0))  # S(r_e)
                for i in range(3):
                    row = [0.0] * 15
                    row[i] = row[4 + i] = -1.0
                    row[3], row[13], row[14] = S[i][2], S[i][0], S[i][1]
                    X.append(row)
                    value.append(kv.e_p[i])
                    ff.append(kv.v_target[i])
            elif name == "orientation_vector":
                h = -0.5 * kv.delta_eta
                M = ((h, 0.5 * eoz, -0.5 * eoy), (-0.5 * eoz, h, 0.5 * eox), (0.5 * eoy, -0.5 * eox, h))
                for i in range(3):
                    Mi = M[i]
                    X.append([0.0, 0.0, 0.0, Mi[2], 0.0, 0.0, 0.0, Mi[0], Mi[1], Mi[2], 0.0, 0.0, 0.0, Mi[0], Mi[1]])
                    value.append(kv.e_o[i])
                    ff.append(0.0)
            else:
                raise KeyError(f"unknown task row {name!r}")
        Xa = np.array(X)
        J = np.empty((len(X), n))
        J[:, 0:4] = Xa[:, 0:4]
        J[:, 4:] = Xa[:, 4:13] @ kv.arm_blocks
        for r, jq in joint_rows:
            J[r, 4:] = jq
        return J, Xa[:, 13:15], value, ff

    def _assemble_native(self, kv: KernelValues, rows: list[str], joint_mask: Array | None
                         ) -> tuple[Array, Array, list[float], list[float]]:
        """:meth:`assemble` by ``_native.kernel_assemble``."""
        key = tuple(rows)
        hit = self._codes.get(key)
        if hit is None:
            codes = [_ROW_CODES[r] if r in _ROW_CODES else _joint_code(r, self.nu) for r in rows]
            m = sum(3 if c in (5, 6) else 1 for c in codes)
            hit = self._codes[key] = (np.array(codes, dtype=np.int64), m)
        codes_a, m = hit
        J = np.empty((m, self.n))
        Jb = np.empty((m, 2))
        val = np.empty(m)
        ff = np.empty(m)
        mask = _EMPTY if joint_mask is None else np.ascontiguousarray(joint_mask, dtype=np.float64)
        _native.kernel_assemble(self.nu, codes_a, kv.buf, kv.arm_blocks, kv.e_q, self.w_l, mask,  # type: ignore[union-attr]
                                J, Jb, val, ff)
        return J, Jb, val.tolist(), ff.tolist()


_EMPTY = np.empty(0)
_EMPTY3 = np.zeros(3)
_ROW_CODES = {"position": 0, "orientation": 1, "fov": 2, "cog": 3, "joint_limits": 4, "position_vector": 5,
              "orientation_vector": 6}


def _joint_code(name: str, nu: int) -> int:
    """Code of ``joint_limit_<k>`` (1-based k): 100 + k - 1."""
    if not name.startswith("joint_limit_"):
        raise KeyError(f"unknown task row {name!r}")
    k = int(name.rsplit("_", 1)[1])
    if not 1 <= k <= nu:
        raise KeyError(f"unknown task row {name!r}")
    return 99 + k
