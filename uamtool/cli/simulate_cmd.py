"""``uamtool simulate``: the full controller in closed loop in MuJoCo."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from uamtool.cli._common import reports_errors


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate)


@reports_errors
def simulate(
    scenario: Annotated[str, typer.Option("--scenario", "-s", help="grasp, plug, or a scenario TOML file.")] = "grasp",
    stack: Annotated[str, typer.Option("--stack", help="Task stack 1..4 of Section VI, or 'all'.")] = "all",
    vision: Annotated[str, typer.Option("--vision", help="rendered (MuJoCo image + ArUco) or ideal (projected corners).")] = "rendered",
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of every noise source.")] = 0,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Run folder (default runs/<scenario>-<time>).")] = None,
    rerun: Annotated[bool, typer.Option("--rerun", help="Also write scene.rrd (Rerun) per run.")] = False,
    no_record: Annotated[bool, typer.Option("--no-record", help="Do not write recording.mcap.")] = False,
    duration: Annotated[float | None, typer.Option("--duration", help="Override the scenario's duration (s).")] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an --out folder that holds a run.")] = False,
    workers: Annotated[int | None, typer.Option("--workers", "-j", min=1, help="Stacks flown at once, one process "
                                                "each (with --stack all; default: the usable cores; 1: one after "
                                                "the other). The runs are the same for any number.")] = None,
) -> None:
    """Fly a scenario (Section VI grasp / Section VII plug) with each task stack and record everything."""
    from uamtool.errors import InputError
    from uamtool.sim.run import simulate as run_simulation
    from uamtool.sim.scenario import load_scenario

    if vision not in ("rendered", "ideal"):
        raise InputError(f"--vision must be 'rendered' or 'ideal', got {vision!r}")
    sc = load_scenario(scenario)
    if duration is not None:
        sc = sc.with_overrides({"duration": duration}, {"duration": "--duration"})
    stacks = list(sc.stacks) if stack == "all" else [stack]
    for s in stacks:
        if s not in sc.stacks:
            raise InputError(f"--stack {s!r}: scenario {sc.name!r} defines stacks {', '.join(sc.stacks)} (or 'all')")
    out = out or Path("runs") / f"{sc.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    import functools

    results = _run_with_progress(functools.partial(run_simulation, overwrite=overwrite, workers=workers), sc, stacks, out, vision, seed,
                                 not no_record, rerun)
    for run_dir, summary in results:
        status = "mission done" if summary.done else "mission not finished (scenario duration reached)"
        print(f"{run_dir}: {status} at t = {summary.t_end:.2f} s, {summary.frames} frames, "
              f"{summary.real_time_factor:.1f}x real time")


def _run_with_progress(fn, sc, stacks, out, vision, seed, record, rerun):  # noqa: ANN001, ANN202
    """Run with one progress line per stack on stderr: sim time, camera frames, real-time factor."""
    from uamtool.cli._common import ProgressReporter

    frames: dict[str, int] = {}
    starts: dict[str, float] = {}

    with ProgressReporter("simulate") as bar:
        bar.update("setup", f"preparing {sc.name} (model, renderer, first compilation of the flight loops)")

        def progress(label: str, t: float, total: float) -> None:
            if label not in starts:
                starts[label] = time.perf_counter()
                bar.remove("setup")
            frames[label] = frames.get(label, 0) + 1
            wall = time.perf_counter() - starts[label]
            rtf = t / wall if wall > 0 else 0.0
            bar.update(label, f"stack {label}: t = {t:5.1f} / {total:.0f} s, {frames[label]} frames, "
                              f"{rtf:.1f}x real time", completed=t, total=total)

        if not bar.enabled:
            return fn(sc, stacks, out, vision=vision, seed=seed, record=record, rerun=rerun)
        results = fn(sc, stacks, out, vision=vision, seed=seed, record=record, rerun=rerun, progress=progress)
        for label, (_, summary) in zip(stacks, results):  # a done mission ends early
            bar.update(label, f"stack {label}: t = {summary.t_end:5.1f} / {summary.t_end:.0f} s, {summary.frames} "
                              f"frames, {summary.real_time_factor:.1f}x real time, done", completed=summary.t_end,
                       total=summary.t_end)
        return results
