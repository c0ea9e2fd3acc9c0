"""Task-stack manager: hysteresis activation, run-time priorities, joint-limit promotion (S.4.2-S.4.3)."""

from __future__ import annotations

import numpy as np
import pytest

from uamtool.control import Hysteresis, TaskStackManager
from uamtool.errors import ConfigError

ORDER = ("main", "fov", "cog", "joint_limits")


def manager() -> TaskStackManager:
    return TaskStackManager(ORDER, {"fov": Hysteresis(0.22, 0.18), "cog": Hysteresis(0.17, 0.13)}, dof=6)


def test_tasks_enter_and_leave_with_their_hysteresis() -> None:
    """FoV on above 0.22 and off below 0.18; CoG on above 0.17 m; main and joint limits always in."""
    m, d = manager(), np.full(6, 0.3)
    assert m.update({"fov": 0.1, "cog": 0.05}, d).levels == ("main", "joint_limits")
    assert m.update({"fov": 0.25, "cog": 0.05}, d).levels == ("main", "fov", "joint_limits")
    assert m.update({"fov": 0.19, "cog": 0.2}, d).levels == ("main", "fov", "cog", "joint_limits")
    assert m.update({"fov": 0.17, "cog": 0.14}, d).levels == ("main", "cog", "joint_limits")


def test_a_joint_near_its_limit_is_promoted_to_the_top_and_restored_when_safe() -> None:
    """S.4.3: d_k < 0.10 puts sigma_lk above the main task and removes k from the lowest task."""
    m = manager()
    d = np.full(6, 0.3)
    d[2] = 0.08
    layout = m.update({"fov": 0.3}, d)
    assert layout.levels == ("joint_limit_3", "main", "fov", "joint_limits")
    assert layout.critical_joints == (2,) and not layout.joint_mask[2] and layout.joint_mask.sum() == 5
    d[2] = 0.12  # inside the band: stays critical
    assert m.update({}, d).critical_joints == (2,)
    d[2] = 0.16
    layout = m.update({}, d)
    assert layout.levels == ("main", "fov", "joint_limits") and layout.joint_mask.all()


def test_all_joints_critical_removes_the_joint_limit_task() -> None:
    """With every joint promoted, the masked joint-limit task would be empty and is left out."""
    m = manager()
    layout = m.update({}, np.full(6, 0.05))
    assert layout.levels[:6] == tuple(f"joint_limit_{k}" for k in range(1, 7))
    assert "joint_limits" not in layout.levels


def test_priorities_can_change_at_run_time() -> None:
    """set_order() reorders the stack; the identity changes, so the controller blends it (17)."""
    m, d = manager(), np.full(6, 0.3)
    before = m.update({"fov": 0.3, "cog": 0.3}, d)
    m.set_order(("main", "cog", "fov", "joint_limits"))
    after = m.update({"fov": 0.3, "cog": 0.3}, d)
    assert after.levels == ("main", "cog", "fov", "joint_limits") and after.identity != before.identity
    with pytest.raises(ConfigError):
        m.set_order(("main", "main"))


def test_forced_off_task_leaves_and_its_hysteresis_is_reset() -> None:
    """FoV forced off for plugging (S.4.4): out of the stack and inactive even for large errors."""
    m, d = manager(), np.full(6, 0.3)
    m.update({"fov": 0.3}, d)
    m.force_off("fov")
    assert "fov" not in m.update({"fov": 0.5}, d).levels
    assert m.hysteresis["fov"].active is False


def test_unavailable_task_is_left_out_but_keeps_its_state() -> None:
    """No marker centroid: FoV cannot be evaluated this step; its hysteresis state is held."""
    m, d = manager(), np.full(6, 0.3)
    m.update({"fov": 0.3}, d)
    assert "fov" not in m.update({}, d, available=("main", "cog", "joint_limits")).levels
    assert "fov" in m.update({}, d).levels


def test_hysteresis_for_an_unknown_task_is_an_error() -> None:
    with pytest.raises(ConfigError):
        TaskStackManager(("main",), {"fov": Hysteresis(0.22, 0.18)}, dof=6)
