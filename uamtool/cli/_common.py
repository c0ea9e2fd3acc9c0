"""What every command shares: global options, error reporting, and lazy registration.

Commands import their heavy libraries inside the function body so ``uamtool --help`` stays fast.
"""

from __future__ import annotations

import functools
import logging
import sys
import traceback
from collections.abc import Callable
from typing import Any, TypeVar

import typer

from uamtool.errors import UamtoolError

F = TypeVar("F", bound=Callable[..., Any])


class Options:
    """Global options set by the top-level callback."""

    verbosity = 0  # -1 quiet, 0 normal, 1 verbose
    debug = False


def setup_logging() -> None:
    level = logging.DEBUG if Options.debug else {-1: logging.WARNING, 0: logging.INFO, 1: logging.DEBUG}.get(
        Options.verbosity, logging.INFO)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr, force=True)


def reports_errors(func: F) -> F:
    """Turn a :class:`UamtoolError` into one line on stderr and its exit code (traceback with --debug)."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except UamtoolError as exc:
            if Options.debug:
                traceback.print_exc()
            print(f"uamtool: error: {exc}", file=sys.stderr)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            print("uamtool: interrupted", file=sys.stderr)
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]


def progress_enabled() -> bool:
    return Options.verbosity >= 0
