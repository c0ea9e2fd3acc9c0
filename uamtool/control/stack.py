"""Task-stack manager: ordered stack, hysteresis activation, priority changes, joint-limit promotion.

docs/math.md S.4.2-S.4.3. The manager decides *which* tasks are in the stack and in which order; it
does not evaluate them. Every change of the resulting :class:`StackLayout` is a change of stack
identity, which the controller smooths with eq. (17) (:class:`~uamtool.control.transition.SmoothTransition`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.hysteresis import Hysteresis
from uamtool.errors import ConfigError
from uamtool.geometry import Array

__all__ = ["StackLayout", "TaskStackManager"]


class StackLayout(NamedTuple):
    """The stack at one step, highest priority first.

    Attributes:
        levels: level names in priority order, e.g. ``("joint_limit_2", "main", "fov", "cog",
            "joint_limits")``; ``"joint_limit_k"`` (1-based k) are the promoted components.
        critical_joints: 0-based indices of the joints promoted to the top (S.4.3).
        joint_mask: (nu,) the NORMAL joints, i.e. ``diag(mask)`` of the lowest-level joint-limit
            task.
    """

    levels: tuple[str, ...]
    critical_joints: tuple[int, ...]
    joint_mask: Array

    @property
    def identity(self) -> tuple[str, ...]:
        """What must stay equal for no transition to start (the ordered level names)."""
        return self.levels


class TaskStackManager:
    """Ordered task stack with hysteresis activation and joint-limit promotion.

    Args:
        order: the configured priority order below the promoted joints, e.g.
            ``("main", "fov", "cog", "joint_limits")``. Names other than these are allowed.
        hysteresis: per task name, a :class:`Hysteresis` on its monitored value (``||e_c||``
            for ``"fov"``, ``||e_g||`` for ``"cog"``). Tasks without one are always active.
        dof: number of arm joints nu.
        joint_on: a joint becomes CRITICAL (promoted to the top) when ``d_k < joint_on``; None
            disables the promotion.
        joint_off: and NORMAL again when ``d_k > joint_off``.

    Example:
        >>> m = TaskStackManager(("main", "fov"), {"fov": Hysteresis(0.22, 0.18)}, dof=6)
        >>> m.update({"fov": 0.3}, d=np.full(6, 0.3)).levels
        ('main', 'fov')
    """

    def __init__(self, order: Sequence[str], hysteresis: Mapping[str, Hysteresis] | None = None, *, dof: int,
                 joint_on: float | None = 0.10, joint_off: float = 0.15) -> None:
        self.set_order(order)
        self.hysteresis = dict(hysteresis or {})
        unknown = set(self.hysteresis) - set(self.order)
        if unknown:
            raise ConfigError(f"task stack: hysteresis given for tasks not in the stack: {sorted(unknown)}")
        self.dof = dof
        self.joints = [] if joint_on is None else [Hysteresis(joint_on, joint_off, rising=False) for _ in range(dof)]
        self.forced_off: set[str] = set()
        self._all_joints = np.ones(dof, dtype=bool)
        self._all_joints.flags.writeable = False

    def set_order(self, order: Iterable[str]) -> None:
        """Change the priorities at run time (the next :meth:`update` returns the new order)."""
        order = tuple(order)
        if len(set(order)) != len(order) or not order:
            raise ConfigError(f"task stack: the order must name each task once, got {order}")
        self.order = order

    def force_off(self, name: str, off: bool = True) -> None:
        """Force a task out of the stack (e.g. FoV in the plugging phase) and reset its hysteresis."""
        if off:
            self.forced_off.add(name)
            if name in self.hysteresis:
                self.hysteresis[name].reset(False)
        else:
            self.forced_off.discard(name)

    def update(self, monitors: Mapping[str, float], d: ArrayLike | None = None,
               available: Iterable[str] | None = None) -> StackLayout:
        """Run the state machines on this step's monitored values and return the stack.

        Args:
            monitors: monitored value per hysteresis task name; a missing one holds its state.
            d: (nu,) joint-limit distances ``d_k`` (docs/math.md S.2.5); None holds the joint states.
            available: task names that can be evaluated this step (e.g. no ``"fov"`` without a
                marker centroid); None means all. Unavailable tasks are left out and keep their
                hysteresis state.
        """
        for name, h in self.hysteresis.items():
            if name in monitors and name not in self.forced_off:
                h.update(float(monitors[name]))
        critical: tuple[int, ...] = ()
        if d is not None and self.joints:
            crit = []
            for k, (h, dk) in enumerate(zip(self.joints, np.asarray(d, dtype=float).tolist(), strict=True)):
                if h.update(dk):
                    crit.append(k)
            critical = tuple(crit)
        else:
            critical = tuple(k for k, h in enumerate(self.joints) if h.active)
        if critical:
            mask = np.ones(self.dof, dtype=bool)
            mask[list(critical)] = False
            levels = [f"joint_limit_{k + 1}" for k in critical]
        else:
            mask = self._all_joints
            levels = []
        for name in self.order:
            if name in self.forced_off or (available is not None and name not in available):
                continue
            h = self.hysteresis.get(name)
            if h is not None and not h.active:
                continue
            if name == "joint_limits" and len(critical) == self.dof:
                continue
            levels.append(name)
        return StackLayout(tuple(levels), critical, mask)
