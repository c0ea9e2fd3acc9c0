"""``uamtool calib intrinsics|extrinsics|check``: camera calibration and its CI check mode."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from uamtool.cli._common import reports_errors

calib_app = typer.Typer(help="Camera calibration: intrinsics, camera-to-body extrinsics, CI checks.",
                        no_args_is_help=True)

LOG_SUFFIXES = {".bag", ".mcap", ".db3"}


def register(app: typer.Typer) -> None:
    app.add_typer(calib_app, name="calib")


# ------------------------------------------------------------------------------------------ inputs
def _is_log(p: Path) -> bool:
    return p.suffix.lower() in LOG_SUFFIXES or (p.is_dir() and (p / "metadata.yaml").is_file())


def _expand_images(inputs: list[Path]) -> list[tuple[str, list[Path] | Path]]:
    """Group inputs into sources: ("log", path) or ("images", [files]); folders expand to their images."""
    from uamtool.cli.vision_cmd import IMAGE_SUFFIXES
    from uamtool.errors import InputError

    sources: list[tuple[str, list[Path] | Path]] = []
    loose: list[Path] = []
    for p in inputs:
        if not p.exists():
            raise InputError(f"{p}: no such file or folder")
        if _is_log(p):
            sources.append(("log", p))
        elif p.is_dir():
            files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
            if not files:
                raise InputError(f"{p}: the folder has no images ({', '.join(sorted(IMAGE_SUFFIXES))})")
            sources.append(("images", files))
        else:
            loose.append(p)
    if loose:
        sources.insert(0, ("images", loose))
    return sources


def _views_for_source(kind: str, src: list[Path] | Path, pattern: Any, topics: Path | None,
                      every: int) -> tuple[list[Any], list[str], tuple[int, int]]:
    from uamtool.cli.vision_cmd import read_image
    from uamtool.errors import CalibrationError

    if kind == "log":
        from uamtool.replay.calib_log import collect_pattern_views

        return collect_pattern_views(src, topics, pattern, every=every)  # type: ignore[arg-type]
    files: list[Path] = src  # type: ignore[assignment]
    images = [read_image(f) for f in files]  # every file is read (and checked) first
    size = (images[0].shape[1], images[0].shape[0])
    for img, f in zip(images, files):
        if (img.shape[1], img.shape[0]) != size:
            raise CalibrationError(f"{f}: image is {img.shape[1]}x{img.shape[0]}, {files[0]} is {size[0]}x{size[1]}; "
                                   "calibrate one camera resolution at a time")
    return [pattern.detect(img) for img in images], [str(f) for f in files], size


def _calibrate_sources(sources: list[tuple[str, list[Path] | Path]], pattern: Any, topics: Path | None, every: int,
                       drop_outliers: bool, fix_k3: bool) -> Any:
    import cv2

    from uamtool.errors import CalibrationError
    from uamtool.vision.calibration import calibrate_from_views

    views: list[Any] = []
    names: list[str] = []
    size: tuple[int, int] | None = None
    for kind, src in sources:
        v, n, s = _views_for_source(kind, src, pattern, topics, every)
        if size is not None and s != size:
            raise CalibrationError(f"{src}: images are {s[0]}x{s[1]}, earlier inputs {size[0]}x{size[1]}")
        size = s
        views += v
        names += n
    assert size is not None
    return calibrate_from_views(views, names, size, pattern, drop_outliers=drop_outliers,
                                flags=cv2.CALIB_FIX_K3 if fix_k3 else 0)


def _load_camera(path: Path) -> Any:
    from uamtool.cli.vision_cmd import read_text
    from uamtool.vision import PinholeCamera

    return PinholeCamera.from_yaml(read_text(path, "camera calibration"), str(path))


def load_object_layout(spec: str) -> Any:
    """A marker layout from TOML: ``dictionary`` and ``markers = [{id, size, translation, rpy_deg}]``,
    or a vehicle description / file with ``[objects.NAME]`` tables (``file.toml#NAME`` picks one)."""
    import tomllib

    from uamtool.errors import ConfigError
    from uamtool.model.description import _parse_object, _Reader
    from uamtool.vision import ObjectModel

    path_s, _, name = spec.partition("#")
    path = Path(path_s)
    from uamtool.cli.vision_cmd import read_text

    try:
        doc = tomllib.loads(read_text(path, "object layout"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    if "objects" in doc:
        objs = doc["objects"]
        if not isinstance(objs, dict) or not objs:
            raise ConfigError(f"{path}: [objects] has no object tables")
        if not name:
            if len(objs) != 1:
                raise ConfigError(f"{path}: several objects ({', '.join(objs)}); pick one with {path}#NAME")
            name = next(iter(objs))
        if name not in objs:
            raise ConfigError(f"{path}: no object {name!r} (objects: {', '.join(objs)})")
        table = objs[name]
    else:
        table, name = doc, name or path.stem
    return ObjectModel.from_description(_parse_object(_Reader(str(path)), name, table))


def _target(pattern: str | None, obj: str | None) -> Any:
    from uamtool.errors import InputError
    from uamtool.vision.calibration import CalibrationPattern

    if (pattern is None) == (obj is None):
        raise InputError("give exactly one target: --pattern chessboard:COLSxROWS:SQUARE|charuco:... or "
                         "--object layout.toml")
    return CalibrationPattern.parse(pattern) if pattern else load_object_layout(obj)  # type: ignore[arg-type]


def _extrinsics_for_log(log: Path, topics: Path | None, target: Any, camera: Path | None, method: str,
                        min_rotation: float, every: int, target_stream: str, time_source: str | None = None,
                        t_max_diff: float | None = None) -> tuple[Any, Any]:
    from uamtool.errors import InputError
    from uamtool.replay.calib_log import collect_views
    from uamtool.vision.calibration import calibrate_hand_eye

    if not log.exists():
        raise InputError(f"{log}: no such log")
    cam = _load_camera(camera) if camera is not None else None
    views = collect_views(log, topics, target=target, camera=cam, every=every, target_stream=target_stream,
                          time_source=time_source, t_max_diff=t_max_diff)
    from uamtool.errors import CalibrationError

    if len(views.T_cam_target) < 3:
        why = ", ".join(f"{k}: {v}" for k, v in views.skipped.most_common()) or "no frames"
        raise CalibrationError(f"{log}: the target was seen with a body pose in {len(views.T_cam_target)} of "
                               f"{views.frames_total} frames, need at least 3 ({why})")
    try:
        res = calibrate_hand_eye(views.T_world_body, views.T_cam_target, T_world_target=views.T_world_target,
                                 min_rotation_deg=min_rotation, method=method)
    except CalibrationError as exc:
        raise CalibrationError(f"{log}: {exc}") from None
    return res, views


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
    from uamtool.record.files import atomic_write
    from uamtool.vision.calibration import CalibrationPattern

    pat = CalibrationPattern.parse(pattern)
    res = _calibrate_sources(_expand_images(images), pat, topics, every, drop_outliers, fix_k3)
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
    from uamtool.record.files import atomic_write
    from uamtool.vision.calibration import extrinsics_to_yaml

    res, views = _extrinsics_for_log(log, topics, _target(pattern, obj), camera, method, min_rotation, every,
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
    from uamtool.cli.vision_cmd import read_text
    from uamtool.errors import CheckFailed, InputError, UamtoolError
    from uamtool.record.files import atomic_write, write_json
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
        target = _target(pattern, obj)
        for log in inputs:
            try:
                res, _ = _extrinsics_for_log(log, topics, target, camera, "auto", 5.0, every, "target")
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
        for kind, src in _expand_images(inputs):
            name = str(src) if kind == "log" else (str(src[0].parent) if len(src) > 1 else str(src[0]))  # type: ignore[index]
            try:
                res = _calibrate_sources([(kind, src)], pat, topics, every, False, False)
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
