"""The uamtool error hierarchy.

Every error a user can cause is one of these. The message says what was wrong, where (file,
field, topic, time, line) and what to do; the CLI prints it as one line on stderr and exits
with :attr:`UamtoolError.exit_code` (a traceback only with ``--debug``).
"""

from __future__ import annotations

__all__ = [
    "CalibrationError",
    "CheckFailed",
    "ConfigError",
    "InputError",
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
