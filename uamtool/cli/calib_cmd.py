"""``uamtool calib intrinsics|extrinsics|timeoffset|check``: camera calibration and its CI check mode."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from uamtool.cli._common import ProgressReporter, reports_errors

calib_app = typer.Typer(help="Camera calibration: intrinsics, camera-to-body extrinsics, camera time offset, "
                        "CI checks.",
                        no_args_is_help=True)

def register(app: typer.Typer) -> None:
    app.add_typer(calib_app, name="calib")


# ------------------------------------------------------------------------------------------ commands
PatternOpt = Annotated[str | None, typer.Option("--pattern", help="chessboard:COLSxROWS:SQUARE (inner corners, m) "
                                                "or charuco:COLSxROWS:SQUARE:MARKER:DICT (squares).")]
TopicsOpt = Annotated[Path | None, typer.Option("--topics", help="Topic map TOML for logs (uamtool info LOG "
                                                "proposes one).")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON document.")]


@calib_app.command("intrinsics")
@reports_errors
def intrinsics(
    images: Annotated[list[Path], typer.Argument(help="Image files, folders of images, or logs (image topic).")],
    pattern: Annotated[str, typer.Option("--pattern", help="chessboard:COLSxROWS:SQUARE (inner corners, m) or "
                                         "charuco:COLSxROWS:SQUARE:MARKER:DICT (squares).")],
    out: Annotated[Path | None, typer.Option("--out", help="Write ROS camera_info YAML here.")] = None,
    topics: TopicsOpt = None,
    every: Annotated[int, typer.Option("--every", min=1, help="Use every n-th frame of a log.")] = 1,
    drop_outliers: Annotated[bool, typer.Option("--drop-outliers", help="Recalibrate without flagged views.")] = False,
    model: Annotated[str, typer.Option("--model", metavar="plumb_bob|rational|fisheye", help="Distortion model: "
                                       "plumb_bob (k1 k2 p1 p2 k3), rational (k1..k6, p1 p2) or fisheye "
                                       "(equidistant k1..k4, cv2.fisheye; OpenCV gives no standard deviations "
                                       "for it: std n/a).")] = "plumb_bob",
    fix: Annotated[list[str] | None, typer.Option("--fix", metavar="PARAM", help="Hold a parameter fixed, "
                                                  "repeatable or comma separated: k1..k6 (at 0), tangential "
                                                  "(p1 = p2 = 0), principal_point, aspect (fisheye: k1..k4, "
                                                  "principal_point); e.g. --fix k3 for few or similar "
                                                  "views.")] = None,
    strict: Annotated[bool, typer.Option("--strict", help="An unreadable image or one without the pattern is an "
                                         "error (default: skipped and listed).")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Camera intrinsics (K, distortion, the standard deviation of each where OpenCV gives one) from pattern
    views, with per-view errors, outliers, the images skipped and warnings about poorly determined
    coefficients."""
    from uamtool.replay.calibration import calibrate_intrinsics, expand_inputs

    from uamtool.io.files import atomic_write
    from uamtool.vision.calibration import CalibrationPattern

    pat = CalibrationPattern.parse(pattern)
    fixed = [p.strip() for item in (fix or []) for p in item.split(",") if p.strip()]
    res = calibrate_intrinsics(expand_inputs(images), pat, topics, every, drop_outliers, model=model, fix=fixed,
                               strict=strict)
    if out is not None:
        with atomic_write(out, encoding="utf-8") as f:
            f.write(res.camera.to_yaml())
    if as_json:
        print(json.dumps({**res.to_dict(), "fixed": fixed, "out": None if out is None else str(out)}, indent=2))
        return
    print(f"{res.n_used} of {len(res.views)} views used, rms {res.rms_px:.4f} px ({pat.spec}, {res.model}"
          + (f", fixed: {', '.join(fixed)}" if fixed else "") + ")")
    for name, (value, std) in res.parameters.items():
        unit = " px" if name in ("fx", "fy", "cx", "cy") else ""
        spread = "fixed" if std == 0 else (f"\u00b1 {std:.3g}" if std == std else "std n/a")
        print(f"  {name:3s} = {value:12.6g} {spread}{unit}")
    print("per-view reprojection error (rms):")
    for v in res.views:
        if not v.found:
            continue  # listed under "skipped"
        flag = "  OUTLIER" + ("" if drop_outliers else " (--drop-outliers leaves it out)") if v.outlier else ""
        state = f"{v.rms_px:.4f} px" if v.used or v.outlier else "not used"
        print(f"  {v.name}: {state}{flag}")
    if res.skipped:
        print(f"skipped {len(res.skipped)} input(s):")
        for name, reason in res.skipped[:20]:
            print(f"  {name}: {reason}")
        if len(res.skipped) > 20:
            print(f"  ... and {len(res.skipped) - 20} more (all in --json)")
    for w in res.warnings:
        print(f"warning: {w}")
    if out is not None:
        print(f"wrote {out}")


@calib_app.command("extrinsics")
@reports_errors
def extrinsics(
    log: Annotated[Path, typer.Argument(help="Log with camera images and the mocap body pose.")],
    topics: TopicsOpt = None,
    pattern: PatternOpt = None,
    obj: Annotated[str | None, typer.Option("--object", help="Marker layout TOML (markers = [{id, size, "
                                            "translation, rpy_deg}]), or FILE#NAME for [objects.NAME].")] = None,
    camera: Annotated[Path | None, typer.Option("--camera", help="Intrinsics YAML instead of the log's "
                                                "CameraInfo.")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Write the extrinsics YAML here.")] = None,
    method: Annotated[str, typer.Option("--method", help="auto, tsai, park, horaud, andreff, daniilidis, shah, "
                                        "li, direct (tracked target).")] = "auto",
    min_rotation: Annotated[float, typer.Option("--min-rotation", help="Least rotation (deg) between any two "
                                                "used views.")] = 5.0,
    every: Annotated[int, typer.Option("--every", min=1, help="Use every n-th camera frame.")] = 1,
    target_stream: Annotated[str, typer.Option("--target-stream", help="Topic-map [groundtruth] name of a "
                                               "mocap-tracked target.")] = "target",
    time_source: Annotated[str | None, typer.Option("--time-source", help="header or log (default: the topic "
                                                    "map's).")] = None,
    t_max_diff: Annotated[float | None, typer.Option("--t-max-diff", help="Largest image-to-mocap time gap (s) "
                                                     "(default: the topic map's).")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Camera-to-body extrinsics T_body_cam from a log: hand-eye against mocap (all methods, spread, residuals)."""
    from uamtool.replay.calibration import calibrate_extrinsics, parse_target

    from uamtool.io.files import atomic_write
    from uamtool.vision.calibration import extrinsics_to_yaml

    res, views = calibrate_extrinsics(log, topics, parse_target(pattern, obj), camera, method, min_rotation, every,
                                     target_stream, time_source, t_max_diff)
    if out is not None:
        with atomic_write(out, encoding="utf-8") as f:
            f.write(extrinsics_to_yaml(res, f"from {log}"))
    if as_json:
        print(json.dumps({**res.to_dict(), "log": views.to_dict(), "out": None if out is None else str(out)}, indent=2))
        return
    import numpy as np

    r = res.residuals[res.method]
    print(f"{log}: {views.to_dict()['frames_used']} of {views.frames_total} frames with the target, "
          f"{res.n_used} views used ({res.n_pairs} pairs)")
    print(f"T_body_cam ({res.method}):")
    for row in np.asarray(res.T_body_cam):
        print("  " + "  ".join(f"{v: .6f}" for v in row))
    print(f"AX=XB residual rms {r['rot_deg_rms']:.4f} deg / {r['trans_mm_rms']:.3f} mm; "
          f"spread over methods {res.spread_deg:.4f} deg / {res.spread_mm:.3f} mm")
    print("per method: AX=XB residual rms, and the distance of its solution from the chosen one:")
    for name, rr in res.residuals.items():
        d_deg, d_mm = res.method_spread.get(name, (float("nan"), float("nan")))
        mark = "  (chosen)" if name == res.method else ""
        print(f"  {name:10s} {rr['rot_deg_rms']:8.4f} deg {rr['trans_mm_rms']:8.3f} mm   "
              f"from chosen {d_deg:8.4f} deg {d_mm:8.3f} mm{mark}")
    shown = res.pairs if len(res.pairs) <= 15 else res.worst_pairs(10)
    print(f"AX=XB residual per pose pair ({'all' if len(shown) == len(res.pairs) else 'the worst 10 of'} "
          f"{len(res.pairs)}, by the log times of its two views; all in --json):")
    for i, j, rot, trans in shown:
        print(f"  t = {views.t[i]:8.3f} s / {views.t[j]:8.3f} s  {rot:8.4f} deg {trans:8.3f} mm")
    if out is not None:
        print(f"wrote {out}")


@calib_app.command("timeoffset")
@reports_errors
def timeoffset(
    log: Annotated[Path, typer.Argument(help="Log with camera images of a static marker object and the IMU or "
                                        "mocap body pose (a simulate run folder too).")],
    topics: TopicsOpt = None,
    reference: Annotated[str, typer.Option("--reference", metavar="auto|imu|mocap", help="Compare with the gyro "
                                           "([imu]), the mocap attitude ([base_pose]), or auto: the gyro when the "
                                           "topic map names one.")] = "auto",
    time_source: Annotated[str, typer.Option("--time-source", metavar="header|log", help="Time base of every "
                                             "stream: header stamps (where clocks disagree) or log (receive) "
                                             "times.")] = "header",
    obj: Annotated[str | None, typer.Option("--object", help="Marker layout TOML, or FILE#NAME for "
                                            "[objects.NAME] (default: the object replay uses).")] = None,
    estimate_rotation: Annotated[bool, typer.Option("--estimate-rotation", help="Solve the camera's rotation in "
                                                    "the body frame from the rates instead of taking the topic "
                                                    "map's or the vehicle's.")] = False,
    max_offset: Annotated[float, typer.Option("--max-offset", min=0.002, help="Search the offset within "
                                              "\u00b1 this (s).")] = 0.2,
    as_json: JsonOpt = False,
) -> None:
    """Camera-to-mocap/IMU time offset from the log alone: the angular rate implied by successive marker poses
    against the gyro (or mocap), correlated over candidate offsets. Prints t_offset with t_mocap = t_camera +
    t_offset (what replay --t-offset takes) and its uncertainty; refuses (exit 3) a log without enough motion."""
    from uamtool.replay.calibration import parse_target
    from uamtool.replay.timeoffset import time_offset_from_log

    target = parse_target(None, obj) if obj is not None else None
    name = f"{log.resolve().parent.name}/{log.name}" if log.stem == "recording" else log.name
    kwargs: dict[str, Any] = dict(reference=reference, time_source=time_source, obj=target, max_offset=max_offset,
                                  R_body_cam="estimate" if estimate_rotation else None)
    with ProgressReporter("calib timeoffset") as bar:
        bar.update(name, f"{name}: reading the reference rates")

        def progress(n: int, total: int | None) -> None:
            if n % 10 == 0 or n == total:
                bar.update(name, f"{name}: {n}{'' if total is None else f' / {total}'} frames measured",
                           completed=n, total=total)

        res = time_offset_from_log(log, topics, progress=progress if bar.enabled else None, **kwargs)
    if as_json:
        print(json.dumps(res.to_dict(), indent=2))
        return
    second = "none" if res.second_peak is None else f"{res.second_peak:.2f}"
    print(f"{log}: t_offset = {res.t_offset:+.4f} s \u00b1 {res.uncertainty:.4f} s "
          f"(t_{res.reference} = t_camera + t_offset, {res.time_source} time)")
    print(f"  correlation {res.correlation:.3f} at the peak (next best {second}), peak width {res.peak_width:.3f} s "
          f"at half prominence; {res.pairs_used} frame pairs used ({res.pairs_rejected} outliers left out) of "
          f"{res.frames_with_pose} frames with a pose in {res.frames}")
    print(f"  reference: {res.reference} ({res.reference_samples} samples), rate std {res.rate_std:.3f} rad/s; "
          f"camera rotation R_body_cam: {res.R_body_cam_source}")
    if res.topic_map_t_offset:
        print(f"  the topic map's [time] t_offset ({res.topic_map_t_offset:g} s) was not applied: this is the whole "
              "offset")
    print(f"use it: {res.command()}")


@calib_app.command("check")
@reports_errors
def check(
    inputs: Annotated[list[Path], typer.Argument(help="Logs (extrinsics, or intrinsics from an image topic), "
                                                 "image files or folders (intrinsics).")],
    expected: Annotated[Path, typer.Option("--expected", help="Stored calibration: camera_info YAML "
                                           "(intrinsics) or extrinsics YAML with T_body_cam.")],
    tolerance: Annotated[list[str] | None, typer.Option("--tolerance", help="KEY=VALUE, repeatable or comma "
                                                        "separated: reproj_px, f_px, c_px, rot_deg, trans_mm.")] = None,
    pattern: PatternOpt = None,
    obj: Annotated[str | None, typer.Option("--object", help="Marker layout TOML (extrinsics).")] = None,
    topics: TopicsOpt = None,
    camera: Annotated[Path | None, typer.Option("--camera", help="Intrinsics YAML for extrinsics checks.")] = None,
    junit: Annotated[Path | None, typer.Option("--junit", help="Write a JUnit-XML result here.")] = None,
    result: Annotated[Path | None, typer.Option("--result", help="Write a JSON result here.")] = None,
    every: Annotated[int, typer.Option("--every", min=1, help="Use every n-th camera frame of a log.")] = 1,
    as_json: JsonOpt = False,
) -> None:
    """Recompute the calibration from INPUTS and fail (exit 3) when it is out of tolerance of --expected."""
    from uamtool.replay.calibration import calibrate_extrinsics, calibrate_intrinsics, expand_inputs, parse_target

    from uamtool.io.inputs import read_text
    from uamtool.errors import CheckFailed, InputError, UamtoolError
    from uamtool.io.files import atomic_write, write_json
    from uamtool.vision.calibration import (
        CheckReport,
        check_extrinsics,
        check_intrinsics,
        extrinsics_from_yaml,
        parse_tolerances,
    )

    tol = parse_tolerances(tolerance or [])
    text = read_text(expected, "expected calibration")
    mode = "extrinsics" if "T_body_cam" in text else "intrinsics"
    items: list[Any] = []
    errors: list[tuple[str, str]] = []
    if mode == "extrinsics":
        T_expected = extrinsics_from_yaml(text, str(expected))
        target = parse_target(pattern, obj)
        for log in inputs:
            try:
                res, _ = calibrate_extrinsics(log, topics, target, camera, "auto", 5.0, every, "target")
                items += check_extrinsics(T_expected, res, str(log), tol)
            except UamtoolError as exc:
                errors.append((str(log), str(exc)))
    else:
        from uamtool.vision import PinholeCamera
        from uamtool.vision.calibration import CalibrationPattern

        stored = PinholeCamera.from_yaml(text, str(expected))
        if pattern is None:
            raise InputError("an intrinsics check needs --pattern chessboard:COLSxROWS:SQUARE or charuco:...")
        pat = CalibrationPattern.parse(pattern)
        for kind, src in expand_inputs(inputs):
            name = str(src) if kind == "log" else (str(src[0].parent) if len(src) > 1 else str(src[0]))  # type: ignore[index]
            try:
                res = calibrate_intrinsics([(kind, src)], pat, topics, every)
                items += check_intrinsics(stored, res, name, tol)
                # an unreadable file is an error of the check; a view without the pattern is normal in a set
                errors += [(image, why) for image, why in res.skipped if why != "no pattern found"]
            except UamtoolError as exc:
                errors.append((name, str(exc)))
    report = CheckReport(mode, items, errors)
    doc = {**report.to_dict(), "expected": str(expected), "tolerances": tol}
    if junit is not None:
        with atomic_write(junit, encoding="utf-8") as f:
            f.write(report.to_junit_xml())
    if result is not None:
        write_json(result, doc)
    if as_json:
        print(json.dumps(doc, indent=2))
    else:
        for it in items:
            mark = "ok  " if it.passed else "FAIL"
            print(f"{mark} {it.source}: {it.case} = {it.value:.4g} {it.unit} (tolerance {it.tolerance:g})")
        for src, msg in errors:
            print(f"ERR  {src}: {msg}")
    if not report.passed:
        raise CheckFailed(f"calib check: {report.n_failed} of {len(items)} values out of tolerance, "
                          f"{len(errors)} input(s) could not be evaluated")
