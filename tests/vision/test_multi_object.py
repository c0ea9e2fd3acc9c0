"""Several objects in one frame (Section VII: the plugging base and the bar held in the gripper).

Each object is estimated from its own marker ids only. The oracles: the true poses the corners
were projected or rendered from, and the single-object estimator run on that object alone.
"""

from __future__ import annotations

import pickle

import cv2
import numpy as np
import pytest

from uamtool.errors import InputError
from uamtool.geometry import invert, make_transform, rpy_to_matrix
from uamtool.model.description import load_description
from uamtool.pipeline import build_estimator, measure
from uamtool.vision import MarkerDetections, MultiObjectEstimator, ObjectModel, ObjectPoseEstimator, PinholeCamera
from uamtool.vision.synthetic import project_marker_corners, render_markers

from .helpers import pose_error

DESC = load_description("arcas-octorotor")
CAMERA = PinholeCamera.from_description(DESC.camera)
BASE = ObjectModel.from_description(DESC.objects["base"])
BAR = ObjectModel.from_description(DESC.objects["target"])
# the plug geometry as the camera sees it near the end of a plug run (a little further
# than there, where one base marker touches the image border): the base 0.9 m away, the bar
# held 8 cm above its slot (the grasp is 4.5 cm above the base frame)
T_CAM_BASE = make_transform(rpy_to_matrix(np.radians([172.0, -39.0, 96.0])), [-0.02, -0.04, 0.90])
T_BASE_BAR = make_transform(rpy_to_matrix([0.0, 0.0, np.radians(3.0)]), [0.01, -0.01, 0.125])
T_CAM_BAR = T_CAM_BASE @ T_BASE_BAR


def _merged(*parts: MarkerDetections, order: list[int] | None = None) -> MarkerDetections:
    ids = np.concatenate([p.ids for p in parts])
    corners = np.concatenate([p.corners for p in parts])
    k = np.arange(len(ids)) if order is None else np.asarray(order)
    return MarkerDetections(ids[k], corners[k])


def test_the_plug_objects_have_disjoint_ids_and_both_are_in_view() -> None:
    assert not set(BASE.ids) & set(BAR.ids)
    assert BASE.dictionary == BAR.dictionary  # the case the split by id must handle
    assert len(project_marker_corners(CAMERA, BASE, T_CAM_BASE)) == 2
    assert len(project_marker_corners(CAMERA, BAR, T_CAM_BAR)) == 2


def test_overlapping_ids_or_names_are_refused_naming_both_objects() -> None:
    clash = ObjectModel.from_markers([(BASE.ids[0], 0.05, np.eye(4))], name="clash", dictionary="DICT_5X5_50")
    with pytest.raises(InputError, match=rf"marker id {BASE.ids[0]} belongs to both 'base' and 'clash'"):
        MultiObjectEstimator(CAMERA, [BASE, clash])  # even across dictionaries: one detections object is split by id
    with pytest.raises(InputError, match="distinct names"):
        MultiObjectEstimator(CAMERA, [BASE, BASE])
    with pytest.raises(InputError, match="at least one object"):
        MultiObjectEstimator(CAMERA, [])


def test_one_detections_object_of_both_is_split_by_id() -> None:
    """Noise-free corners of both objects, interleaved: each pose is its own object's, and the same
    as the single-object estimator gives on that object's markers alone."""
    base_d = project_marker_corners(CAMERA, BASE, T_CAM_BASE)
    bar_d = project_marker_corners(CAMERA, BAR, T_CAM_BAR)
    both = _merged(base_d, bar_d, order=[2, 0, 3, 1])
    est = MultiObjectEstimator(CAMERA, [BASE, BAR])
    poses = est.estimate_all_from_detections(both)
    assert list(poses) == ["base", "target"]
    for name, T_true, own, model in (("base", T_CAM_BASE, base_d, BASE), ("target", T_CAM_BAR, bar_d, BAR)):
        p = poses[name]
        assert p.ok and set(p.markers_used) == set(model.ids)
        dp, da = pose_error(T_true, p.T_cam_obj)
        assert dp < 1e-7 and da < 1e-5
        alone = ObjectPoseEstimator(CAMERA, model).estimate_from_detections(own)
        np.testing.assert_allclose(p.T_cam_obj, alone.T_cam_obj, atol=1e-9)
    assert est.estimate_from_detections(both).T_cam_obj is not None  # the primary object's
    np.testing.assert_allclose(est.estimate_from_detections(both).T_cam_obj, poses["base"].T_cam_obj, atol=1e-12)


def test_the_bar_moved_away_does_not_move_the_base() -> None:
    """The bar's markers at a pose no base pose explains: the base's estimate does not change."""
    est = MultiObjectEstimator(CAMERA, [BASE, BAR])
    base_d = project_marker_corners(CAMERA, BASE, T_CAM_BASE, noise_px=0.3, rng=np.random.default_rng(1))
    far = T_CAM_BASE @ make_transform(rpy_to_matrix([0.3, -0.2, 0.5]), [0.05, -0.12, 0.2])
    for T_bar in (T_CAM_BAR, far):
        poses = est.estimate_all_from_detections(_merged(base_d, project_marker_corners(CAMERA, BAR, T_bar)))
        np.testing.assert_array_equal(poses["base"].T_cam_obj,
                                      ObjectPoseEstimator(CAMERA, BASE).estimate_from_detections(base_d).T_cam_obj)
        assert pose_error(T_bar, poses["target"].T_cam_obj)[0] < 1e-7


def _render_both(T_base: np.ndarray, T_bar: np.ndarray) -> np.ndarray:
    """One image of the base's markers and, drawn over them, the bar's."""
    background = render_markers(CAMERA, BASE, T_base, background=110)
    return render_markers(CAMERA, BAR, T_bar, background=background)


def test_same_dictionary_rendered_with_the_bar_partly_occluded() -> None:
    """One rendered image, both objects in DICT_4X4_50; a dark occluder (the arm) over half of the
    bar's second marker. The base keeps both its markers and its pose; the bar is estimated from
    what is left of its own markers, and no marker of one is used by the other."""
    gray = _render_both(T_CAM_BASE, T_CAM_BAR)
    hidden = project_marker_corners(CAMERA, BAR, T_CAM_BAR)
    c = hidden.corners[list(hidden.ids).index(BAR.ids[1])]
    mid = c.mean(axis=0)
    occluder = np.array([mid + (c[0] - mid) * 1.6, mid + (c[1] - mid) * 1.6, mid, mid + (c[3] - mid) * 1.6])
    cv2.fillConvexPoly(gray, np.round(occluder).astype(np.int32), 40)  # half the marker and its border
    est = MultiObjectEstimator(CAMERA, [BASE, BAR])
    detections, poses = est.estimate_all(gray)
    assert BAR.ids[1] not in detections.ids.tolist()  # the occluded marker is gone...
    assert set(BASE.ids) | {BAR.ids[0]} <= set(detections.ids.tolist())  # ...the others are found
    base, bar = poses["base"], poses["target"]
    assert base.ok and set(base.markers_used) == set(BASE.ids)
    dp, da = pose_error(T_CAM_BASE, base.T_cam_obj)
    assert dp < 0.005 and da < 0.5, (dp, da)
    assert set(bar.markers_used) <= {BAR.ids[0]} and bar.n_markers == 1
    assert np.isfinite(bar.T_cam_obj).all()
    # the single marker left gives the bar's pose (the guess, when the planar ambiguity is refused)
    dp, da = pose_error(T_CAM_BAR, bar.T_cam_obj)
    assert dp < 0.01 and da < 3.0, (dp, da, bar.reason)
    # the single-object estimators agree with the split
    alone = ObjectPoseEstimator(CAMERA, BASE).estimate(gray)[1]
    np.testing.assert_allclose(base.T_cam_obj, alone.T_cam_obj, atol=1e-12)


def test_objects_of_two_dictionaries_each_see_their_own_pass() -> None:
    """A bar in another dictionary: two detection passes; each object reads its own dictionary's
    markers, and the merged detections hold both."""
    bar5 = ObjectModel(BAR.name, "DICT_5X5_50", dict(BAR.markers))
    gray = render_markers(CAMERA, bar5, T_CAM_BAR, background=render_markers(CAMERA, BASE, T_CAM_BASE, background=110))
    est = MultiObjectEstimator(CAMERA, [BASE, bar5])
    assert len(est.detectors) == 2
    detections, poses = est.estimate_all(gray)
    assert sorted(detections.ids.tolist()) == sorted(BASE.ids + bar5.ids)
    for name, T_true in (("base", T_CAM_BASE), ("target", T_CAM_BAR)):
        assert poses[name].ok
        dp, da = pose_error(T_true, poses[name].T_cam_obj)
        assert dp < 0.005 and da < 0.5, (name, dp, da)


def test_build_estimator_with_a_carried_object_fills_the_measurement_which_pickles() -> None:
    both = _merged(project_marker_corners(CAMERA, BASE, T_CAM_BASE), project_marker_corners(CAMERA, BAR, T_CAM_BAR))
    single = measure(build_estimator(BASE, CAMERA), detections=both)
    assert single.carried_pose is None and set(single.pose.markers_used) == set(BASE.ids)
    m = measure(build_estimator(BASE, CAMERA, carried=BAR), detections=both)
    np.testing.assert_allclose(m.pose.T_cam_obj, single.pose.T_cam_obj, atol=1e-12)  # the observed object's
    assert m.detections is both
    assert pose_error(T_CAM_BAR, m.carried_pose.T_cam_obj)[0] < 1e-7
    back = pickle.loads(pickle.dumps(m))
    np.testing.assert_array_equal(back.carried_pose.T_cam_obj, m.carried_pose.T_cam_obj)
    image = measure(build_estimator(BASE, CAMERA, carried=BAR), image=_render_both(T_CAM_BASE, T_CAM_BAR))
    assert image.pose.ok and image.carried_pose.ok
    assert pose_error(T_CAM_BAR, image.carried_pose.T_cam_obj)[0] < 0.005
    assert measure(build_estimator(BASE, CAMERA, carried=BAR)).carried_pose is None
