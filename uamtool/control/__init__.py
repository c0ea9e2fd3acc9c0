"""uamtool.control: the tasks of Section V, the hierarchical law (eqs. 13-17) and the stack manager.

Pure: arrays and dataclasses in, arrays and dataclasses out (no I/O).
"""

from uamtool.control import tasks
from uamtool.control.law import Level, LevelDiagnostics, PriorityResult, priority_velocity, solve_priority

__all__ = ["Level", "LevelDiagnostics", "PriorityResult", "priority_velocity", "solve_priority", "tasks"]
