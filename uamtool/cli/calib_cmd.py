"""``uamtool calib intrinsics|extrinsics|check``: camera calibration and its CI check mode."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from uamtool.cli._common import reports_errors

calib_app = typer.Typer(help="Camera calibration: intrinsics, camera-to-body extrinsics, CI checks.",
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
    fix_k3: Annotated[bool, typer.Option("--fix-k3", help="Keep k3 = 0 (few or central views).")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Camera intrinsics (K, plumb_bob distortion) from pattern views, with per-view errors and outliers."""
    from uamtool.replay.calibration import calibrate_intrinsics, expand_inputs

    from uamtool.io.files import atomic_write
    from uamtool.vision.calibration import CalibrationPattern

    pat = CalibrationPattern.parse(pattern)
    res = calibrate_intrinsics(expand_inputs(images), pat, topics, every, drop_outliers, fix_k3)
    if out is not None:
        with atomic_write(out, encoding="utf-8") as f:
            f.write(res.camera.to_yaml())
    if as_json:
        print(json.dumps({**res.to_dict(), "out": None if out is None else str(out)}, indent=2))
        return
    c = res.camera
    print(f"{res.n_used} of {len(res.views)} views used, rms {res.rms_px:.4f} px ({pat.spec})")
    print(f"fx {c.fx:.3f}  fy {c.fy:.3f}  cx {c.cx:.3f}  cy {c.cy:.3f}")
    print("distortion " + " ".join(f"{v:.6g}" for v in c.distortion))
    for v in res.views:
        flag = "  OUTLIER" if v.outlier else ""
        state = f"{v.rms_px:.4f} px" if v.used or v.outlier else ("no pattern" if not v.found else "not used")
        print(f"  {v.name}: {state}{flag}")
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
    if out is not None:
        print(f"wrote {out}")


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
                res = calibrate_intrinsics([(kind, src)], pat, topics, every, False, False)
                items += check_intrinsics(stored, res, name, tol)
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
