"""Double-threshold (hysteresis) switch, docs/math.md S.4.2-S.4.3."""

from __future__ import annotations

from uamtool.errors import ConfigError

__all__ = ["Hysteresis"]


class Hysteresis:
    """A two-state switch with a dead band, so that a signal inside the band never chatters.

    With ``rising=True`` (task activation, S.4.2; ``on > off``): INACTIVE -> ACTIVE when the
    monitored value exceeds ``on``, ACTIVE -> INACTIVE when it drops below ``off``, otherwise
    the state is held. With ``rising=False`` (joint-limit extraction, S.4.3; ``on < off``): the
    switch turns on when the value drops below ``on`` (e.g. ``d_k < 0.10``) and off when it
    rises above ``off`` (``d_k > 0.15``). The first update applies the rule from the initial
    state, so a value beyond ``on`` at t = 0 switches on immediately.

    Args:
        on: the threshold that switches on.
        off: the threshold that switches off.
        rising: direction, see above.
        active: the initial state.

    Raises:
        ConfigError: if the thresholds do not leave a band in the stated direction.
    """

    def __init__(self, on: float, off: float, rising: bool = True, active: bool = False) -> None:
        if (rising and not on > off) or (not rising and not on < off):
            rel = ">" if rising else "<"
            raise ConfigError(f"hysteresis: the 'on' threshold must be {rel} the 'off' threshold, got on={on} off={off}")
        self.on, self.off, self.rising = float(on), float(off), rising
        self.active = active

    def update(self, value: float) -> bool:
        """Feed one monitored value; returns the new state. A NaN value holds the state."""
        if self.rising:
            if not self.active and value > self.on:
                self.active = True
            elif self.active and value < self.off:
                self.active = False
        else:
            if not self.active and value < self.on:
                self.active = True
            elif self.active and value > self.off:
                self.active = False
        return self.active

    def reset(self, active: bool = False) -> None:
        """Force the state (e.g. FoV off and reset when plugging starts, S.4.4)."""
        self.active = active

    def __repr__(self) -> str:
        return f"Hysteresis(on={self.on}, off={self.off}, rising={self.rising}, active={self.active})"
