"""The top-level typer app; each command lives in its own module and registers itself here."""

from __future__ import annotations

import importlib
from typing import Annotated

import typer

from uamtool import __version__
from uamtool.cli._common import Options, readable_help, setup_logging

app = typer.Typer(
    name="uamtool",
    help="Hybrid visual servoing with hierarchical task composition for aerial manipulators: "
    "simulate, replay logs, report.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

#: Command modules under ``uamtool.cli``; each defines ``register(app)``.
COMMAND_MODULES = ["model_cmd", "simulate_cmd", "report_cmd", "metrics_cmd", "info_cmd", "vision_cmd", "calib_cmd", "replay_cmd", "batch_cmd"]


def _version(value: bool) -> None:
    if value:
        print(f"uamtool {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")] = False,
    verbose: Annotated[bool, typer.Option("-v", "--verbose", help="More log output.")] = False,
    quiet: Annotated[bool, typer.Option("-q", "--quiet", help="Only warnings and errors; no progress bars.")] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Debug logging and full tracebacks on errors.")] = False,
) -> None:
    """uamtool: the UAM model, pose estimation and task-priority control, in simulation and on logs."""
    Options.verbosity = -1 if quiet else (1 if verbose else 0)
    Options.debug = debug
    setup_logging()


for _name in COMMAND_MODULES:
    importlib.import_module(f"uamtool.cli.{_name}").register(app)
readable_help(app)  # LOG, IMAGES..., --every N: no Python types or braces in --help


def main() -> None:
    """Console-script entry point."""
    app()
