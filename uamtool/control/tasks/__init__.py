"""The tasks of Section V, each ``evaluate(model, state, **measurements) -> TaskValue``.

Scalar tasks of the paper (``sigma = e^T e``, ``sigma* = 0``): :class:`GripperPosition`,
:class:`GripperOrientation`, :class:`FieldOfView`, :class:`CenterOfGravity`,
:class:`JointLimits` and its per-joint extraction :class:`JointLimit`. The 3-D vector variants
of docs/math.md S.2.6: :class:`GripperPositionVector`, :class:`GripperOrientationVector`.

Example:
    >>> import numpy as np
    >>> from uamtool.control import tasks
    >>> from uamtool.model import UamModel, UamState
    >>> model = UamModel.default()
    >>> state = UamState([0, 0, 1], [0, 0, 0], model.q_initial)
    >>> tv = tasks.GripperPosition(target=np.zeros(3)).evaluate(model, state)
    >>> tv.J.shape, tv.Jbar.shape
    ((1, 10), (1, 2))
"""

from uamtool.control.tasks.base import Task, TaskFrame, TaskValue, task_frame
from uamtool.control.tasks.center_of_gravity import CenterOfGravity
from uamtool.control.tasks.field_of_view import FieldOfView
from uamtool.control.tasks.gripper_orientation import GripperOrientation, OrientationError, orientation_error
from uamtool.control.tasks.gripper_position import GripperPosition
from uamtool.control.tasks.joint_limits import JointLimit, JointLimits, joint_limit_distances
from uamtool.control.tasks.orientation_vector import GripperOrientationVector
from uamtool.control.tasks.position_vector import GripperPositionVector

__all__ = [
    "CenterOfGravity",
    "FieldOfView",
    "GripperOrientation",
    "GripperOrientationVector",
    "GripperPosition",
    "GripperPositionVector",
    "JointLimit",
    "JointLimits",
    "OrientationError",
    "Task",
    "TaskFrame",
    "TaskValue",
    "joint_limit_distances",
    "orientation_error",
    "task_frame",
]
