"""Mission phases approach -> grasp/plug -> done (docs/math.md S.4.4)."""

from __future__ import annotations

import numpy as np
import pytest

from uamtool.control import MissionPhases
from uamtool.errors import ConfigError


def test_approach_targets_the_pre_grasp_pose_10_cm_above() -> None:
    """Section VI: the approach target is 10 cm above the grasp pose along the world vertical."""
    ph = MissionPhases()
    tgt = ph.target([0.1, 0.2, 0.3], np.eye(3))
    np.testing.assert_allclose(tgt.position, [0.1, 0.2, 0.4])
    np.testing.assert_allclose(tgt.velocity, 0.0)


def test_switch_needs_both_thresholds() -> None:
    """The approach ends only when ||e_p|| < 2 cm and theta~ < 2 deg."""
    ph = MissionPhases()
    assert not ph.check(0.04, 0.019, 2.1) and not ph.check(0.04, 0.021, 1.0)
    assert ph.check(0.04, 0.019, 1.9) and ph.phase == "grasp"


def test_timed_descent_moves_the_target_linearly_for_exactly_the_duration() -> None:
    """The target reaches the grasp pose after 10 s, with velocity -offset/T as feed-forward."""
    ph = MissionPhases(duration=10.0)
    ph.check(0.04, 0.0, 0.0)
    for k in range(250):
        ph.advance(0.04)
        tgt = ph.target(np.zeros(3), np.eye(3))
        expected = max(0.0, 0.10 * (1 - (k + 1) * 0.04 / 10.0))
        np.testing.assert_allclose(tgt.position[2], expected, atol=1e-12)
        if k + 1 < 250:
            np.testing.assert_allclose(tgt.velocity, [0, 0, -0.01])
        assert not ph.check(0.04, 0.0, 0.0) or k + 1 >= 250
    np.testing.assert_allclose(ph.target(np.zeros(3), np.eye(3)).velocity, 0.0)
    assert ph.phase == "done"


def test_done_needs_1_cm_and_1_deg_after_the_trajectory() -> None:
    """Grasp is declared only when the descent is over and ||e_p|| < 1 cm, theta~ < 1 deg."""
    ph = MissionPhases(duration=1.0)
    ph.check(0.1, 0.0, 0.0)
    ph.advance(1.0)
    assert not ph.check(0.1, 0.011, 0.5) and not ph.check(0.1, 0.005, 1.1)
    assert ph.check(0.1, 0.005, 0.5) and ph.phase == "done"
    assert not ph.check(0.1, 1.0, 90.0) and ph.phase == "done"


def test_plug_phase_needs_the_errors_to_hold_stably() -> None:
    """Section VII: 'stably' -- the done thresholds must hold for hold_time."""
    ph = MissionPhases("plug", offset=0.05, duration=5.0, hold_time=0.5)
    ph.check(0.1, 0.0, 0.0)
    assert ph.phase == "plug"
    ph.advance(5.0)
    assert not any(ph.check(0.1, 0.0, 0.0) for _ in range(4))
    assert not ph.check(0.1, 0.02, 0.0)  # breaks the streak
    results = [ph.check(0.1, 0.0, 0.0) for _ in range(5)]
    assert results == [False, False, False, False, True]


def test_duration_and_phase_names_are_checked() -> None:
    with pytest.raises(ConfigError):
        MissionPhases(duration=0.0)
    with pytest.raises(ConfigError):
        MissionPhases(final="done")
