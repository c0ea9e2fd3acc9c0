"""``uamtool report RUN...``: figures, one self-contained report.html and optionally scene.rrd."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from uamtool.cli._common import Options, reports_errors


def register(app: typer.Typer) -> None:
    app.command("report")(report)


@reports_errors
def report(
    runs: Annotated[list[Path], typer.Argument(help="Run directories, a multi-run folder (simulate --stack all) or a batch folder.")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output folder (default: the run folder when "
                                                                 "one is given, else ./report).")] = None,
    rerun: Annotated[bool, typer.Option("--rerun", help="Also write a Rerun recording (scene.rrd) per run.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as one JSON document.")] = False,
) -> None:
    """Task outcomes, object pose-error statistics and timing of runs, as figures and report.html."""
    from uamtool.report.batch import build_report  # run directories as in report.html, plus batch folders

    rep = build_report(list(runs), out, rerun=rerun)
    if as_json:
        doc = dict(rep.summary)
        doc["html"] = str(rep.html)
        doc["rerun"] = [str(p) for p in rep.rerun]
        print(json.dumps(doc, indent=2, default=_plain))
        return
    if Options.verbosity >= 0:
        print(f"wrote {rep.html} ({len(rep.runs)} run(s), {len(rep.figures) // 2} figures)")
        for p in rep.rerun:
            print(f"wrote {p}")
        for r in rep.runs:
            for w in r.warnings:
                print(f"warning: {r.label}: {w}")


def _plain(obj: object) -> object:
    if hasattr(obj, "tolist"):
        return obj.tolist()  # type: ignore[no-any-return]
    return str(obj)
