"""Object pose from markers: eqs. (2)-(4) (docs/math.md S.5) on exact, noisy, rendered and corrupted data."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool.geometry import invert, make_transform, rpy_to_matrix
from uamtool.vision import ObjectModel, ObjectPoseEstimator, PoseConfig, object_pose_from_marker
from uamtool.vision.markers import MarkerDetections
from uamtool.vision.synthetic import project_marker_corners, render_markers

from .helpers import BAR, CAMERA, PLATE, facing_pose, pose_error

angles = st.floats(-np.pi, np.pi, allow_nan=False)
coords = st.floats(-0.5, 0.5, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(st.tuples(angles, angles, angles), st.tuples(coords, coords, coords),
       st.tuples(angles, angles, angles), st.tuples(coords, coords, coords))
def test_marker_to_object_composition_is_the_corrected_eq2_eq3(rpy_cm, t_cm, rpy_om, t_om):
    """R_t = R_j R_j^t^T (3) and o_t = o_j - R_t o_j^t (2, corrected) equal T_cam_marker T_obj_marker^-1."""
    T_cm = make_transform(rpy_to_matrix(rpy_cm), t_cm)
    T_om = make_transform(rpy_to_matrix(rpy_om), t_om)
    T = object_pose_from_marker(T_cm, T_om)
    np.testing.assert_allclose(T, T_cm @ invert(T_om), atol=1e-12)
    # and mapping the marker back from the object pose gives the measured marker pose
    np.testing.assert_allclose(T @ T_om, T_cm, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.5, 2.0))
def test_exact_corners_give_the_exact_pose(seed, distance):
    """Noise-free projected corners of the bar's two markers give T_cam_obj to 1e-6 m / 1e-5 rad."""
    rng = np.random.default_rng(seed)
    T = facing_pose(rng, distance, tilt_deg=40, offset=0.05)
    dets = project_marker_corners(CAMERA, BAR, T)
    if len(dets) == 0:
        return
    pose = ObjectPoseEstimator(CAMERA, BAR).estimate_from_corners(dets.ids, dets.corners)
    assert pose.n_markers == len(dets)
    dt, dr = pose_error(T, pose.T_cam_obj)
    assert dt < 1e-6 and np.radians(dr) < 1e-5, (dt, dr)
    assert pose.rms_px < 1e-3


def test_noisy_bar_reproduces_the_reference_verification_of_math_s5():
    """docs/math.md S.5: 2 markers of 8 cm, 0.4 m apart, ~0.4 px noise at f = 800, camera 0.6-1.5 m.

    Reference (coplanar): median 1.1 mm / 0.53 deg, 95th percentile 4.7 mm / 1.7 deg, 2 % beyond
    2 cm or 2 deg. The roll about the line through both markers is the weakly observed direction.
    """
    from uamtool.vision import PinholeCamera

    cam = PinholeCamera(np.array([[800.0, 0, 639.5], [0, 800.0, 479.5], [0, 0, 1]]), np.zeros(5), 1280, 960)
    rng = np.random.default_rng(11)
    est = ObjectPoseEstimator(cam, BAR)
    errs, failed = [], 0
    for _ in range(200):
        T = facing_pose(rng, rng.uniform(0.6, 1.5), offset=0.05)
        dets = project_marker_corners(cam, BAR, T, noise_px=0.4, rng=rng)
        if len(dets) < 2:
            continue
        pose = est.estimate_from_corners(dets.ids, dets.corners)
        assert pose.markers_used == (1, 2) and pose.n_inliers == 16
        dt, dr = pose_error(T, pose.T_cam_obj)
        failed += (dt > 0.02 or dr > 2.0) or not pose.ok
        errs.append((dt, dr))
    errs = np.array(errs)
    med, p95 = np.median(errs, axis=0), np.percentile(errs, 95, axis=0)
    assert len(errs) > 150
    assert med[0] < 0.002 and med[1] < 0.8, med
    assert p95[0] < 0.007 and p95[1] < 2.5, p95
    assert failed / len(errs) < 0.06, failed


@pytest.mark.parametrize("model, tilt", [(PLATE, 30.0), (BAR, 30.0)], ids=["plate", "bar"])
def test_rendered_markers_give_the_pose_within_1cm_1deg_at_1m(model, tilt):
    """Marker images warped to known poses at 1 m, detected with ArucoDetector: within 1 cm / 1 deg.

    The bar's two markers lie on one line, so its roll about that line is seen only through each
    8 cm marker's perspective: it is the weak direction, and the reason for the edge re-measurement.
    """
    rng = np.random.default_rng(5)
    est = ObjectPoseEstimator(CAMERA, model)
    errs = []
    for _ in range(12):
        T = facing_pose(rng, 1.0, tilt)
        dets, pose = est.estimate(render_markers(CAMERA, model, T, noise_sigma=2.0, rng=rng))
        assert pose.ok, pose.reason
        assert sorted(pose.markers_used) == model.ids
        errs.append(pose_error(T, pose.T_cam_obj))
    errs = np.array(errs)
    assert errs[:, 0].max() < 0.01 and errs[:, 1].max() < 1.0, errs
    assert np.median(errs[:, 0]) < 0.002 and np.median(errs[:, 1]) < 0.25, errs


def test_one_corrupted_marker_is_rejected_by_ransac():
    """Bar with marker 2's corners displaced 6-20 px each: the pose comes from marker 1 alone."""
    rng = np.random.default_rng(2)
    est = ObjectPoseEstimator(CAMERA, BAR)
    n_ok = 0
    for _ in range(20):
        T = facing_pose(rng, 0.8, 20, 0.03)
        dets = project_marker_corners(CAMERA, BAR, T, noise_px=0.2, rng=rng)
        assert len(dets) == 2
        corners = dets.corners.copy()
        k = list(dets.ids).index(2)
        corners[k] += rng.uniform(6, 20, (4, 2)) * rng.choice([-1, 1], (4, 2))
        pose = est.estimate_from_corners(dets.ids, corners)
        assert pose.markers_used == (1,), pose
        assert pose.n_inliers == 8
        dt, dr = pose_error(T, pose.T_cam_obj)
        assert pose.ok or pose.reason == "ambiguous"
        if pose.ok:
            n_ok += 1
            assert dt < 0.01 and dr < 3.0
    assert n_ok >= 10


def test_a_consistently_wrong_marker_is_outvoted_by_two_good_ones():
    """Three markers, one shifted as a whole by 25 px (a misplaced marker): RANSAC keeps the other two."""
    model = ObjectModel.from_markers([(0, 0.08, make_transform(np.eye(3), [-0.15, 0, 0])),
                                      (1, 0.08, make_transform(np.eye(3), [0.15, 0, 0])),
                                      (2, 0.08, make_transform(np.eye(3), [0, 0.15, 0]))])
    rng = np.random.default_rng(4)
    est = ObjectPoseEstimator(CAMERA, model)
    T = facing_pose(rng, 1.0, 20, 0.02)
    dets = project_marker_corners(CAMERA, model, T, noise_px=0.2, rng=rng)
    corners = dets.corners.copy()
    corners[list(dets.ids).index(2)] += [25.0, -10.0]
    pose = est.estimate_from_corners(dets.ids, corners)
    assert pose.ok and pose.markers_used == (0, 1)
    dt, dr = pose_error(T, pose.T_cam_obj)
    assert dt < 0.01 and dr < 1.0


def test_two_disagreeing_markers_are_reported_inconsistent():
    """Two markers, one consistently shifted: nothing can tell which is right, so ok=False."""
    rng = np.random.default_rng(8)
    T = facing_pose(rng, 0.8, 20, 0.02)
    dets = project_marker_corners(CAMERA, BAR, T)
    corners = dets.corners.copy()
    corners[list(dets.ids).index(2)] += [30.0, 0.0]
    pose = ObjectPoseEstimator(CAMERA, BAR).estimate_from_corners(dets.ids, corners)
    assert not pose.ok and pose.reason == "inconsistent_markers"


def test_no_known_marker_gives_no_markers_and_a_nan_pose():
    est = ObjectPoseEstimator(CAMERA, BAR)
    pose = est.estimate_from_detections(MarkerDetections.empty())
    assert not pose.ok and pose.reason == "no_markers" and np.all(np.isnan(pose.T_cam_obj))
    other = MarkerDetections.from_arrays([17], np.array([[[10, 10], [20, 10], [20, 20], [10, 20]]], float))
    assert est.estimate_from_detections(other).reason == "no_markers"
    _, pose = est.estimate(np.full((480, 640), 128, np.uint8))
    assert pose.reason == "no_markers" and pose.t_detect_s > 0


def test_small_frontal_single_marker_is_flagged_ambiguous():
    """A 4 cm marker seen frontally at 2.5 m with 0.3 px noise: both IPPE solutions fit (planar ambiguity)."""
    model = ObjectModel.single_marker(3, 0.04)
    est = ObjectPoseEstimator(CAMERA, model)
    rng = np.random.default_rng(0)
    flagged = 0
    for _ in range(20):
        T = make_transform(rpy_to_matrix([np.pi + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0]), [0, 0, 2.5])
        dets = project_marker_corners(CAMERA, model, T, noise_px=0.3, rng=rng)
        flagged += est.estimate_from_corners(dets.ids, dets.corners).reason == "ambiguous"
    assert flagged >= 10
    # a close, tilted marker is not ambiguous
    T = make_transform(rpy_to_matrix([np.pi + 0.6, 0.2, 0.3]), [0, 0, 0.4])
    dets = project_marker_corners(CAMERA, model, T, noise_px=0.2, rng=rng)
    pose = est.estimate_from_corners(dets.ids, dets.corners)
    assert pose.ok, pose.reason


def test_distorted_camera_pose_is_exact_from_exact_corners():
    """With plumb_bob distortion, corners are undistorted before PnP (eq. 1): exact pose again."""
    from uamtool.vision import PinholeCamera

    cam = PinholeCamera(CAMERA.K, [-0.28, 0.08, 0.001, -0.0005, 0.01], 640, 480)
    T = make_transform(rpy_to_matrix([np.pi + 0.3, -0.2, 1.0]), [0.15, -0.1, 0.9])
    dets = project_marker_corners(cam, BAR, T)
    pose = ObjectPoseEstimator(cam, BAR).estimate_from_corners(dets.ids, dets.corners)
    dt, dr = pose_error(T, pose.T_cam_obj)
    assert pose.ok and dt < 1e-6 and dr < 1e-4


def test_corners_only_mode_uses_four_points_per_marker():
    T = make_transform(rpy_to_matrix([np.pi + 0.3, -0.2, 1.0]), [0.05, -0.1, 0.9])
    dets = project_marker_corners(CAMERA, BAR, T)
    pose = ObjectPoseEstimator(CAMERA, BAR, config=PoseConfig(use_midpoints=False, min_inliers=4)) \
        .estimate_from_corners(dets.ids, dets.corners)
    assert pose.ok and pose.n_points == 8 and pose.n_inliers == 8


def test_single_marker_path_eq2_eq3_gives_the_object_pose_from_either_marker():
    """Eqs. (2)-(3) corrected: each of the bar's markers alone gives T_cam_obj (exact corners)."""
    T = make_transform(rpy_to_matrix([np.pi + 0.5, 0.3, 0.7]), [0.05, -0.02, 0.7])
    dets = project_marker_corners(CAMERA, BAR, T)
    est = ObjectPoseEstimator(CAMERA, BAR)
    for mid in (1, 2):
        pose = est.estimate_single_marker(dets, mid)
        assert pose.ok and pose.markers_used == (mid,)
        dt, dr = pose_error(T, pose.T_cam_obj)
        assert dt < 1e-6 and dr < 1e-4
    assert est.estimate_single_marker(dets).n_markers == 2
    assert est.estimate_single_marker(MarkerDetections.empty()).reason == "no_markers"


def test_gray_and_bgr_images_give_the_same_pose():
    rng = np.random.default_rng(3)
    T = facing_pose(rng, 0.9)
    gray = render_markers(CAMERA, BAR, T)
    est = ObjectPoseEstimator(CAMERA, BAR)
    d1, p1 = est.estimate(gray)
    d2, p2 = est.estimate(np.dstack([gray] * 3))
    assert p1.ok and p2.ok
    np.testing.assert_allclose(p1.T_cam_obj, p2.T_cam_obj, atol=1e-12)
    np.testing.assert_array_equal(d1.ids, d2.ids)


def test_rendered_corners_sit_where_the_camera_model_projects_them():
    """The renderer and the detector agree with eq. (1) + K to a fraction of a pixel (pixel-centre convention)."""
    rng = np.random.default_rng(1)
    est = ObjectPoseEstimator(CAMERA, PLATE)
    errs = []
    for _ in range(6):
        T = facing_pose(rng, 0.7, 30)
        dets, _ = est.estimate(render_markers(CAMERA, PLATE, T, supersample=3))
        truth = project_marker_corners(CAMERA, PLATE, T)
        for i, c in zip(truth.ids, truth.corners):
            errs.append(np.linalg.norm(dets.corners[list(dets.ids).index(i)] - c, axis=1))
    errs = np.concatenate(errs)
    assert np.median(errs) < 0.3 and errs.max() < 0.6


def test_marker_ids_outside_the_dictionary_are_rejected():
    from uamtool.errors import InputError

    with pytest.raises(InputError, match=r"marker id\(s\) \[60\] do not exist in its dictionary DICT_4X4_50"):
        ObjectPoseEstimator(CAMERA, ObjectModel.single_marker(60, 0.05))


def test_rendered_plate_with_one_misplaced_marker_keeps_the_other_three():
    """Image level: marker 3 of the 2x2 plate is drawn 4 cm off and turned 10 deg; RANSAC drops it."""
    from uamtool.vision.markers import get_dictionary
    from uamtool.vision.synthetic import marker_texture, render_planes

    rng = np.random.default_rng(12)
    est = ObjectPoseEstimator(CAMERA, PLATE)
    d = get_dictionary("DICT_4X4_50")
    for _ in range(5):
        T = facing_pose(rng, 0.8, 25, 0.05)
        planes = []
        for mid in PLATE.ids:
            m = PLATE.markers[mid]
            T_om = m.T_obj_marker
            if mid == 3:
                T_om = T_om @ make_transform(rpy_to_matrix([0, 0, np.radians(10)]), [0.04, 0.0, 0.0])
            tex, ratio = marker_texture(d, mid)
            planes.append((tex, m.size * ratio, m.size * ratio, T @ T_om))
        dets, pose = est.estimate(render_planes(CAMERA, planes, noise_sigma=2.0, rng=rng))
        assert len(dets) == 4
        assert pose.ok and pose.markers_used == (0, 1, 2), pose.markers_used
        dt, dr = pose_error(T, pose.T_cam_obj)
        assert dt < 0.01 and dr < 1.0
