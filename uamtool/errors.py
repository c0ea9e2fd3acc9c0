"""The uamtool error hierarchy.

Every error a user can cause is one of these. The message says what was wrong, where (file,
field, topic, time, line) and what to do; the CLI prints it as one line on stderr and exits
with :attr:`UamtoolError.exit_code` (a traceback only with ``--debug``).
"""

from __future__ import annotations

import signal

__all__ = [
    "CalibrationError",
    "CheckFailed",
    "ConfigError",
    "IncompleteInput",
    "InputError",
    "Interrupted",
    "LogError",
    "SimulationError",
    "UamtoolError",
    "VisionError",
]


class UamtoolError(Exception):
    """Base class of every error uamtool reports to a user."""

    exit_code = 1


class InputError(UamtoolError):
    """A user-supplied file or argument is missing, unreadable or malformed."""

    exit_code = 2


class ConfigError(InputError):
    """A description, scenario, topic map or other configuration file is invalid."""


class LogError(InputError):
    """A recorded log (MCAP, ROS 1/ROS 2 bag) cannot be read or lacks what is needed."""


class CalibrationError(UamtoolError):
    """A calibration cannot be computed from the data given (too few views, no pattern...)."""


class VisionError(UamtoolError):
    """Marker detection or pose estimation failed in a way the caller must handle."""


class SimulationError(UamtoolError):
    """The simulator cannot build or run the requested scenario."""


class CheckFailed(UamtoolError):
    """A check (``calib check``, ``batch --check``) ran and found values out of tolerance."""

    exit_code = 3


class IncompleteInput(UamtoolError):
    """The input was damaged (a truncated or corrupt log) and only its readable part was used.

    What could be read was processed and recorded (the run folder says ``"status": "incomplete"``
    with the same sentence); the exit status says that the result is partial.
    """

    exit_code = 3


class Interrupted(KeyboardInterrupt):
    """A run was stopped by a signal (SIGINT, SIGTERM) at a frame boundary.

    A :class:`KeyboardInterrupt`, so that ``except Exception`` never swallows a stop request. The
    exit status is the shell's ``128 + signal`` (130 for SIGINT, 143 for SIGTERM).

    Args:
        signum: the signal number.
        where: what was running when it stopped (e.g. ``"at simulated time 3.20 s"``), if known.
    """

    def __init__(self, signum: int, where: str | None = None) -> None:
        self.signum = int(signum)
        try:
            self.signal_name = signal.Signals(self.signum).name
        except ValueError:
            self.signal_name = f"signal {self.signum}"
        self.where = where
        super().__init__(self.reason)

    def __reduce__(self) -> tuple[type[Interrupted], tuple[int, str | None]]:
        return (Interrupted, (self.signum, self.where))  # picklable: it crosses process pools

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    @property
    def reason(self) -> str:
        return f"interrupted by {self.signal_name}" + (f" {self.where}" if self.where else "")

    def __str__(self) -> str:
        return self.reason
