"""``uamtool replay LOG``: a recorded flight through the same pose estimation and control law."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from uamtool.cli._common import ProgressReporter, reports_errors


def register(app: typer.Typer) -> None:
    app.command("replay")(replay)


@reports_errors
def replay(
    log: Annotated[Path, typer.Argument(help="MCAP file, ROS 1 .bag, ROS 2 bag folder or .db3, or a simulate run folder.")],
    topics: Annotated[Path | None, typer.Option("--topics", "-t", help="Topic map TOML (default: topics.toml next to the log, else proposed).")] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Run folder (default runs/replay-<log>-<time>).")] = None,
    time_source: Annotated[str | None, typer.Option("--time-source", help="header or log (default from the topic map).")] = None,
    association: Annotated[str | None, typer.Option("--association", help="interpolate or latest.")] = None,
    t_offset: Annotated[float | None, typer.Option("--t-offset", help="Added to camera times (s).")] = None,
    t_max_diff: Annotated[float | None, typer.Option("--t-max-diff", help="Largest gap to an associated sample (s).")] = None,
    start: Annotated[float | None, typer.Option("--start", help="Seconds from the log start.")] = None,
    end: Annotated[float | None, typer.Option("--end", help="Seconds from the log start.")] = None,
    rerun: Annotated[bool, typer.Option("--rerun", help="Also write scene.rrd (Rerun).")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an --out folder that holds a run.")] = False,
    max_pixels: Annotated[int | None, typer.Option("--max-pixels", min=1, help="Refuse larger images "
                                                   "(default 4096x4096 = 16777216).")] = None,
    workers: Annotated[int | None, typer.Option("--workers", "-j", min=1, help="Processes reading, decoding and "
                                                "measuring the log, a range each (default: the usable cores, one per 500 camera frames of "
                                                "the log at most; 1: one process). The tables are the same for any "
                                                "number.")] = None,
) -> None:
    """Replay camera, IMU, mocap and joint streams through detection, PnP and the task-priority law."""
    from uamtool import config
    from uamtool.io.logs.topicmap import check_replay_options
    from uamtool.replay.run import replay as run_replay

    flags = {"time_source": time_source, "association": association, "t_offset": t_offset, "t_max_diff": t_max_diff,
             "start": start, "end": end}  # checked as a batch file's [[replay]] options are, named as the options
    check_replay_options(flags, config.Context("command line", {k: "--" + k.replace("_", "-") for k in flags}))
    if log.is_dir():  # a run folder or a dataset folder holding one recording
        for name in ("recording.mcap", "recording.bag"):
            if (log / name).is_file():
                log = log / name
                break
    from uamtool.replay.run import default_out

    out = out or default_out(log)
    kwargs = dict(topic_map=topics, time_source=time_source, association=association, t_offset=t_offset,
                  t_max_diff=t_max_diff, start=start, end=end, rerun=rerun, overwrite=overwrite, max_pixels=max_pixels,
                  workers=workers)
    name = f"{log.parent.name}/{log.name}" if log.stem == "recording" else log.name  # the dataset, not the file
    with ProgressReporter("replay") as bar:
        bar.update(name, f"{name}: opening the log")
        t0 = time.perf_counter()

        def progress(n: int, total: int | None) -> None:
            if n % 10 == 0 or n == total:
                rate = n / max(time.perf_counter() - t0, 1e-9)
                bar.update(name, f"{name}: {n}{'' if total is None else f' / {total}'} frames, "
                                     f"{rate:.0f} frames/s", completed=n, total=total)

        result = run_replay(log, out, progress=progress, **kwargs) if bar.enabled else run_replay(log, out, **kwargs)
    print(result.summary.text())
    print(f"{result.run_dir}: {result.frames} frames replayed, {result.with_pose} with an object pose, "
          f"{result.frames_per_s:.0f} frames/s")
    if result.incomplete:
        from uamtool.errors import IncompleteInput

        raise IncompleteInput(f"{result.incomplete}; replayed up to there (manifest status 'incomplete')")
