"""The per-frame object pose estimator that the simulator and log replay call.

Usage (one estimator per camera and object; it holds the OpenCV detector, so create it once)::

    from uamtool.vision import ObjectPoseEstimator, PinholeCamera, ObjectModel
    est = ObjectPoseEstimator(PinholeCamera.from_description(vehicle.camera),
                              ObjectModel.from_description(vehicle.objects["target"]))
    detections, pose = est.estimate(image)           # image: HxW uint8 gray or HxWx3 BGR
    if pose.ok:
        T_cam_obj = pose.T_cam_obj                   # 4x4, object in the camera optical frame
        T_body_obj = pose.T_body_obj(T_body_cam)

    # "ideal vision" (simulator): skip detection, give pixel corners directly
    from uamtool.vision.synthetic import project_marker_corners
    dets = project_marker_corners(camera, model, T_cam_obj_true, noise_px=0.3, rng=rng)
    pose = est.estimate_from_corners(dets.ids, dets.corners)   # or est.estimate_from_detections(dets)
    pose = est.estimate_single_marker(dets)                    # one marker only, eqs. (2)-(3)

``estimate`` returns ``(MarkerDetections, PoseEstimate)``; see :class:`~uamtool.vision.pose.PoseEstimate`
for the fields (``ok``, ``reason``, ``T_cam_obj``, ``n_markers``, ``markers_used``, ``n_inliers``,
``n_points``, ``rms_px``, ``method``, ``t_detect_s``, ``t_pose_s``). It never raises on a bad frame:
a frame without a usable pose gives ``ok=False`` with a ``reason`` (``no_markers``,
``too_few_inliers``, ``ambiguous``, ``inconsistent_markers``, ``high_reprojection_error``,
``behind_camera``); ``T_cam_obj`` is then the best guess, or all NaN when there was none. Holding
the last good pose across such frames is the caller's choice (the pipeline does it). Corners are
pixels as the camera delivers them (distorted); they are undistorted inside. Not thread-safe
(one estimator per thread).
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

from numpy.typing import ArrayLike, NDArray

from uamtool.errors import InputError
from uamtool.vision.camera import PinholeCamera
from uamtool.vision.markers import MarkerDetections, MarkerDetector, to_gray
from uamtool.vision.object_model import ObjectModel
from uamtool.vision.pose import PoseConfig, PoseEstimate, estimate_object_pose, estimate_object_pose_single_marker

__all__ = ["ObjectPoseEstimator"]


class ObjectPoseEstimator:
    """Detect the object's markers in a frame and estimate ``T_cam_obj`` (Section III, eqs. 2-4).

    Args:
        camera: intrinsics and distortion of the camera that took the frames.
        model: the object's markers, or a ``uamtool.model.description.ObjectDescription``.
        detector: a :class:`MarkerDetector`; by default one for ``model.dictionary`` with
            sub-pixel corner refinement.
        config: thresholds (:class:`PoseConfig`).
    """

    def __init__(self, camera: PinholeCamera, model: ObjectModel | Any, detector: MarkerDetector | None = None,
                 config: PoseConfig = PoseConfig()) -> None:
        self.camera = camera
        self.model = model if isinstance(model, ObjectModel) else ObjectModel.from_description(model)
        self.detector = detector if detector is not None else MarkerDetector(self.model.dictionary)
        self.config = config
        n_codes = int(self.detector.dictionary.bytesList.shape[0])
        too_big = [i for i in self.model.ids if i >= n_codes]
        if too_big:
            raise InputError(f"object {self.model.name!r}: marker id(s) {too_big} do not exist in its dictionary "
                             f"{self.model.dictionary} ({n_codes} markers)")

    def estimate(self, image: NDArray[Any]) -> tuple[MarkerDetections, PoseEstimate]:
        """Detect markers in ``image`` (gray or BGR) and estimate the object pose.

        Returns:
            ``(detections, pose)``: all detected markers (also those not in the model) and the pose.
        """
        t0 = time.perf_counter()
        gray = to_gray(image)
        detections = self.detector.detect(gray)
        t_detect = time.perf_counter() - t0
        pose = estimate_object_pose(self.model, self.camera, detections, self.config, gray)
        return detections, replace(pose, t_detect_s=t_detect)

    def estimate_from_corners(self, ids: ArrayLike, corners_px: ArrayLike) -> PoseEstimate:
        """Pose from already-detected corners, skipping detection (the simulator's ideal-vision mode).

        Args:
            ids: ``(N,)`` marker ids.
            corners_px: ``(N, 4, 2)`` pixel corners TL, TR, BR, BL, distorted as the real camera
                would see them (e.g. :func:`uamtool.vision.synthetic.project_marker_corners`).
        """
        return estimate_object_pose(self.model, self.camera, MarkerDetections.from_arrays(ids, corners_px),
                                    self.config)

    def estimate_from_detections(self, detections: MarkerDetections) -> PoseEstimate:
        """Pose from a :class:`MarkerDetections` (e.g. from another detector)."""
        return estimate_object_pose(self.model, self.camera, detections, self.config)

    def estimate_single_marker(self, detections: MarkerDetections, marker_id: int | None = None) -> PoseEstimate:
        """Pose from one marker only (eqs. 2-3): ``marker_id`` or the largest one detected."""
        return estimate_object_pose_single_marker(self.model, self.camera, detections, self.config, marker_id)
