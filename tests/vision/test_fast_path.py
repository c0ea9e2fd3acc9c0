"""The ideal-vision path against OpenCV and exact projections.

The estimator's hypotheses (IPPE-square, written out in scalar math), its contour mid-points, its
Gauss-Newton refinement and the corner projection are checked against OpenCV (``solvePnPGeneric`` with
IPPE-square, ``solvePnPRefineLM``, ``projectPoints``) and exact projections; the whole estimator on
random, noisy and corrupted frames: every accepted pose is OpenCV's least-squares optimum on its inlier
points, and uncorrupted frames give the true pose.
"""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool.geometry import make_transform, rotation_angle, rpy_to_matrix
from uamtool.vision import ObjectModel, ObjectPoseEstimator, PinholeCamera, PoseConfig
from uamtool.vision.markers import MarkerDetections
from uamtool.vision.object_model import marker_contour_points, marker_corner_points
from uamtool.vision.pnp import contour_image_points, marker_contour_and_poses, refine_pose
from uamtool.vision.pose import estimate_object_pose
from uamtool.vision.synthetic import project_marker_corners

from .helpers import BAR, CAMERA, PLATE, facing_pose

seeds = st.integers(0, 2**32 - 1)


def _random_marker_pose(rng: np.random.Generator) -> np.ndarray:
    R = rpy_to_matrix([np.pi + rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-np.pi, np.pi)])
    return make_transform(R, [rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), rng.uniform(0.2, 3.0)])


def _project(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = pts @ T[:3, :3].T + T[:3, 3]
    return p[:, :2] / p[:, 2:3]


@settings(max_examples=200, deadline=None)
@given(seeds, st.floats(0.02, 0.3))
def test_scalar_ippe_square_gives_opencvs_two_solutions(seed, size):
    """Both poses of the written-out IPPE equal OpenCV's SOLVEPNP_IPPE_SQUARE to 1e-6 rad / 1e-8 relative."""
    rng = np.random.default_rng(seed)
    obj = marker_corner_points(size)
    c = _project(_random_marker_pose(rng), obj) + rng.normal(0.0, 1e-3, (4, 2))
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, c.reshape(4, 1, 2), np.eye(3), None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    _, _, flat = marker_contour_and_poses(c.tolist(), size / 2)
    assert (flat is None) == (n == 0)  # OpenCV finds no solution for a quad with nearly parallel diagonals
    if flat is None:
        return
    mine = np.array(flat).reshape(2, 3, 4)
    for rvec, tvec in zip(rvecs, tvecs):
        R, t = cv2.Rodrigues(rvec)[0], tvec.reshape(3)
        errs = [(rotation_angle(R.T @ A[:, :3]), np.linalg.norm(A[:, 3] - t) / np.linalg.norm(t)) for A in mine]
        dr, dt = min(errs)
        assert dr < 1e-6 and dt < 1e-8, (dr, dt)


@settings(max_examples=100, deadline=None)
@given(seeds, st.floats(0.02, 0.3))
def test_contour_mid_points_are_the_images_of_the_edge_mid_points(seed, size):
    """Through the square's homography, the mid-points land where the pinhole projects the edge mid-points."""
    rng = np.random.default_rng(seed)
    T = _random_marker_pose(rng)
    truth = _project(T, marker_contour_points(size))
    xs, ys = contour_image_points(truth[:4])
    np.testing.assert_allclose(np.column_stack([xs, ys]), truth, rtol=0, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(seeds, st.floats(0.5, 2.0), st.floats(0.05, 1.0))
def test_gauss_newton_reaches_the_least_squares_optimum(seed, distance, noise_px):
    """GN from a one-marker start ends within 1e-6 of the optimum, with no more cost than OpenCV's LM."""
    rng = np.random.default_rng(seed)
    T = facing_pose(rng, distance, 35, 0.05)
    obj = np.concatenate([BAR.markers[i].contour_obj for i in BAR.ids])
    img = _project(T, obj) + rng.normal(0.0, noise_px / CAMERA.fx, (obj.shape[0], 2))
    start = T @ make_transform(rpy_to_matrix(rng.normal(0.0, 0.02, 3)), rng.normal(0.0, 0.01, 3))
    obj_h = np.vstack([obj.T, np.ones(len(obj))])
    res = refine_pose(obj_h, img.T.copy(), start[:3])
    if res is None:
        # far and noisy, the roll about the bar is so weakly seen that Gauss-Newton does not converge:
        # it says so (the estimator then runs LM), and only there
        assert distance > 1.2 and noise_px > 0.3
        return
    T_gn, r2 = res
    # the optimum: LM from there, run long
    rvec, tvec = cv2.solvePnPRefineLM(obj.reshape(-1, 1, 3), img.reshape(-1, 1, 2), np.eye(3), None,
                                      cv2.Rodrigues(T_gn[:3, :3])[0], T_gn[:3, 3:].copy(),
                                      (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 500, 1e-16))
    assert np.abs(T_gn[:3] - np.hstack([cv2.Rodrigues(rvec)[0], tvec])).max() < 1e-6

    def cost(T_: np.ndarray) -> float:
        return float(((_project(T_, obj) - img) ** 2).sum())

    # no more cost than the refinement it replaced (OpenCV's LM from the same start, 30 iterations to 1e-12)
    rvec, tvec = cv2.solvePnPRefineLM(obj.reshape(-1, 1, 3), img.reshape(-1, 1, 2), np.eye(3), None,
                                      cv2.Rodrigues(start[:3, :3])[0], start[:3, 3:].copy(),
                                      (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-12))
    assert cost(T_gn) <= cost(make_transform(cv2.Rodrigues(rvec)[0], tvec.reshape(3))) * (1 + 1e-7) + 1e-20
    # the squared errors it returns are those at the returned pose
    np.testing.assert_allclose(np.sqrt(r2), np.sqrt(((_project(T_gn, obj) - img) ** 2).sum(1)),
                               rtol=0, atol=1e-9)


def _inlier_points(pose, model, camera, dets, npm):
    """The object and normalised image points of the pose's inlier markers (``npm`` per marker)."""
    obj, img = [], []
    known = [(mid, c) for mid, c in zip(dets.ids, dets.corners) if int(mid) in model.markers]
    for k, (mid, c) in enumerate(known):
        if pose.inliers[k * npm]:
            xs, ys = contour_image_points(camera.pixels_to_normalized(c))
            obj.append(model.markers[int(mid)].contour_obj[:npm])
            img.append(np.column_stack([xs, ys])[:npm])
    return np.concatenate(obj), np.concatenate(img)


def _corrupt(rng: np.random.Generator, dets: MarkerDetections, kind: int) -> MarkerDetections:
    corners = dets.corners.copy()
    if len(dets) and kind == 1:  # one marker shifted as a whole (misplaced or moved)
        corners[rng.integers(len(dets))] += rng.uniform(-40, 40, 2)
    elif len(dets) and kind == 2:  # one marker's corners dragged off one by one
        corners[rng.integers(len(dets))] += rng.uniform(4, 20, (4, 2)) * rng.choice([-1, 1], (4, 2))
    elif len(dets) and kind == 3:  # one corner pulled by an occluder
        corners[rng.integers(len(dets)), rng.integers(4)] += rng.uniform(-8, 8, 2)
    return MarkerDetections.from_arrays(dets.ids, corners)


def _lm_optimum(obj: np.ndarray, img: np.ndarray, T: np.ndarray) -> np.ndarray:
    """OpenCV's Levenberg-Marquardt from ``T``, run long: the least-squares optimum near ``T`` (3x4)."""
    rvec, tvec = cv2.solvePnPRefineLM(obj.reshape(-1, 1, 3), img.reshape(-1, 1, 2), np.eye(3), None,
                                      cv2.Rodrigues(T[:3, :3])[0], T[:3, 3:].copy(),
                                      (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 500, 1e-16))
    return np.hstack([cv2.Rodrigues(rvec)[0], tvec])


def _check_against_opencv(model, camera, dets, config=None, T_true=None, noise_px=0.0):
    """The estimate is OpenCV's least-squares optimum on its inlier points, its rms is the reprojection rms there,
    and, on clean or noisy (uncorrupted) corners, it is the true pose within what the noise allows (noisy far frames may
    be refused as ambiguous, exact ones never)."""
    config = config if config is not None else PoseConfig()
    pose = estimate_object_pose(model, camera, dets, config)
    assert pose.ok == (pose.reason == "")
    if T_true is not None and noise_px == 0.0:  # exact corners of two or more markers: never refused
        assert pose.ok, pose.reason
    if not pose.ok:
        return pose
    npm = 8 if config.use_midpoints else 4
    obj, img = _inlier_points(pose, model, camera, dets, npm)
    assert len(obj) == pose.n_inliers >= config.min_inliers
    # the pose is the minimum of the reprojection error on its inliers: OpenCV's LM, run long from it, cannot
    # lower the cost by more than 1e-4 (relative: Gauss-Newton stops on its convergence rate; far away the valley
    # is flat and the poses may differ by 1e-4 while the rms differs by 1e-5 px)
    def cost(T_: np.ndarray) -> float:
        return float(((_project(T_, obj) - img) ** 2).sum())

    assert cost(pose.T_cam_obj) <= cost(_lm_optimum(obj, img, pose.T_cam_obj)) * (1 + 1e-4) + 1e-20
    residual = (_project(pose.T_cam_obj, obj) - img) * camera.fx
    assert abs(pose.rms_px - float(np.sqrt((residual ** 2).sum(1).mean()))) <= 1e-3 * max(pose.rms_px, 0.01) + 1e-6
    if T_true is not None:
        if noise_px == 0.0:
            assert np.abs(pose.T_cam_obj - T_true).max() < 1e-6
        else:  # a loose bound that only a wrong pose breaks
            assert np.linalg.norm(pose.T_cam_obj[:3, 3] - T_true[:3, 3]) < 0.05 * T_true[2, 3] * noise_px + 0.02
    return pose


@settings(max_examples=150, deadline=None)
@given(seeds, st.sampled_from(["bar", "plate", "plate3", "tiny"]), st.floats(0.3, 2.5), st.integers(0, 3),
       st.sampled_from([0.0]) | st.floats(0.05, 1.0))
def test_estimator_gives_opencvs_optimum_on_random_noisy_and_corrupted_frames(seed, which, distance, corruption,
                                                                             noise_px):
    """Every accepted pose is OpenCV's least-squares optimum on its inliers; uncorrupted frames give the truth."""
    model = {"bar": BAR, "plate": PLATE, "tiny": ObjectModel.single_marker(3, 0.04),
             "plate3": ObjectModel.from_markers([(i, 0.08, PLATE.markers[i].T_obj_marker) for i in (0, 1, 2)])}[which]
    rng = np.random.default_rng(seed)
    T = facing_pose(rng, distance, 40, 0.1)
    dets = _corrupt(rng, project_marker_corners(CAMERA, model, T, noise_px=noise_px, rng=rng), corruption)
    clean = corruption == 0 and len(dets) >= 2  # a lone marker may be (rightly) ambiguous
    _check_against_opencv(model, CAMERA, dets, T_true=T if clean else None, noise_px=noise_px)


@settings(max_examples=40, deadline=None)
@given(seeds, st.floats(0.4, 1.5))
def test_estimator_gives_opencvs_optimum_with_distortion_and_corners_only(seed, distance):
    cam = PinholeCamera(CAMERA.K, [-0.28, 0.08, 0.001, -0.0005, 0.01], 640, 480)
    rng = np.random.default_rng(seed)
    T = facing_pose(rng, distance, 35, 0.05)
    dets = project_marker_corners(cam, BAR, T, noise_px=0.3, rng=rng)
    truth = T if len(dets) >= 2 else None  # close up, markers leave the image
    _check_against_opencv(BAR, cam, dets, T_true=truth, noise_px=0.3)
    _check_against_opencv(BAR, cam, dets, PoseConfig(use_midpoints=False, min_inliers=4), T_true=truth, noise_px=0.3)


def test_special_frames_give_their_reasons():
    """No markers, unknown ids, a lone ambiguous marker, two disagreeing markers, a duplicate id."""
    rng = np.random.default_rng(8)
    assert _check_against_opencv(BAR, CAMERA, MarkerDetections.empty()).reason == "no_markers"
    sq = np.array([[[300.0, 200.0], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]]])
    assert _check_against_opencv(BAR, CAMERA, MarkerDetections.from_arrays([17], sq)).reason == "no_markers"
    T = facing_pose(rng, 0.8, 20, 0.02)
    dets = project_marker_corners(CAMERA, BAR, T)
    corners = dets.corners.copy()
    corners[list(dets.ids).index(2)] += [30.0, 0.0]
    shifted = MarkerDetections.from_arrays(dets.ids, corners)
    assert _check_against_opencv(BAR, CAMERA, shifted).reason == "inconsistent_markers"
    tiny = ObjectModel.single_marker(3, 0.04)
    reasons = set()
    for _ in range(20):
        T = make_transform(rpy_to_matrix([np.pi + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0]), [0, 0, 2.5])
        reasons.add(_check_against_opencv(tiny, CAMERA, project_marker_corners(CAMERA, tiny, T, noise_px=0.3,
                                                                              rng=rng)).reason)
    assert "ambiguous" in reasons
    # the same marker detected twice (a duplicate id) and a marker id the object does not have
    T = facing_pose(rng, 0.8, 20, 0.02)
    dets = project_marker_corners(CAMERA, BAR, T, noise_px=0.2, rng=rng)
    dup = MarkerDetections.from_arrays(list(dets.ids) + [int(dets.ids[0]), 9],
                                       np.concatenate([dets.corners, dets.corners[:1] + 0.3, sq]))
    assert _check_against_opencv(BAR, CAMERA, dup).ok


@settings(max_examples=100, deadline=None)
@given(seeds, st.floats(0.05, 3.0), st.floats(0.0, 2.0), st.booleans(), st.booleans())
def test_projection_equals_opencvs_project_points_and_drops_hidden_markers(seed, distance, noise_px, distorted,
                                                                           visible):
    """Noise-free corners equal ``cv2.projectPoints`` (1e-9 px); a marker is kept only when all its corners are in
    front of the camera, it faces the camera and (visible_only) lies inside the image; the noise has the asked
    standard deviation and is drawn 8 values per kept marker, so a seeded generator gives the same corners."""
    cam = PinholeCamera(CAMERA.K, [-0.28, 0.08, 0.001, -0.0005, 0.01] if distorted else np.zeros(5), 640, 480)
    rng = np.random.default_rng(seed)
    R = rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3))
    T = make_transform(R, [rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), distance])
    for model in (BAR, PLATE):
        a = project_marker_corners(cam, model, T, visible_only=visible)
        for mid, c in zip(a.ids, a.corners):
            obj = model.markers[int(mid)].contour_obj[:4]
            in_front = bool(((obj @ T[:3, :3].T + T[:3, 3])[:, 2] > 1e-3).all())
            assert in_front or not visible
            if not in_front:
                continue
            px = cv2.projectPoints(obj, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], cam.K, cam.distortion)[0].reshape(4, 2)
            np.testing.assert_allclose(c, px, rtol=1e-12, atol=1e-9)
            if visible:
                assert ((c >= -0.5) & (c <= [cam.width - 0.5, cam.height - 0.5])).all()  # pixel centres at integers
        # the noise: 8 draws per marker in id order (all markers when nothing is dropped)
        a = project_marker_corners(cam, model, T, visible_only=False)
        b = project_marker_corners(cam, model, T, noise_px=noise_px, rng=np.random.default_rng(seed),
                                   visible_only=False)
        np.testing.assert_array_equal(a.ids, b.ids)
        noise = np.random.default_rng(seed).normal(0.0, noise_px, a.corners.shape) if noise_px > 0 else 0.0
        np.testing.assert_allclose(b.corners, a.corners + noise, rtol=1e-12, atol=1e-9)


def test_estimator_falls_back_to_lm_when_gauss_newton_does_not_descend():
    """A refinement that cannot descend from its start returns None; the estimator then uses LM."""
    obj = np.concatenate([BAR.markers[i].contour_obj for i in BAR.ids])
    obj_h = np.vstack([obj.T, np.ones(len(obj))])
    T = facing_pose(np.random.default_rng(3), 1.0)
    img = _project(T, obj)
    behind = make_transform(np.eye(3), [0.0, 0.0, -1.0])
    assert refine_pose(obj_h, img.T.copy(), behind[:3]) is None
    pose = ObjectPoseEstimator(CAMERA, BAR).estimate_from_corners(*_ideal(T))
    assert pose.ok and np.abs(pose.T_cam_obj - T).max() < 1e-6


def _ideal(T):
    d = project_marker_corners(CAMERA, BAR, T)
    return d.ids, d.corners


def test_rendered_frames_give_opencvs_optimum_and_the_true_pose():
    """The image path (corners re-measured on the marker edges) feeds the same estimator: the true pose within
    1 cm / 1 deg at 0.6-1.4 m, and OpenCV's optimum on its inliers."""
    from uamtool.vision.markers import MarkerDetector
    from uamtool.vision.synthetic import render_markers

    rng = np.random.default_rng(21)
    for model in (BAR, PLATE):
        detector = MarkerDetector(model.dictionary)
        for _ in range(6):
            T = facing_pose(rng, rng.uniform(0.6, 1.4), 30, 0.05)
            image = render_markers(CAMERA, model, T, noise_sigma=2.0, rng=rng)
            dets = detector.detect(image)
            pose = estimate_object_pose(model, CAMERA, dets, PoseConfig(), image)
            assert pose.ok, pose.reason
            assert np.linalg.norm(pose.T_cam_obj[:3, 3] - T[:3, 3]) < 0.01
            assert np.degrees(rotation_angle(T[:3, :3].T @ pose.T_cam_obj[:3, :3])) < 1.0
