"""Calibration views from a recorded log: the driver behind ``uamtool calib extrinsics LOG``.

The log is read once with :func:`uamtool.io.logs.open_log` (rosbags ``AnyReader``: ROS 1 ``.bag``,
ROS 2 bag folders, bare ``.mcap``/``.db3``), so the camera frames come with the mocap body pose
``T_world_body`` interpolated to the frame time exactly as in replay. In each frame the target is
found by the core (:mod:`uamtool.vision`): a chessboard/ChArUco pattern (``solvePnP`` with the
frame's intrinsics) or a marker layout (:class:`~uamtool.vision.ObjectPoseEstimator`). When the
topic map has a ``[groundtruth] target`` stream (mocap tracks the target), its pose is kept as
``T_world_target``.

Example::

    views = collect_views("calib.mcap", "topics.toml", target=CalibrationPattern.parse("chessboard:9x6:0.025"))
    result = calibrate_hand_eye(views.T_world_body, views.T_cam_target, T_world_target=views.T_world_target)
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uamtool.errors import CalibrationError, LogError
from uamtool.geometry import Array
from uamtool.io.logs import open_log
from uamtool.io.logs.messages import CameraInfo
from uamtool.vision.calibration.intrinsics import view_reprojection
from uamtool.vision.calibration.patterns import CalibrationPattern, PatternView
from uamtool.vision.camera import PinholeCamera
from uamtool.vision.estimator import ObjectPoseEstimator
from uamtool.vision.markers import to_gray
from uamtool.vision.object_model import ObjectModel

__all__ = ["LogViews", "collect_pattern_views", "collect_views"]


@dataclass
class LogViews:
    """Synchronised views of a calibration target from one log.

    Attributes:
        T_world_body, T_cam_target: one per used frame.
        T_world_target: one per used frame when mocap tracks the target, else None.
        t: frame times (s).
        camera: the intrinsics used (the log's CameraInfo or the override).
        frames_total: camera frames read; ``skipped``: reason -> count of frames not used.
    """

    path: str
    T_world_body: list[Array] = field(default_factory=list)
    T_cam_target: list[Array] = field(default_factory=list)
    T_world_target: list[Array] | None = None
    t: list[float] = field(default_factory=list)
    reproj_px: list[float] = field(default_factory=list)
    camera: PinholeCamera | None = None
    frames_total: int = 0
    skipped: Counter[str] = field(default_factory=Counter)

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path, "frames_total": self.frames_total, "frames_used": len(self.T_cam_target),
                "skipped": dict(self.skipped), "tracked_target": self.T_world_target is not None,
                "reproj_px_median": float(np.median(self.reproj_px)) if self.reproj_px else None}


def _camera_info(camera: PinholeCamera) -> CameraInfo:
    return CameraInfo(camera.K, camera.distortion, camera.width, camera.height,
                      distortion_model=camera.distortion_model)


def _pattern_pose(camera: PinholeCamera, view: PatternView) -> tuple[Array, float]:
    """The board pose of one view with fixed intrinsics (any distortion model) and its RMS error (px)."""
    err, T = view_reprojection(camera, view)
    return (T if np.isfinite(err) else np.full((4, 4), np.nan)), err


def collect_views(path: str | Path, topic_map: Any = None, *, target: CalibrationPattern | ObjectModel,
                  camera: PinholeCamera | None = None, target_stream: str = "target", every: int = 1,
                  t_max_diff: float | None = None, time_source: str | None = None,
                  max_reproj_px: float = 2.0) -> LogViews:
    """Detect the target in the log's camera frames and pair each with the mocap poses.

    Args:
        path: the log.
        topic_map: a :class:`~uamtool.io.logs.TopicMap`, a TOML path, or None to propose one.
            It must name ``[base_pose]`` (mocap body pose); ``[groundtruth] target`` when mocap
            tracks the target.
        target: a calibration pattern or a marker layout.
        camera: intrinsics to use instead of the log's CameraInfo.
        every: use every n-th camera frame.
        max_reproj_px: drop views whose target pose reprojects worse than this.

    Raises:
        LogError: the log cannot be read, or its topic map has no base pose stream.
    """

    options: dict[str, Any] = {}
    if camera is not None:
        options["camera_info"] = _camera_info(camera)
    if t_max_diff is not None:
        options["t_max_diff"] = t_max_diff
    if time_source is not None:
        options["time_source"] = time_source
    out = LogViews(str(path))
    with open_log(path, topic_map, **options) as src:
        if src.topic_map.base_pose is None:
            raise LogError(f"{path}: the topic map names no [base_pose] (the mocap body pose); "
                           "extrinsics need T_world_body per frame")
        tracked = target_stream in src.topic_map.groundtruth
        if tracked:
            out.T_world_target = []
        estimator: ObjectPoseEstimator | None = None
        for k, frame in enumerate(src.frames()):
            out.frames_total += 1
            if every > 1 and k % every:
                out.skipped["every"] += 1
                continue
            if frame.T_world_body is None:
                out.skipped["no base pose"] += 1
                continue
            if tracked and target_stream not in frame.groundtruth:
                out.skipped["no target pose"] += 1
                continue
            c = frame.camera
            cam = camera or PinholeCamera(c.K, c.D[:5] if c.distortion_model == "plumb_bob" and len(c.D) > 5 else c.D,
                                          c.width, c.height, distortion_model=c.distortion_model or "plumb_bob")
            out.camera = cam
            gray = to_gray(frame.image)
            if isinstance(target, CalibrationPattern):
                view = target.detect(gray)
                if view is None:
                    out.skipped["pattern not found"] += 1
                    continue
                T, err = _pattern_pose(cam, view)
            else:
                if estimator is None or not (np.array_equal(estimator.camera.K, cam.K)
                                             and np.array_equal(estimator.camera.distortion, cam.distortion)):
                    estimator = ObjectPoseEstimator(cam, target)
                _, pose = estimator.estimate(gray)
                if not pose.ok:
                    out.skipped[f"marker pose: {pose.reason}"] += 1
                    continue
                T, err = pose.T_cam_obj, pose.rms_px
            if not err <= max_reproj_px:
                out.skipped[f"reprojection > {max_reproj_px:g} px"] += 1
                continue
            out.T_world_body.append(frame.T_world_body)
            out.T_cam_target.append(T)
            out.t.append(frame.t)
            out.reproj_px.append(err)
            if out.T_world_target is not None:
                out.T_world_target.append(frame.groundtruth[target_stream])
        for why, n in src.summary.dropped.items():
            out.skipped[f"replay: {why}"] += n
    return out


def collect_pattern_views(path: str | Path, topic_map: Any, pattern: CalibrationPattern, *, every: int = 1
                          ) -> tuple[list[PatternView | None], list[str], tuple[int, int]]:
    """Pattern detections in a log's image topic, for intrinsics: (views, names, (width, height)).

    Intrinsics are what is being calibrated, so a placeholder calibration is passed to the reader
    when the log has no CameraInfo.

    Raises:
        CalibrationError: the log has no camera frames.
    """

    views: list[PatternView | None] = []
    names: list[str] = []
    size: tuple[int, int] | None = None
    placeholder = PinholeCamera(np.eye(3), np.zeros(5), 0, 0)
    with open_log(path, topic_map, camera_info=_camera_info(placeholder)) as src:
        for k, frame in enumerate(src.frames()):
            if every > 1 and k % every:
                continue
            gray = to_gray(frame.image)
            size = size or (gray.shape[1], gray.shape[0])
            views.append(pattern.detect(gray))
            names.append(f"{Path(path).name}@{frame.t:.3f}s")
    if size is None:
        raise CalibrationError(f"{path}: no camera frames in the log")
    return views, names, size
