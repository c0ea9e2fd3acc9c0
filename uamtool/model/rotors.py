"""The rotors of a vehicle description: the ``[rotors]`` table and what it describes.

:data:`ROTORS_TABLE` is the strict schema of ``[rotors]``; :func:`rotor_description` turns its
validated values into a frozen :class:`RotorDescription`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from uamtool import config
from uamtool.geometry import Array

__all__ = ["ROTORS_TABLE", "ROTOR_LAYOUTS", "RotorDescription", "rotor_description"]

ROTOR_LAYOUTS = {"quad-x": 4, "octo-coaxial-x": 8}

_POSITIVE = config.Number(gt=0.0)
#: The ``[rotors]`` table of a vehicle description.
ROTORS_TABLE = config.Table({
    "layout": config.required(config.String(choices=tuple(ROTOR_LAYOUTS))),
    "arm_length": config.required(_POSITIVE),
    "max_thrust": config.required(_POSITIVE),
    "torque_coefficient": config.required(_POSITIVE),
    "time_constant": config.optional(config.Number(ge=0.0), 0.0),
})


@dataclass(frozen=True)
class RotorDescription:
    """Rotor layout for the simulator: count from ``layout``, thrust limit per rotor (N)."""

    layout: str
    arm_length: float
    max_thrust: float
    torque_coefficient: float
    time_constant: float

    @property
    def count(self) -> int:
        return ROTOR_LAYOUTS[self.layout]


def rotor_description(ctx: config.Context, t: dict[str, Any], base_size: Array) -> RotorDescription:
    """The :class:`RotorDescription` of a validated ``[rotors]`` table (``base_size``: the base box, m)."""
    return RotorDescription(**t)
