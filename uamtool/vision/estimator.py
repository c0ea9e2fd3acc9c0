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

Several objects in one frame (the plugging base and the bar held in the gripper, Section VII)::

    from uamtool.vision import MultiObjectEstimator
    est = MultiObjectEstimator(camera, [base_model, bar_model])   # marker ids must not overlap
    detections, poses = est.estimate_all(image)                   # detects once per dictionary
    poses["base"].T_cam_obj, poses["target"].T_cam_obj
    poses = est.estimate_all_from_detections(dets)                # one MarkerDetections of both

Each object is estimated from its own marker ids only, so one object's markers are never taken
for another's; objects sharing a dictionary share one detection pass.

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
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uamtool.errors import InputError
from uamtool.vision.camera import PinholeCamera
from uamtool.vision.markers import MarkerDetections, MarkerDetector, to_gray
from uamtool.vision.object_model import ObjectModel
from uamtool.vision.pose import PoseConfig, PoseEstimate, estimate_object_pose, estimate_object_pose_single_marker

__all__ = ["MultiObjectEstimator", "ObjectPoseEstimator"]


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


class MultiObjectEstimator:
    """The poses of several objects from one frame, each from its own marker ids.

    The first object is the *primary* one: :meth:`estimate` and :meth:`estimate_from_detections`
    give its pose, so this estimator stands in wherever an :class:`ObjectPoseEstimator` is
    expected (the pipeline's observed object); :meth:`estimate_all` gives every object's.

    The markers are detected once per dictionary (objects of one dictionary share the pass).
    Every detection whose id belongs to an object goes to that object and to no other: the id
    sets of the objects must be disjoint (refused otherwise), whatever their dictionaries, so that
    one :class:`MarkerDetections` holding the markers of all of them (the simulator's ideal
    vision) is split unambiguously. From an image, an object only sees the detections of its own
    dictionary.

    Args:
        camera: the camera that took the frames.
        models: the objects (:class:`ObjectModel` or ``ObjectDescription``), primary first; names
            must be distinct.
        config: the pose thresholds, shared by every object.

    Raises:
        InputError: no object, a repeated name, an id in two objects, or an id outside its
            object's dictionary.
    """

    def __init__(self, camera: PinholeCamera, models: Sequence[ObjectModel | Any],
                 config: PoseConfig = PoseConfig()) -> None:
        objs = [m if isinstance(m, ObjectModel) else ObjectModel.from_description(m) for m in models]
        if not objs:
            raise InputError("a multi-object estimator needs at least one object")
        names = [o.name for o in objs]
        if len(set(names)) != len(names):
            raise InputError(f"objects of one estimator must have distinct names, got {names}")
        owner: dict[int, str] = {}
        for o in objs:
            for i in o.ids:
                if i in owner:
                    raise InputError(f"marker id {i} belongs to both {owner[i]!r} and {o.name!r}: the objects "
                                     "of one estimator must use disjoint marker ids (one object's markers would be "
                                     "taken for the other's)")
                owner[i] = o.name
        self.camera = camera
        self.config = config
        self.owner = owner
        self.detectors: dict[str, MarkerDetector] = {}
        self.estimators: dict[str, ObjectPoseEstimator] = {}
        for o in objs:
            det = self.detectors.get(o.dictionary)
            if det is None:
                det = self.detectors[o.dictionary] = MarkerDetector(o.dictionary)
            self.estimators[o.name] = ObjectPoseEstimator(camera, o, detector=det, config=config)
        self.primary = names[0]

    @property
    def model(self) -> ObjectModel:
        """The primary object's markers."""
        return self.estimators[self.primary].model

    @property
    def names(self) -> list[str]:
        """The objects' names, primary first."""
        return list(self.estimators)

    @property
    def models(self) -> dict[str, ObjectModel]:
        """Every object's markers by name, primary first."""
        return {name: e.model for name, e in self.estimators.items()}

    def estimate_all(self, image: NDArray[Any]) -> tuple[MarkerDetections, dict[str, PoseEstimate]]:
        """Detect the markers of ``image`` (once per dictionary) and estimate every object's pose.

        Returns:
            ``(detections, poses)``: every marker detected (all dictionaries, in the order of the
            objects' first appearance) and one :class:`PoseEstimate` per object name; each object's
            ``t_detect_s`` is the time of its dictionary's detection.
        """
        gray = to_gray(image)
        found: dict[str, tuple[MarkerDetections, float]] = {}
        for dictionary, detector in self.detectors.items():
            t0 = time.perf_counter()
            found[dictionary] = (detector.detect(gray), time.perf_counter() - t0)
        poses: dict[str, PoseEstimate] = {}
        for name, est in self.estimators.items():
            dets, t_detect = found[est.model.dictionary]
            pose = estimate_object_pose(est.model, self.camera, dets, self.config, gray)
            poses[name] = replace(pose, t_detect_s=t_detect)
        parts = [d for d, _ in found.values()]
        if len(parts) == 1:
            return parts[0], poses
        merged = MarkerDetections(np.concatenate([d.ids for d in parts]), np.concatenate([d.corners for d in parts]),
                                  sum(d.n_rejected for d in parts))
        return merged, poses

    def estimate_all_from_detections(self, detections: MarkerDetections) -> dict[str, PoseEstimate]:
        """Every object's pose from already-detected markers (of all the objects at once).

        Each object reads only the detections with its own ids (the pose estimator ignores the
        others), so the split is by id.
        """
        return {name: est.estimate_from_detections(detections) for name, est in self.estimators.items()}

    def estimate(self, image: NDArray[Any]) -> tuple[MarkerDetections, PoseEstimate]:
        """Like :meth:`ObjectPoseEstimator.estimate`: every detection and the primary object's pose."""
        detections, poses = self.estimate_all(image)
        return detections, poses[self.primary]

    def estimate_from_detections(self, detections: MarkerDetections) -> PoseEstimate:
        """The primary object's pose from already-detected markers."""
        return self.estimators[self.primary].estimate_from_detections(detections)
