"""Corner re-measurement on the marker edges (contour lines of Section III) on rendered images."""

from __future__ import annotations

import numpy as np
import pytest

from uamtool.vision import MarkerDetector, ObjectModel, ObjectPoseEstimator, PinholeCamera, PoseConfig
from uamtool.vision.markers import MarkerDetections
from uamtool.vision.edges import refine_corners_on_edges
from uamtool.vision.pose import estimate_object_pose
from uamtool.vision.synthetic import project_marker_corners, render_markers

from .helpers import CAMERA, PLATE, facing_pose, pose_error

DISTORTED = PinholeCamera(CAMERA.K, [-0.25, 0.07, 0.0005, -0.0003, 0.0], 640, 480)


@pytest.mark.parametrize("camera", [CAMERA, DISTORTED], ids=["pinhole", "plumb_bob"])
def test_edge_lines_locate_corners_better_than_corner_subpix(camera):
    """Line intersections of the four edges: unbiased, median error below 0.1 px (ArUco subpix ~0.2 px)."""
    rng = np.random.default_rng(7)
    det = MarkerDetector("DICT_4X4_50")
    e_sub, e_edge = [], []
    for _ in range(8):
        T = facing_pose(rng, rng.uniform(0.5, 1.0), 35, 0.05)
        img = render_markers(camera, PLATE, T, noise_sigma=2.0, rng=rng)
        dets = det.detect(img)
        truth = project_marker_corners(camera, PLATE, T, visible_only=False)
        order = [list(truth.ids).index(i) for i in dets.ids]
        ref_norm, ok = refine_corners_on_edges(img, camera, dets.corners)
        assert ok.all()
        ref_px = camera.normalized_to_pixels(ref_norm.reshape(-1, 2)).reshape(-1, 4, 2)
        e_sub.append(np.linalg.norm(dets.corners - truth.corners[order], axis=-1).ravel())
        e_edge.append(np.linalg.norm(ref_px - truth.corners[order], axis=-1).ravel())
    e_sub, e_edge = np.concatenate(e_sub), np.concatenate(e_edge)
    assert np.median(e_edge) < 0.1 and np.median(e_edge) < 0.6 * np.median(e_sub), (np.median(e_edge), np.median(e_sub))
    assert e_edge.max() < 0.5


def test_a_misdetected_corner_is_repaired_from_the_edges():
    """One corner dragged 6 px off (an occluder's edge): the pose from that single marker stays right."""
    model = ObjectModel.single_marker(5, 0.08)
    rng = np.random.default_rng(3)
    on = ObjectPoseEstimator(CAMERA, model)
    off = ObjectPoseEstimator(CAMERA, model, config=PoseConfig(refine_edges=False))
    wrong_off = 0
    for _ in range(12):
        T = facing_pose(rng, 0.7, 30, 0.03)
        img = render_markers(CAMERA, model, T, noise_sigma=2.0, rng=rng)
        dets = on.detector.detect(img)
        corners = dets.corners.copy()
        ang = rng.uniform(0, 2 * np.pi)
        corners[0, rng.integers(4)] += 6.0 * np.array([np.cos(ang), np.sin(ang)])
        bad = MarkerDetections.from_arrays(dets.ids, corners)
        pose = estimate_object_pose(model, CAMERA, bad, on.config, img)
        if pose.ok:
            dt, dr = pose_error(T, pose.T_cam_obj)
            assert dt < 0.01 and dr < 2.0, (dt, dr)
        else:
            assert pose.reason == "ambiguous"
        p_off = estimate_object_pose(model, CAMERA, bad, off.config, img)
        wrong_off += p_off.ok and (pose_error(T, p_off.T_cam_obj)[1] > 2.0 or pose_error(T, p_off.T_cam_obj)[0] > 0.01)
    assert wrong_off >= 2  # without the edges, such corners give confidently wrong poses
