"""Calibration from recorded data: image files and folders, or logs (the driver of ``uamtool calib``).

``calibrate_intrinsics`` (pattern views → K, distortion), ``calibrate_extrinsics`` (hand-eye
against motion capture → ``T_body_cam``), and the input helpers they share with ``uamtool batch``
(``expand_inputs``, ``parse_target``, ``load_object_layout``, ``load_camera``). The maths is in
``uamtool.vision.calibration``; this module reads the files.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any


from uamtool.errors import CalibrationError, ConfigError, InputError
from uamtool.io.inputs import IMAGE_SUFFIXES, read_image, read_text
from uamtool.model.description import parse_objects
from uamtool.replay.calib_log import collect_pattern_views, collect_views
from uamtool.vision import ObjectModel, PinholeCamera
from uamtool.vision.calibration import CalibrationPattern, calibrate_from_views, calibrate_hand_eye
from uamtool.vision.calibration.intrinsics import calibrate_flags

__all__ = ["LOG_SUFFIXES", "calibrate_extrinsics", "calibrate_intrinsics", "expand_inputs", "is_log",
           "load_camera", "load_object_layout", "parse_target"]

LOG_SUFFIXES = {".bag", ".mcap", ".db3"}

def is_log(p: Path) -> bool:
    return p.suffix.lower() in LOG_SUFFIXES or (p.is_dir() and (p / "metadata.yaml").is_file())


def expand_inputs(inputs: list[Path]) -> list[tuple[str, list[Path] | Path]]:
    """Group inputs into sources: ("log", path) or ("images", [files]); folders expand to their images."""

    sources: list[tuple[str, list[Path] | Path]] = []
    loose: list[Path] = []
    for p in inputs:
        if not p.exists():
            raise InputError(f"{p}: no such file or folder")
        if is_log(p):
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


def views_for_source(kind: str, src: list[Path] | Path, pattern: Any, topics: Path | None, every: int,
                     strict: bool = False) -> tuple[list[Any], list[str], tuple[int, int] | None, list[tuple[str, str]]]:
    """Pattern views of one source: (views, names, (width, height) or None, unreadable (name, reason)).

    An image file that cannot be read is left out and listed (with ``strict``: an :class:`InputError`).
    The image size is that of the images in which the pattern was found; an image without the pattern
    may have any size (a blank or foreign frame), one with it must match.

    Raises:
        InputError: ``strict`` and an unreadable file.
        CalibrationError: pattern views of different sizes.
    """
    if kind == "log":
        v, n, size = collect_pattern_views(src, topics, pattern, every=every)  # type: ignore[arg-type]
        return v, n, size, []
    files: list[Path] = src  # type: ignore[assignment]
    unreadable: list[tuple[str, str]] = []
    views: list[Any] = []
    names: list[str] = []
    size: tuple[int, int] | None = None
    first: Path | None = None
    for f in files:
        try:
            img = read_image(f)
        except InputError as exc:
            if strict:
                raise InputError(f"{exc} (--strict: every image must be readable)") from None
            unreadable.append((str(f), str(exc).removeprefix(f"{f}: ")))
            continue
        view = pattern.detect(img)
        if view is not None:
            here = (img.shape[1], img.shape[0])
            if size is None:
                size, first = here, f
            elif here != size:
                raise CalibrationError(f"{f}: image is {here[0]}x{here[1]}, {first} is {size[0]}x{size[1]}; "
                                       "calibrate one camera resolution at a time")
        views.append(view)
        names.append(str(f))
    return views, names, size, unreadable


def calibrate_intrinsics(sources: list[tuple[str, list[Path] | Path]], pattern: Any, topics: Path | None, every: int,
                         drop_outliers: bool = False, *, model: str = "plumb_bob",
                         fix: Sequence[str] = (), strict: bool = False) -> Any:
    """Calibrate intrinsics from image files, folders and logs (``uamtool calib intrinsics``).

    Args:
        sources: from :func:`expand_inputs`.
        drop_outliers: recalibrate without the flagged views.
        model, fix: distortion model and fixed parameters (:func:`uamtool.vision.calibration.calibrate_flags`).
        strict: an unreadable image or one without the pattern is an error instead of a skipped input.

    Returns:
        The :class:`~uamtool.vision.calibration.IntrinsicsResult`; its ``skipped`` lists every unused input
        (unreadable files first, then the images without the pattern).

    Raises:
        InputError: ``strict`` and an unreadable image.
        CalibrationError: ``strict`` and an image without the pattern; fewer than 3 views; an unknown
            model or parameter; pattern views of different sizes.
    """
    fixed = list(dict.fromkeys(fix))
    flags = calibrate_flags(model, fixed)  # a bad --model/--fix fails before any image is read
    views: list[Any] = []
    names: list[str] = []
    unreadable: list[tuple[str, str]] = []
    size: tuple[int, int] | None = None
    for kind, src in sources:
        v, n, s, bad = views_for_source(kind, src, pattern, topics, every, strict)
        if s is not None:
            if size is not None and s != size:
                raise CalibrationError(f"{src}: images are {s[0]}x{s[1]}, earlier inputs {size[0]}x{size[1]}")
            size = s
        views += v
        names += n
        unreadable += bad
    if strict:
        missing = [n for n, v in zip(names, views) if v is None or len(v.image_points) < pattern.min_points]
        if missing:
            raise CalibrationError(f"{missing[0]}: no {pattern.spec} pattern found (--strict)"
                                   + (f"; nor in {len(missing) - 1} more" if len(missing) > 1 else ""))
    if not views:
        raise CalibrationError("no readable image: " + "; ".join(f"{n}: {r}" for n, r in unreadable))
    # without any pattern view the size is never used: calibrate_from_views reports the missing views first
    res = calibrate_from_views(views, names, size or (0, 0), pattern, drop_outliers=drop_outliers, flags=flags,
                               model=model)
    return dataclasses.replace(res, skipped=tuple(unreadable) + res.skipped)


def load_camera(path: Path) -> Any:
    return PinholeCamera.from_yaml(read_text(path, "camera calibration"), str(path))


def load_object_layout(spec: str) -> Any:
    """A marker layout from TOML: ``name`` (optional), ``dictionary`` and ``markers = [{id, size, translation, rpy_deg}]``,
    or a vehicle description / file with ``[objects.NAME]`` tables (``file.toml#NAME`` picks one)."""

    path_s, _, name = spec.partition("#")
    path = Path(path_s)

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
        table = dict(doc)
        own = table.pop("name", None)  # a bare layout may name its object
        name = name or (str(own) if own else path.stem)
    return ObjectModel.from_description(parse_objects({name: table}, str(path))[name])


def parse_target(pattern: str | None, obj: str | None) -> Any:
    if (pattern is None) == (obj is None):
        raise InputError("give exactly one target: --pattern chessboard:COLSxROWS:SQUARE|charuco:... or "
                         "--object layout.toml")
    return CalibrationPattern.parse(pattern) if pattern else load_object_layout(obj)  # type: ignore[arg-type]


def calibrate_extrinsics(log: Path, topics: Path | None, target: Any, camera: Path | None, method: str,
                        min_rotation: float, every: int, target_stream: str, time_source: str | None = None,
                        t_max_diff: float | None = None) -> tuple[Any, Any]:
    if not log.exists():
        raise InputError(f"{log}: no such log")
    cam = load_camera(camera) if camera is not None else None
    views = collect_views(log, topics, target=target, camera=cam, every=every, target_stream=target_stream,
                          time_source=time_source, t_max_diff=t_max_diff)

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
