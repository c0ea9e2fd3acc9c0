"""``uamtool info LOG``: what is in a log, the problems found, and a proposed topic map."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from uamtool.cli._common import reports_errors

#: Exit status when the log was read but problems were found (errors exit with 2).
EXIT_PROBLEMS = 3


def register(app: typer.Typer) -> None:
    app.command("info")(info)


@reports_errors
def info(
    log: Annotated[Path, typer.Argument(help="A ROS 1 .bag, a ROS 2 bag folder, or a bare .mcap/.db3 file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
    gap_factor: Annotated[float, typer.Option(help="Report intervals longer than this many median periods.")] = 3.0,
    max_skew: Annotated[float, typer.Option(help="Report |log time - header stamp| above this (s).")] = 1.0,
) -> None:
    """Per topic: type, count, time span, rate min/mean/max, gaps; problems (non-monotonic or duplicate stamps,
    gaps, header-vs-log skew); the proposed topic map. Exit status 3 when problems were found."""
    from uamtool.io.logs.info import log_info

    result = log_info(log, gap_factor=gap_factor, max_skew=max_skew)
    if as_json:
        print(json.dumps(_clean(result.as_dict()), indent=2, allow_nan=False))
    else:
        print(result.text())
    if result.problems:
        raise typer.Exit(EXIT_PROBLEMS)


def _clean(obj: object) -> object:
    """NaN/inf become null so the output is strict JSON."""
    import math

    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj
