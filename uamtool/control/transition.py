"""Smooth transitions between consecutive stacks, eq. (17) (docs/math.md S.4.1)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from uamtool.errors import ConfigError
from uamtool.geometry import Array

__all__ = ["SmoothTransition"]


class SmoothTransition:
    r"""Blend the command of a new stack with the one applied before the switch, eq. (17).

    At a switch at ``t_s`` it stores ``Delta = v_applied(t_s^-) - v*_new(t_s)`` and then applies
    ``v(t) = v*_new(t) + exp(-(t - t_s)/tau) Delta``. Re-entrant (S.4.1): a switch during a
    transient takes the currently applied blended command as the old one, so v stays
    continuous. Choose ``tau < 1/max(lambda_i)`` (the reference: 0.3 s with lambda = 1/s).

    Args:
        tau: time constant (s), > 0.
    """

    def __init__(self, tau: float) -> None:
        if not tau > 0.0:
            raise ConfigError(f"transition time constant tau must be > 0 s, got {tau}")
        self.tau = float(tau)
        self.t_switch: float | None = None
        self.delta: Array | None = None

    def start(self, t: float, v_applied: ArrayLike, v_new: ArrayLike) -> None:
        """Register a switch at ``t`` from the applied command to the new stack's command."""
        self.t_switch = float(t)
        self.delta = np.asarray(v_applied, dtype=float) - np.asarray(v_new, dtype=float)

    def weight(self, t: float) -> float:
        """``exp(-(t - t_s)/tau)``; 0 when no transition is running or it has died out (< 1e-9)."""
        if self.t_switch is None:
            return 0.0
        w = math.exp(-max(0.0, t - self.t_switch) / self.tau)
        if w < 1e-9:
            self.t_switch, self.delta = None, None
            return 0.0
        return w

    def apply(self, t: float, v_new: ArrayLike) -> Array:
        """The command to apply at ``t``: ``v*_new(t) + exp(-(t - t_s)/tau) Delta``."""
        v = np.asarray(v_new, dtype=float)
        w = self.weight(t)
        if w == 0.0 or self.delta is None:
            return v.copy()
        return v + w * self.delta

    def reset(self) -> None:
        """Drop any running transient."""
        self.t_switch, self.delta = None, None
