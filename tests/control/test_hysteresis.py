"""Double-threshold activation, docs/math.md S.4.2-S.4.3."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool.control import Hysteresis
from uamtool.errors import ConfigError


def test_fov_sequence_of_s42() -> None:
    """INACTIVE -> ACTIVE above 0.22, held inside the band, ACTIVE -> INACTIVE below 0.18."""
    h = Hysteresis(0.22, 0.18)
    seq = [0.10, 0.21, 0.23, 0.20, 0.19, 0.181, 0.17, 0.20, 0.219, 0.221]
    assert [h.update(x) for x in seq] == [False, False, True, True, True, True, False, False, False, True]


def test_value_above_on_at_the_start_activates_immediately() -> None:
    """At t = 0 a value above 'on' activates the task at once (S.4.2)."""
    assert Hysteresis(0.17, 0.13).update(0.2) is True


def test_joint_extraction_switches_on_below_and_off_above() -> None:
    """S.4.3: CRITICAL when d_k < 0.10, NORMAL again only when d_k > 0.15."""
    h = Hysteresis(0.10, 0.15, rising=False)
    assert [h.update(x) for x in (0.3, 0.12, 0.09, 0.12, 0.149, 0.151)] == [False, False, True, True, True, False]


@settings(max_examples=50, deadline=None)
@given(start=st.booleans(), rising=st.booleans(),
       signal=st.lists(st.floats(0.1801, 0.2199), min_size=1, max_size=200))
def test_a_signal_oscillating_inside_the_band_never_chatters(start: bool, rising: bool, signal: list[float]) -> None:
    """Whatever the initial state, a value strictly inside the band never changes it."""
    h = Hysteresis(0.22, 0.18, active=start) if rising else Hysteresis(0.18, 0.22, rising=False, active=start)
    assert all(h.update(x) is start for x in signal)


def test_nan_holds_the_state_and_reset_forces_it() -> None:
    """A missing (NaN) monitored value holds; reset() forces a state (FoV off when plugging)."""
    h = Hysteresis(0.22, 0.18)
    h.update(0.3)
    assert h.update(float("nan")) is True
    h.reset()
    assert h.active is False


def test_thresholds_must_leave_a_band() -> None:
    """'on' must be beyond 'off' in the switching direction."""
    with pytest.raises(ConfigError):
        Hysteresis(0.18, 0.22)
    with pytest.raises(ConfigError):
        Hysteresis(0.15, 0.10, rising=False)
