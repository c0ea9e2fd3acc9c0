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

from uamtool.errors import Interrupted, UamtoolError
from uamtool.io.stop import signal_guard

F = TypeVar("F", bound=Callable[..., Any])


class Options:
    """Global options set by the top-level callback."""

    verbosity = 0  # -1 quiet, 0 normal, 1 verbose
    debug = False


def setup_logging() -> None:
    """Log records to stderr: uamtool's at INFO (DEBUG with -v), other libraries' only from WARNING.

    Third-party INFO lines (PyOpenGL's "No OpenGL_accelerate module loaded", numba, MuJoCo,
    matplotlib's font cache) appear with ``-v`` (INFO) or ``--debug`` (DEBUG) only.
    """
    own = logging.DEBUG if Options.debug else {-1: logging.WARNING, 0: logging.INFO, 1: logging.DEBUG}.get(
        Options.verbosity, logging.INFO)
    others = logging.DEBUG if Options.debug else (logging.INFO if Options.verbosity >= 1 else logging.WARNING)
    logging.basicConfig(level=others, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr, force=True)
    logging.getLogger("uamtool").setLevel(own)


def reports_errors(func: F) -> F:
    """Turn a :class:`UamtoolError` into one line on stderr and its exit code (traceback with --debug)."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            with signal_guard():  # SIGINT/SIGTERM: stop at the next frame, exit 130/143 (uamtool.io.stop)
                return func(*args, **kwargs)
        except UamtoolError as exc:
            if Options.debug:
                traceback.print_exc()
            print(f"uamtool: error: {exc}", file=sys.stderr)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt as exc:
            print(f"uamtool: {exc}" if isinstance(exc, Interrupted) else "uamtool: interrupted", file=sys.stderr)
            raise typer.Exit(exc.exit_code if isinstance(exc, Interrupted) else 130) from None

    return wrapper  # type: ignore[return-value]


def progress_enabled() -> bool:
    return Options.verbosity >= 0


# ------------------------------------------------------------------------------------------ progress
#: Seconds between two progress lines when stderr is not a terminal (CI logs, redirected output).
PROGRESS_INTERVAL_S = 5.0


class ProgressReporter:
    """The one progress display of simulate, replay and batch: always on stderr, never on stdout.

    On a terminal it is a rich progress bar (one row per task, redrawn in place). Otherwise a
    background thread prints, every ``interval`` seconds of wall time, the lines that changed since
    the last print, or the latest line again when none did (the work is busy in one long call: a
    first compilation, a slow frame), and every changed line at the end; a CI log is never silent
    for longer than ``interval``.

    Use as a context manager; ``update(key, text, completed=, total=)`` sets a task's line (its
    bar position on a terminal), ``message(text)`` prints one line above the bar.
    """

    def __init__(self, command: str, *, enabled: bool | None = None, interval: float | None = None,
                 stream: Any = None) -> None:
        self.command = command
        self.enabled = progress_enabled() if enabled is None else enabled
        self.interval = PROGRESS_INTERVAL_S if interval is None else interval
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._lines: dict[str, str] = {}
        self._latest: str | None = None
        self._printed: dict[str, str] = {}
        self._tasks: dict[str, Any] = {}
        self._bar: Any = None
        self._thread: Any = None
        self._stop: Any = None
        self._lock: Any = None

    def __enter__(self) -> ProgressReporter:
        import threading

        self._lock = threading.Lock()
        if not self.enabled:
            return self
        if self.tty:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self._bar = Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                                 console=Console(file=self.stream), transient=False)
            self._bar.__enter__()
        else:
            self._stop = threading.Event()
            self._thread = threading.Thread(target=self._tick, name="uamtool-progress", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.__exit__(*exc)
            return
        self._stop.set()
        self._thread.join()
        self._print_all(only_changed=True)

    def update(self, key: str, text: str, completed: float | None = None, total: float | None = None) -> None:
        """Set the current line of task ``key`` (and its bar position on a terminal)."""
        if not self.enabled:
            return
        with self._lock:
            self._lines[key] = text
            self._latest = key
            if self._bar is not None:
                if key not in self._tasks:
                    self._tasks[key] = self._bar.add_task(text, total=total)
                self._bar.update(self._tasks[key], description=text, completed=completed, total=total)

    def remove(self, key: str) -> None:
        """Drop task ``key`` (a "preparing" line once the work has started)."""
        if not self.enabled:
            return
        with self._lock:
            self._lines.pop(key, None)
            self._printed.pop(key, None)
            if self._bar is not None and key in self._tasks:
                self._bar.remove_task(self._tasks.pop(key))

    def message(self, text: str) -> None:
        """One line on stderr, above the bar on a terminal (e.g. a failed batch job)."""
        if self._bar is not None:
            from rich.markup import escape

            self._bar.console.print(escape(text), highlight=False)
        else:
            with self._lock:
                print(f"{self.command}: {text}", file=self.stream, flush=True)

    def _tick(self) -> None:
        while not self._stop.wait(self.interval):
            self._print_all(only_changed=False)

    def _print_all(self, only_changed: bool) -> None:
        with self._lock:
            changed = [k for k, line in self._lines.items() if self._printed.get(k) != line]
            if not changed and not only_changed and self._latest in self._lines:
                changed = [self._latest]  # a heartbeat: still busy
            for key in changed:
                print(f"{self.command}: {self._lines[key]}", file=self.stream, flush=True)
                self._printed[key] = self._lines[key]


# ------------------------------------------------------------------------------------------ readable help
def _metavar(param: Any) -> str:
    """The name a reader sees for a parameter's value: an argument's name in capitals (``LOG``); an
    option's ``N`` (integer), ``X`` (number), ``PATH``, ``tum|kitti`` (choices), or its name in capitals."""
    import enum
    import pathlib
    import types
    import typing

    if param.metavar:
        return str(param.metavar)
    if param.param_type_name == "argument":
        return str(param.name).upper()
    ann = getattr(getattr(param, "type_descriptor", None), "annotation", None)
    while typing.get_origin(ann) in (typing.Union, types.UnionType, list, tuple):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        ann = args[0] if args else None
    if isinstance(ann, type) and issubclass(ann, enum.Enum):
        return "|".join(str(m.value) for m in ann)
    if ann is int:
        return "N"
    if ann is float:
        return "X"
    if isinstance(ann, type) and issubclass(ann, pathlib.PurePath):
        return "PATH"
    return str(param.name).upper()


class ReadableCommand(typer.core.TyperCommand):
    """A command whose usage line and help read as in a man page: ``LOG``, ``IMAGES...``, ``--every N``.

    No Python types (``<list[Path]>``, ``<int range>``) and no braces: an argument is its name in
    capitals (``...`` when it takes several), optional ones in brackets; an option shows its value
    as ``N`` (integer), ``X`` (number), ``PATH``, the choices ``a|b|c``, or its name in capitals.
    """

    def collect_usage_pieces(self, ctx: Any) -> list[str]:
        pieces = [self.options_metavar] if self.options_metavar else []
        for p in self.get_params(ctx):
            if p.param_type_name == "argument" and not p.hidden:
                name = _metavar(p) + ("..." if p.nargs != 1 else "")
                pieces.append(name if p.required else f"[{name}]")
        return pieces

    def format_options(self, ctx: Any, formatter: Any) -> None:
        args, opts = [], []
        for p in self.get_params(ctx):
            rv = p.get_help_record(ctx)
            if rv is None:
                continue
            if p.param_type_name == "argument":
                args.append((_metavar(p) + ("..." if p.nargs != 1 else ""), rv[1]))
            elif p.param_type_name == "option":
                if p.is_flag or p.count:
                    opts.append(rv)
                    continue
                names = ", ".join(sorted(p.opts, key=len))
                opts.append((f"{names} {_metavar(p)}", rv[1]))
        if args:
            with formatter.section("Arguments"):
                formatter.write_dl(args)
        if opts:
            with formatter.section("Options"):
                formatter.write_dl(opts)


def readable_help(app: typer.Typer) -> None:
    """Give every command of ``app`` (and of its sub-apps) the :class:`ReadableCommand` help."""
    for info in app.registered_commands:
        if info.cls is None or info.cls is typer.core.TyperCommand:
            info.cls = ReadableCommand
    for group in app.registered_groups:
        if group.typer_instance is not None:
            readable_help(group.typer_instance)
