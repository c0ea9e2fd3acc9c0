"""Stopping a run on SIGINT or SIGTERM at the next frame, as an exception (standard library only).

One mechanism for every command (docs/design.md "Run directory"):

* :func:`signal_guard` (installed once by the CLI around every command) turns SIGINT and SIGTERM
  into :class:`~uamtool.errors.Interrupted`, so ``finally`` blocks and context managers run and
  the exit status is 130 or 143;
* inside :func:`frame_loop` (the simulate and replay drivers wrap their frame loops in it) the
  first signal only sets a flag, and the loop's next :func:`check_stop` raises: the run stops at
  a frame boundary, never inside an MCAP write, so the run folder closes cleanly. A second signal
  raises at once, except while a run folder is being closed (:func:`shield`).

Without the guard (a library caller) SIGINT raises :class:`KeyboardInterrupt` where it lands, as
Python does by default, and :func:`check_stop` is a no-op.

Example::

    with signal_guard(), frame_loop():
        for frame in frames:
            check_stop(f"at log time {frame.t:.2f} s")
            ...
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterator
from types import FrameType

from uamtool.errors import Interrupted

__all__ = ["check_stop", "default_workers", "exit_with_parent", "frame_loop", "shield", "sigint_ignored_by_children", "signal_guard",
           "stop_requested"]

#: How often a worker process checks that its main process is still there (s).
_WATCH_S = 0.5

#: The signals turned into :class:`Interrupted`.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _State:
    deferring = 0  # depth of frame_loop() blocks
    shielding = 0  # depth of shield() blocks
    pending: int | None = None  # the signal received inside a frame loop, not yet acted on


def _handler(signum: int, _frame: FrameType | None) -> None:
    if _State.shielding > 0:
        _State.pending = _State.pending or signum  # finishing a folder: every signal waits
        return
    if _State.deferring > 0 and _State.pending is None:
        _State.pending = signum  # stop at the next frame
        return
    _State.pending = None
    raise Interrupted(signum)


@contextlib.contextmanager
def signal_guard() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` (deferred to the next frame in a :func:`frame_loop`).

    Only the main thread can install signal handlers; elsewhere this does nothing. The previous
    handlers are restored on exit.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    for s in SIGNALS:
        signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        _State.pending = None


@contextlib.contextmanager
def frame_loop() -> Iterator[None]:
    """Within this block a first signal waits for the next :func:`check_stop` (see the module docstring).

    A signal that arrived after the last check is raised when the block ends normally.
    """
    _State.deferring += 1
    try:
        yield
    except BaseException:
        _State.deferring -= 1
        _State.pending = None
        raise
    _State.deferring -= 1
    check_stop()


@contextlib.contextmanager
def shield() -> Iterator[None]:
    """Every signal waits while this block runs (closing a run folder: its manifest and its rename).

    A signal received meanwhile is raised when the block ends normally; when it ends by an
    exception (already a stop, or an error), that exception goes on.
    """
    _State.shielding += 1
    try:
        yield
    except BaseException:
        _State.shielding -= 1
        raise
    _State.shielding -= 1
    if _State.deferring == 0:
        check_stop()


def stop_requested() -> bool:
    """Whether a signal is waiting for the next :func:`check_stop`."""
    return _State.pending is not None


def check_stop(where: str | None = None) -> None:
    """Raise :class:`Interrupted` if a signal arrived since the last check (``where`` goes in its reason)."""
    signum = _State.pending
    if signum is not None:
        _State.pending = None
        raise Interrupted(signum, where)


# -- worker processes ------------------------------------------------------------------------------
def _watch_parent(ppid: int) -> None:
    while True:
        time.sleep(_WATCH_S)
        if os.getppid() != ppid:
            os._exit(1)


def exit_with_parent(main_pid: int) -> None:
    """In a ``spawn`` worker: exit as soon as the main process ``main_pid`` (its parent) is gone.

    Checked now (the main process may have been killed while this one was importing) and then
    every :data:`_WATCH_S` s by a daemon thread: no orphan outlives a killed main process.
    """
    if os.getppid() != main_pid:
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(main_pid,), daemon=True, name="uamtool-parent-watch").start()


@contextlib.contextmanager
def sigint_ignored_by_children() -> Iterator[None]:
    """Processes started in this block ignore SIGINT from their first instruction on.

    An ignored signal stays ignored across ``exec`` (a blocked one does not: ``spawn`` resets the
    mask) and Python keeps it so, so a Ctrl-C to the process group while a worker still imports
    uamtool leaves no KeyboardInterrupt traceback; the main process handles it. A SIGINT that
    arrives within the block itself (the few milliseconds of starting a process) is lost. Only
    in the main thread (elsewhere signal handlers cannot be set, and nothing changes).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def default_workers() -> int:
    """The usable cores of this process (``os.sched_getaffinity``; ``os.cpu_count`` where there is none):
    the default number of worker processes of ``replay``, ``simulate --stack all`` and ``batch``."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)
