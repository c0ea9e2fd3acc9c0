"""``uamtool metrics ape|rpe GT EST``: evo-compatible pose-error statistics for two trajectory files."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from uamtool.cli._common import reports_errors

metrics_app = typer.Typer(help="Pose-error statistics (APE, RPE) between a ground truth and an estimate, as evo.",
                          no_args_is_help=True)


class Fmt(str, Enum):
    tum = "tum"
    kitti = "kitti"
    euroc = "euroc"
    bag = "bag"


class Align(str, Enum):
    none = "none"
    se3 = "se3"
    sim3 = "sim3"
    scale = "scale"
    origin = "origin"
    yaw = "yaw"


class Relation(str, Enum):
    trans = "trans"
    angle_deg = "angle_deg"
    angle_rad = "angle_rad"
    rot = "rot"
    full = "full"
    point_distance = "point_distance"


class DeltaUnit(str, Enum):
    f = "f"
    m = "m"


def register(app: typer.Typer) -> None:
    app.add_typer(metrics_app, name="metrics")


GtArg = Annotated[Path, typer.Argument(help="Ground-truth (reference) trajectory file or bag.")]
EstArg = Annotated[Path, typer.Argument(help="Estimated trajectory file or bag.")]
FmtOpt = Annotated[Fmt, typer.Option("--format", "-f", help="tum, kitti (no stamps: compared by index), euroc "
                                                             "(ground truth as EuRoC CSV, estimate as TUM, as evo) "
                                                             "or bag (ROS 1/2 bag or MCAP, with --topic).")]
TopicOpt = Annotated[str | None, typer.Option("--topic", help="Bag topic (both inputs), TOPIC or TOPIC:CHILD_FRAME "
                                                              "for TF.")]
GtTopicOpt = Annotated[str | None, typer.Option("--gt-topic", help="Bag topic of the ground truth, if different.")]
AlignOpt = Annotated[Align, typer.Option("--align", "-a", help="Alignment of the estimate onto the ground truth.")]
NAlignOpt = Annotated[int, typer.Option("--n-align", help="Align using only the first N poses (-1: all).")]
RelOpt = Annotated[Relation, typer.Option("--relation", "-r", help="Pose relation: trans (m), angle_deg, angle_rad, "
                                                                   "rot (‖R−I‖_F), full (‖E−I‖_F).")]
MaxDiffOpt = Annotated[float, typer.Option("--t-max-diff", help="Largest stamp difference to associate poses (s).")]
OffsetOpt = Annotated[float, typer.Option("--t-offset", help="Time offset added to the estimate's stamps (s).")]
InterpOpt = Annotated[bool, typer.Option("--interpolate", help="Resample the denser trajectory at the matched "
                                                               "stamps instead of taking the nearest pose.")]
TimeSourceOpt = Annotated[str, typer.Option("--time-source", help="Bags: header (header.stamp) or log (receive "
                                                                  "time).")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON document (info, stats).")]
ArraysOpt = Annotated[bool, typer.Option("--arrays", help="With --json, include the stamps and error arrays.")]
SortOpt = Annotated[bool, typer.Option("--sort", help="Sort poses by stamp and drop exact duplicates (with a "
                                                      "warning) instead of refusing stamps not strictly increasing.")]


@metrics_app.command("ape")
@reports_errors
def ape_cmd(gt: GtArg, est: EstArg, fmt: FmtOpt = Fmt.tum, topic: TopicOpt = None, gt_topic: GtTopicOpt = None,
            align: AlignOpt = Align.none, n_align: NAlignOpt = -1, relation: RelOpt = Relation.trans,
            t_max_diff: MaxDiffOpt = 0.01, t_offset: OffsetOpt = 0.0, interpolate: InterpOpt = False,
            time_source: TimeSourceOpt = "header", as_json: JsonOpt = False, arrays: ArraysOpt = False,
            sort: SortOpt = False) -> None:
    """Absolute pose error (evo_ape)."""
    _run("ape", gt, est, fmt, topic, gt_topic, align, n_align, relation, t_max_diff, t_offset, interpolate,
         1.0, DeltaUnit.f, False, as_json, arrays, time_source, sort)


@metrics_app.command("rpe")
@reports_errors
def rpe_cmd(gt: GtArg, est: EstArg, fmt: FmtOpt = Fmt.tum, topic: TopicOpt = None, gt_topic: GtTopicOpt = None,
            align: AlignOpt = Align.none, n_align: NAlignOpt = -1, relation: RelOpt = Relation.trans,
            t_max_diff: MaxDiffOpt = 0.01, t_offset: OffsetOpt = 0.0, interpolate: InterpOpt = False,
            delta: Annotated[float, typer.Option("--delta", "-d", help="Pair distance.")] = 1.0,
            delta_unit: Annotated[DeltaUnit, typer.Option("--delta-unit", "-u",
                                                          help="f: frames, m: metres of path.")] = DeltaUnit.f,
            all_pairs: Annotated[bool, typer.Option("--all-pairs", help="All overlapping pairs.")] = False,
            time_source: TimeSourceOpt = "header", as_json: JsonOpt = False, arrays: ArraysOpt = False,
            sort: SortOpt = False) -> None:
    """Relative pose error (evo_rpe)."""
    _run("rpe", gt, est, fmt, topic, gt_topic, align, n_align, relation, t_max_diff, t_offset, interpolate,
         delta, delta_unit, all_pairs, as_json, arrays, time_source, sort)


def _run(metric: str, gt: Path, est: Path, fmt: Fmt, topic: str | None, gt_topic: str | None, align: Align,
         n_align: int, relation: Relation, t_max_diff: float, t_offset: float, interpolate: bool, delta: float,
         delta_unit: DeltaUnit, all_pairs: bool, as_json: bool, arrays: bool, time_source: str = "header",
         sort: bool = False) -> None:
    from uamtool.metrics import evaluate
    from uamtool.io.trajectory import read_trajectory

    est_fmt = "tum" if fmt is Fmt.euroc else fmt.value  # evo's euroc mode: CSV ground truth, TUM estimate
    ref = read_trajectory(gt, fmt.value, gt_topic or topic, time_source, sort=sort)
    traj = read_trajectory(est, est_fmt, topic, time_source, sort=sort)
    res, al = evaluate(ref, traj, metric=metric, relation=relation.value, alignment=align.value, n_align=n_align,
                       max_diff=t_max_diff, offset=t_offset, sync="interpolate" if interpolate else "nearest",
                       delta=delta, delta_unit=delta_unit.value, all_pairs=all_pairs)
    if as_json:
        doc = res.as_dict(arrays=arrays)
        doc["alignment"] = al.as_dict()
        print(json.dumps(doc, indent=2))
        return
    unit = f" ({res.unit})" if res.unit else ""
    head = f"{metric.upper()} w.r.t. {relation.value}{unit}, alignment {al.method}"
    if al.method in ("sim3", "scale"):
        head += f" (scale {al.scale:.6f})"
    if metric == "rpe":
        head += f", delta {delta:g} {'frames' if delta_unit is DeltaUnit.f else 'm'}, {res.info['n_pairs']} pairs"
    print(head)
    print(f"matched {res.info['n_matched']} of {res.info['n_ref']} reference / {res.info['n_est']} estimated poses")
    for k, v in res.stats.items():
        print(f"{k:>8s}  {v:.6f}")
