"""uamtool.io.stop: a signal stops a frame loop at its next check; a second one at once; none while shielded."""

from __future__ import annotations

import os
import signal

import pytest

from uamtool.errors import Interrupted
from uamtool.io.stop import check_stop, frame_loop, shield, signal_guard, stop_requested


def _signal(sig: int = signal.SIGTERM) -> None:
    os.kill(os.getpid(), sig)


def test_outside_a_frame_loop_a_signal_raises_at_once_with_its_exit_status() -> None:
    with signal_guard(), pytest.raises(Interrupted) as err:
        _signal(signal.SIGTERM)
    assert err.value.exit_code == 143 and str(err.value) == "interrupted by SIGTERM"
    assert isinstance(err.value, KeyboardInterrupt)  # never swallowed by `except Exception`


def test_in_a_frame_loop_the_first_signal_waits_for_the_next_check() -> None:
    done = []
    with signal_guard(), pytest.raises(Interrupted) as err, frame_loop():
        for i in range(5):
            check_stop(f"at frame {i}")
            if i == 2:
                _signal(signal.SIGINT)
                assert stop_requested()
            done.append(i)
    assert done == [0, 1, 2] and err.value.exit_code == 130 and err.value.reason == "interrupted by SIGINT at frame 3"


def test_a_second_signal_raises_at_once() -> None:
    with signal_guard(), pytest.raises(Interrupted), frame_loop():
        _signal()
        _signal()
        pytest.fail("the second signal did not raise")


def test_a_signal_after_the_last_check_is_raised_when_the_loop_ends() -> None:
    with signal_guard(), pytest.raises(Interrupted):
        with frame_loop():
            _signal()
    assert not stop_requested()


def test_nothing_raises_inside_a_shield_and_the_signal_comes_after() -> None:
    reached = False
    with signal_guard(), pytest.raises(Interrupted):
        with shield():
            _signal()
            _signal()
            reached = True
    assert reached


def test_the_previous_handlers_come_back() -> None:
    before = signal.getsignal(signal.SIGTERM)
    with signal_guard():
        assert signal.getsignal(signal.SIGTERM) is not before
    assert signal.getsignal(signal.SIGTERM) is before
