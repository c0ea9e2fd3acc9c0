"""Calibration from recorded data: image files and folders, or logs (the driver of ``uamtool calib``).

``calibrate_intrinsics`` (pattern views → K, distortion), ``calibrate_extrinsics`` (hand-eye
against motion capture → ``T_body_cam``), and the input helpers they share with ``uamtool batch``
(``expand_inputs``, ``parse_target``, ``load_object_layout``, ``load_camera``). The maths is in
``uamtool.vision.calibration``; this module reads the files.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import cv2

from uamtool.errors import CalibrationError, ConfigError, InputError
from uamtool.io.inputs import IMAGE_SUFFIXES, read_image, read_text
from uamtool.model.description import parse_objects
from uamtool.replay.calib_log import collect_pattern_views, collect_views
from uamtool.vision import ObjectModel, PinholeCamera
from uamtool.vision.calibration import CalibrationPattern, calibrate_from_views, calibrate_hand_eye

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


def views_for_source(kind: str, src: list[Path] | Path, pattern: Any, topics: Path | None,
                      every: int) -> tuple[list[Any], list[str], tuple[int, int]]:
    if kind == "log":
        return collect_pattern_views(src, topics, pattern, every=every)  # type: ignore[arg-type]
    files: list[Path] = src  # type: ignore[assignment]
    images = [read_image(f) for f in files]  # every file is read (and checked) first
    size = (images[0].shape[1], images[0].shape[0])
    for img, f in zip(images, files):
        if (img.shape[1], img.shape[0]) != size:
            raise CalibrationError(f"{f}: image is {img.shape[1]}x{img.shape[0]}, {files[0]} is {size[0]}x{size[1]}; "
                                   "calibrate one camera resolution at a time")
    return [pattern.detect(img) for img in images], [str(f) for f in files], size


def calibrate_intrinsics(sources: list[tuple[str, list[Path] | Path]], pattern: Any, topics: Path | None, every: int,
                       drop_outliers: bool, fix_k3: bool) -> Any:
    views: list[Any] = []
    names: list[str] = []
    size: tuple[int, int] | None = None
    for kind, src in sources:
        v, n, s = views_for_source(kind, src, pattern, topics, every)
        if size is not None and s != size:
            raise CalibrationError(f"{src}: images are {s[0]}x{s[1]}, earlier inputs {size[0]}x{size[1]}")
        size = s
        views += v
        names += n
    assert size is not None
    return calibrate_from_views(views, names, size, pattern, drop_outliers=drop_outliers,
                                flags=cv2.CALIB_FIX_K3 if fix_k3 else 0)


def load_camera(path: Path) -> Any:
    return PinholeCamera.from_yaml(read_text(path, "camera calibration"), str(path))


def load_object_layout(spec: str) -> Any:
    """A marker layout from TOML: ``dictionary`` and ``markers = [{id, size, translation, rpy_deg}]``,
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
        table, name = doc, name or path.stem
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
