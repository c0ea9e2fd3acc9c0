"""uamtool.control: the tasks of Section V, the hierarchical law (eqs. 13-17), the stack manager
and the mission phases, behind one :class:`Controller` called once per camera frame.

Pure: arrays and dataclasses in, arrays and dataclasses out (no I/O).
"""

from uamtool.control import tasks
from uamtool.control.config import STACK_PRESETS, ControllerConfig
from uamtool.control.controller import Controller
from uamtool.control.hysteresis import Hysteresis
from uamtool.control.law import Level, LevelDiagnostics, PriorityResult, priority_velocity, solve_priority
from uamtool.control.output import ControlOutput
from uamtool.control.phases import MissionPhases, PhaseTarget
from uamtool.control.stack import StackLayout, TaskStackManager
from uamtool.control.transition import SmoothTransition

__all__ = [
    "STACK_PRESETS",
    "ControlOutput",
    "Controller",
    "ControllerConfig",
    "Hysteresis",
    "Level",
    "LevelDiagnostics",
    "MissionPhases",
    "PhaseTarget",
    "PriorityResult",
    "SmoothTransition",
    "StackLayout",
    "TaskStackManager",
    "priority_velocity",
    "solve_priority",
    "tasks",
]
