"""The rotors of a vehicle description: the ``[rotors]`` table and the geometry it describes.

:data:`ROTORS_TABLE` is the strict schema of ``[rotors]``; :func:`rotor_description` turns its
validated values into a frozen :class:`RotorDescription` whose rotor ``positions`` (in the body
frame B: x forward, y left, z up) and ``spin`` directions are computed once, here
(:func:`rotor_layout`). The simulator's mixer allocates from them, never from a table per layout.

A layout is either named (``layout`` with ``arm_length``):

* ``quad-x``, ``hex-x``, ``octo-x``: n rotors on a circle of radius ``arm_length`` at the
  azimuths ``180/n + k 360/n`` deg (no rotor straight ahead), spins alternating from ``+1``;
* ``quad-plus``, ``hex-plus``: the same at ``k 360/n`` deg (rotor 0 straight ahead);
* ``octo-coaxial-x``: the four arms of ``quad-x`` with two counter-rotating rotors each, at
  ``z = +-0.4`` half base heights;

or explicit (``positions = [[x, y, z], ...]`` in m, with ``spin = [+1, -1, ...]``). Either way
there are at least four rotors and the allocation ``[1; y; -x; spin k]`` (thrusts to
``[collective, roll, pitch, yaw]`` torques) has full rank 4, else the description is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from uamtool import config
from uamtool.geometry import Array

__all__ = ["ROTORS_TABLE", "ROTOR_LAYOUTS", "RotorDescription", "allocation_matrix", "rotor_description",
           "rotor_layout"]

#: The named layouts: rotor count, azimuth of rotor 0 (deg), rotors per arm (coaxial pairs).
ROTOR_LAYOUTS: dict[str, tuple[int, float, int]] = {
    "quad-x": (4, 45.0, 1),
    "quad-plus": (4, 0.0, 1),
    "hex-x": (6, 30.0, 1),
    "hex-plus": (6, 0.0, 1),
    "octo-x": (8, 22.5, 1),
    "octo-coaxial-x": (8, 45.0, 2),
}
#: The ``layout`` of a description that lists its rotors' ``positions``.
EXPLICIT_LAYOUT = "explicit"
#: Height of a coaxial pair's rotors above and below the base origin, as a fraction of half the base height.
COAXIAL_OFFSET = 0.4

_POSITIVE = config.Number(gt=0.0)
#: The ``[rotors]`` table of a vehicle description.
ROTORS_TABLE = config.Table({
    "layout": config.optional(config.String(choices=tuple(ROTOR_LAYOUTS))),
    "arm_length": config.optional(_POSITIVE),
    "positions": config.optional(config.Array(config.vector(3))),
    "spin": config.optional(config.Array(config.Number())),
    "max_thrust": config.required(_POSITIVE),
    "torque_coefficient": config.required(_POSITIVE),
    "time_constant": config.optional(config.Number(ge=0.0), 0.0),
})


@dataclass(frozen=True)
class RotorDescription:
    """The rotors: geometry in the body frame, thrust limit per rotor (N), drag and motor lag.

    Attributes
    ----------
    layout : str
        A name of :data:`ROTOR_LAYOUTS`, or ``"explicit"`` for listed positions.
    arm_length : float
        Centre-to-rotor distance (m); for explicit positions the largest horizontal one.
    max_thrust : float
        Thrust limit of each rotor (N).
    torque_coefficient : float
        Drag torque about the rotor axis per unit thrust (m).
    time_constant : float
        First-order motor response (s).
    positions : Array
        (k, 3) rotor positions in B (m).
    spin : Array
        (k,) +1 counter-clockwise seen from above, -1 clockwise.
    """

    layout: str
    arm_length: float
    max_thrust: float
    torque_coefficient: float
    time_constant: float
    positions: Array
    spin: Array

    @property
    def count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def allocation(self) -> Array:
        """(4, k): rotor thrusts to ``[collective, roll, pitch, yaw torques]`` (:func:`allocation_matrix`)."""
        return allocation_matrix(self.positions, self.spin, self.torque_coefficient)


def allocation_matrix(positions: Array, spin: Array, torque_coefficient: float) -> Array:
    """(4, k) thrusts -> ``[sum f, sum y f, -sum x f, sum spin k f]``: the collective and the body torques."""
    pos = np.asarray(positions, dtype=float)
    return np.vstack([np.ones(len(pos)), pos[:, 1], -pos[:, 0], np.asarray(spin, dtype=float) * torque_coefficient])


def rotor_layout(layout: str, arm_length: float, base_size: Array) -> tuple[Array, Array]:
    """Rotor positions in B (x forward, y left) and spin directions of a named layout.

    Parameters
    ----------
    layout : str
        A name of :data:`ROTOR_LAYOUTS`.
    arm_length : float
        Centre-to-rotor distance in the base plane (m).
    base_size : Array
        The base box (m); a coaxial pair sits at ``+-COAXIAL_OFFSET * base_size[2] / 2``.

    Returns
    -------
    tuple[Array, Array]
        ``(positions (k, 3), spin (k,))``; neighbours (and a coaxial pair) counter-rotate.
    """
    n, first_deg, per_arm = ROTOR_LAYOUTS[layout]
    arms = n // per_arm
    step = 360.0 / arms
    angles = np.radians([first_deg + step * i for i in range(arms)])
    arm_spin = [1.0 if i % 2 == 0 else -1.0 for i in range(arms)]
    if per_arm == 1:
        pos = np.array([[arm_length * math.cos(a), arm_length * math.sin(a), 0.0] for a in angles])
        return pos, np.array(arm_spin)
    h = 0.5 * base_size[2] * COAXIAL_OFFSET
    pos = np.array([[arm_length * math.cos(a), arm_length * math.sin(a), z] for a in angles for z in (h, -h)])
    spin = np.array([s * k for s in arm_spin for k in (1.0, -1.0)])
    return pos, spin


def rotor_description(ctx: config.Context, t: dict[str, Any], base_size: Array) -> RotorDescription:
    """The :class:`RotorDescription` of a validated ``[rotors]`` table (``base_size``: the base box, m).

    Raises
    ------
    ConfigError
        Naming the key: neither or both of ``layout`` and ``positions``, ``arm_length`` missing
        for a layout (or given with positions), ``spin`` not one ±1 per position, fewer than four
        rotors, or an allocation without full rank (a direction the rotors cannot push or turn).
    """
    common = {k: t[k] for k in ("max_thrust", "torque_coefficient", "time_constant")}
    if ("layout" in t) == ("positions" in t):
        raise ctx.fail("rotors", "give either layout (a name: " + ", ".join(ROTOR_LAYOUTS)
                       + ") or positions = [[x, y, z], ...] with spin, not " + ("both" if "layout" in t else "neither"))
    if "layout" in t:
        if "spin" in t:
            raise ctx.fail("rotors.spin", f"only with rotors.positions (layout {t['layout']!r} gives the spins)")
        if "arm_length" not in t:
            raise ctx.fail("rotors.arm_length", f"missing required field (layout {t['layout']!r})")
        pos, spin = rotor_layout(t["layout"], t["arm_length"], base_size)
        return RotorDescription(layout=t["layout"], arm_length=t["arm_length"], positions=pos, spin=spin, **common)
    if "arm_length" in t:
        raise ctx.fail("rotors.arm_length", "only with rotors.layout (rotors.positions give the geometry)")
    pos = np.array(t["positions"], dtype=float).reshape(-1, 3)
    if len(pos) < 4:
        raise ctx.fail("rotors.positions", f"must have at least 4 rotors, got {len(pos)}")
    if "spin" not in t:
        raise ctx.fail("rotors.spin", "missing required field (one +1 or -1 per rotors.positions entry)")
    if len(t["spin"]) != len(pos):
        raise ctx.fail("rotors.spin",
                       f"must have {len(pos)} entries (one per rotors.positions entry), got {len(t['spin'])}")
    for i, s in enumerate(t["spin"]):
        if s not in (1.0, -1.0):
            raise ctx.fail(f"rotors.spin[{i}]", f"must be +1 (counter-clockwise) or -1 (clockwise), got {s:g}")
    spin = np.array(t["spin"], dtype=float)
    rank = int(np.linalg.matrix_rank(allocation_matrix(pos, spin, t["torque_coefficient"])))
    if rank < 4:
        raise ctx.fail("rotors.positions", f"the rotors cannot produce every collective thrust and torque (allocation "
                       f"rank {rank} < 4: rotors on one line, or the spins cancel in yaw)")
    return RotorDescription(layout=EXPLICIT_LAYOUT, arm_length=float(np.hypot(pos[:, 0], pos[:, 1]).max()),
                            positions=pos, spin=spin, **common)
