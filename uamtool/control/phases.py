"""Mission phases: approach to a pre-grasp pose, timed descent, done (docs/math.md S.4.4)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from uamtool.errors import ConfigError
from uamtool.geometry import Array

__all__ = ["APPROACH", "DONE", "MissionPhases", "PhaseTarget"]

APPROACH = "approach"
_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False
DONE = "done"


class PhaseTarget(NamedTuple):
    """The main-task target of the current phase.

    Attributes:
        position: (3,) desired gripper position ``o_e*(t)`` in the world (m).
        velocity: (3,) ``o_e*_dot`` (m/s), the feed-forward of docs/math.md S.3.8.
        rotation: (3, 3) desired gripper orientation ``R_e*``.
        progress: fraction of the timed trajectory done, in [0, 1] (0 in the approach).
    """

    position: Array
    velocity: Array
    rotation: Array
    progress: float


class MissionPhases:
    """``approach -> <final> -> done``: the phase machine of Sections VI and VII.

    * ``approach``: the target is the pre-grasp pose, ``offset`` m above the final pose along
      the world vertical (10 cm for the grasp of Section VI, 5 cm for the plug of Section VII).
    * When ``||e_p|| < switch_position`` and ``theta~ < switch_angle_deg`` (2 cm, 2 deg), the
      ``final`` phase (``"grasp"`` or ``"plug"``) starts: the target moves linearly to the final
      pose in ``duration`` s (10 s / 5 s), with its velocity as feed-forward.
    * When the trajectory is complete and ``||e_p|| < done_position``, ``theta~ <
      done_angle_deg`` (1 cm, 1 deg) for ``hold_time`` s, the phase becomes ``"done"`` (close
      the gripper / release the plug). ``done`` is final.

    Per step: :meth:`advance` the trajectory time, take :meth:`target`, evaluate the errors and
    :meth:`check` them. The controller pauses the time while the object is not measured.

    Args:
        final: name of the final motion phase, ``"grasp"`` or ``"plug"``.
        offset: pre-grasp height above the final pose (m).
        duration: length of the timed trajectory (s), > 0.
        switch_position: approach -> final threshold on ``||e_p||`` (m).
        switch_angle_deg: and on ``theta~`` (deg).
        done_position: final -> done threshold on ``||e_p||`` (m).
        done_angle_deg: and on ``theta~`` (deg).
        hold_time: how long (s) the done thresholds must hold ("stably", Section VII).
    """

    def __init__(self, final: str = "grasp", offset: float = 0.10, duration: float = 10.0,
                 switch_position: float = 0.02, switch_angle_deg: float = 2.0, done_position: float = 0.01,
                 done_angle_deg: float = 1.0, hold_time: float = 0.0) -> None:
        if not duration > 0.0:
            raise ConfigError(f"mission: the trajectory duration must be > 0 s, got {duration}")
        if final in (APPROACH, DONE):
            raise ConfigError(f"mission: the final phase cannot be called {final!r}")
        self.final, self.offset, self.duration = final, float(offset), float(duration)
        self.switch_position, self.switch_angle_deg = switch_position, switch_angle_deg
        self.done_position, self.done_angle_deg, self.hold_time = done_position, done_angle_deg, hold_time
        self.reset()

    def reset(self) -> None:
        """Back to the approach."""
        self.phase = APPROACH
        self.elapsed = 0.0
        self.held = 0.0

    def target(self, p_final: ArrayLike, R_final: ArrayLike) -> PhaseTarget:
        """The target for the current phase, given the final (grasp or plug) pose in the world."""
        x, y, z = np.asarray(p_final, dtype=float).tolist()
        R = np.asarray(R_final, dtype=float)
        if self.phase == APPROACH:
            return PhaseTarget(np.array([x, y, z + self.offset]), _ZERO3, R, 0.0)
        s = min(1.0, self.elapsed / self.duration)
        vel = np.array([0.0, 0.0, -self.offset / self.duration]) if s < 1.0 and self.phase != DONE else _ZERO3
        return PhaseTarget(np.array([x, y, z + (1.0 - s) * self.offset]), vel, R, s)

    def advance(self, dt: float) -> None:
        """Advance the trajectory time of the final phase by ``dt`` s (call before :meth:`target`)."""
        if self.phase not in (APPROACH, DONE):
            self.elapsed += max(0.0, dt)

    def check(self, dt: float, e_p_norm: float, e_o_deg: float) -> bool:
        """Apply the switching rules to this step's errors (m, deg); returns whether the phase changed.

        ``dt`` (s) counts towards ``hold_time``.
        """
        if self.phase == APPROACH:
            if e_p_norm < self.switch_position and e_o_deg < self.switch_angle_deg:
                self.phase, self.elapsed, self.held = self.final, 0.0, 0.0
                return True
            return False
        if self.phase == DONE:
            return False
        if self.elapsed >= self.duration - 1e-9 and e_p_norm < self.done_position and e_o_deg < self.done_angle_deg:
            self.held += max(0.0, dt)
            if self.held >= self.hold_time - 1e-9:
                self.phase = DONE
                return True
        else:
            self.held = 0.0
        return False
