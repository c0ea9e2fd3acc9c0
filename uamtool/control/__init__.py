"""uamtool.control: the tasks of Section V, the hierarchical law (eqs. 13-17), the stack manager
and the mission phases, behind one :class:`Controller` called once per camera frame.

Pure: arrays and dataclasses in, arrays and dataclasses out (no I/O).

* :mod:`uamtool.control.tasks`: one class per task, ``evaluate(model, state, **measurements) ->
  TaskValue`` with the corrected Jacobians of docs/math.md S.2, on the arm kinematics of Pinocchio.
* :func:`priority_velocity` / :func:`solve_priority` with :class:`Level`: the law, ``mode="exact"``
  (eqs. 13-16 literally) or ``"robust"`` (docs/math.md S.3.4-S.3.8), ``variant="paper"`` or
  ``"siciliano-slotine"``; :func:`solve_stacked` takes the levels already stacked.
* :class:`Hysteresis`, :class:`SmoothTransition` (eq. 17), :class:`TaskStackManager`,
  :class:`MissionPhases`: the state machines of docs/math.md S.4.
* :class:`Controller` (configured by :class:`ControllerConfig`, returns :class:`ControlOutput`):
  what the simulator and the replay call; it calls the task modules' row functions (the ones the
  task classes call) for every task in one compiled call and stacks their rows.
"""

from uamtool.control import tasks
from uamtool.control.config import STACK_PRESETS, ControllerConfig
from uamtool.control.controller import Controller
from uamtool.control.hysteresis import Hysteresis
from uamtool.control.law import (
    Level,
    LevelDiagnostics,
    PriorityResult,
    priority_velocity,
    solve_priority,
    solve_stacked,
)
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
    "solve_stacked",
    "tasks",
]
