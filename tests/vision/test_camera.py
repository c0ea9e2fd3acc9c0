"""Pinhole camera, plumb_bob and equidistant distortion (eq. 1) and ROS camera_info YAML / CameraInfo messages."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from uamtool.errors import InputError
from uamtool.geometry import make_transform, rotation_angle, rpy_to_matrix
from uamtool.vision import ObjectPoseEstimator, PinholeCamera
from uamtool.vision.synthetic import project_marker_corners, render_markers

from .helpers import PLATE

K = np.array([[525.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
D = np.array([-0.28, 0.07, 0.0002, 1.7e-5, 0.01])


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.6, 0.6), st.floats(-0.45, 0.45), st.floats(0.2, 5.0))
def test_project_then_back_project_returns_the_point(x, y, z):
    """Back-projection at the true depth inverts projection, with and without distortion."""
    for cam in (PinholeCamera(K, np.zeros(5)), PinholeCamera(K, D)):
        p = np.array([[x * z, y * z, z]])
        uv = cam.project(p)
        np.testing.assert_allclose(cam.back_project(uv, z), p, atol=1e-7 * z)


def test_projection_matches_eq1_and_opencv():
    """Eq. (1): s = [x/z, y/z]; pixels = K [distort(s), 1], as cv2.projectPoints."""
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-0.5, 0.5, (50, 2)), rng.uniform(0.5, 3, 50)])
    cam = PinholeCamera(K, D)
    ref = cv2.projectPoints(p, np.zeros(3), np.zeros(3), K, D)[0].reshape(-1, 2)
    np.testing.assert_allclose(cam.project(p), ref, atol=1e-9)
    np.testing.assert_allclose(PinholeCamera(K).project(p), (p[:, :2] / p[:, 2:]) @ K[:2, :2].T + K[:2, 2])


def test_camera_info_yaml_round_trip():
    cam = PinholeCamera(K, D, 640, 480, "front")
    back = PinholeCamera.from_yaml(cam.to_yaml(), "x.yaml")
    np.testing.assert_array_equal(back.K, cam.K)
    np.testing.assert_array_equal(back.distortion, cam.distortion)
    assert (back.width, back.height, back.name) == (640, 480, "front")


ROS_YAML = """image_width: 1280
image_height: 720
camera_name: raspicam
camera_matrix:
  rows: 3
  cols: 3
  data: [1276.7, 0, 634.9, 0, 1274.3, 379.8, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.1465, -0.2847, 0.0013, -0.0043, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [1276.7, 0, 634.9, 0, 0, 1274.3, 379.8, 0, 0, 0, 1, 0]
"""


def test_camera_calibration_parsers_yaml_is_read():
    cam = PinholeCamera.from_yaml(ROS_YAML, "raspicam.yaml")
    assert cam.fx == 1276.7 and cam.cy == 379.8 and cam.width == 1280 and cam.distortion[0] == 0.1465


@pytest.mark.parametrize("bad, message", [
    (ROS_YAML.replace("rows: 3\n  cols: 3\n  data: [1276.7, 0, 634.9, 0, 1274.3, 379.8, 0, 0, 1]",
                      "rows: 2\n  cols: 3\n  data: [1276.7, 0, 634.9, 0, 1274.3, 379.8]"), "camera_matrix is 2x3, expected 3x3"),
    (ROS_YAML.replace("data: [0.1465, -0.2847, 0.0013, -0.0043, 0]", "data: [0.1465, -0.2847, 0.0013]")
     .replace("cols: 5", "cols: 3"), "distortion_coefficients has 3 values"),
    (ROS_YAML.replace("cols: 5", "cols: 4"), "says 1x4 but has 5 values"),
    ("camera_matrix: [1, 2", "not valid YAML"),
    ("image_width: 3\n", "missing camera_matrix"),
    ("!!python/object/apply:os.system ['echo pwned']", "not valid YAML"),
])
def test_bad_camera_yaml_names_the_file_and_the_field(bad, message):
    with pytest.raises(InputError) as exc:
        PinholeCamera.from_yaml(bad, "calib/cam.yaml")
    assert str(exc.value).startswith("calib/cam.yaml: ") and message in str(exc.value)


def test_opencv_filestorage_yaml_is_read(external):
    text = (external / "opencv_contrib_aruco" / "tutorial_camera_params.yml").read_text()
    cam = PinholeCamera.from_yaml(text, "tutorial_camera_params.yml")
    assert cam.fx == pytest.approx(628.158) and cam.cy == pytest.approx(260.908)
    assert cam.distortion[2] == pytest.approx(0.00754589)


def test_from_camera_info_accepts_ros1_and_ros2_field_names():
    ros1 = SimpleNamespace(K=K.reshape(-1).tolist(), D=D.tolist(), width=640, height=480, distortion_model="plumb_bob",
                           header=SimpleNamespace(frame_id="cam_optical"))
    ros2 = {"k": K.reshape(-1), "d": D, "width": 640, "height": 480, "distortion_model": "plumb_bob"}
    for msg in (ros1, ros2):
        cam = PinholeCamera.from_camera_info(msg)
        np.testing.assert_array_equal(cam.K, K)
        np.testing.assert_array_equal(cam.distortion, D)
    assert PinholeCamera.from_camera_info(ros1).name == "cam_optical"
    with pytest.raises(InputError, match="equidistant"):
        PinholeCamera.from_camera_info({"k": K.reshape(-1), "d": D, "distortion_model": "equidistant"})
    with pytest.raises(InputError, match="9 values"):
        PinholeCamera.from_camera_info({"k": [1, 2, 3]})


@settings(max_examples=40, deadline=None)
@given(st.floats(100, 3000), st.floats(100, 3000), st.floats(0, 2000), st.floats(0, 2000),
       st.lists(st.floats(-1, 1), min_size=5, max_size=5), st.integers(1, 5000), st.integers(1, 5000))
def test_camera_info_yaml_round_trip_is_exact_for_any_values(fx, fy, cx, cy, d, w, h):
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    cam = PinholeCamera(K, d, w, h)
    back = PinholeCamera.from_yaml(cam.to_yaml())
    np.testing.assert_array_equal(back.K, K)
    np.testing.assert_array_equal(back.distortion, np.asarray(d))
    assert (back.width, back.height) == (w, h)


# ------------------------------------------------------------------------------------------ equidistant (fisheye)
FISHEYE_D = np.array([0.04, -0.012, 0.004, -0.001])
FISHEYE = PinholeCamera(np.array([[310.0, 0.0, 322.0], [0.0, 308.0, 241.0], [0.0, 0.0, 1.0]]), FISHEYE_D, 640, 480,
                        "fisheye", "equidistant")


def _cv_fisheye(p, K, D):
    return cv2.fisheye.projectPoints(np.asarray(p, dtype=float).reshape(-1, 1, 3), np.zeros((3, 1)), np.zeros((3, 1)),
                                     K, D)[0].reshape(-1, 2)


@settings(max_examples=80, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(0.2, 5.0),
       st.lists(st.floats(-0.05, 0.05), min_size=4, max_size=4))
def test_equidistant_projection_is_opencvs_fisheye_and_back_projection_inverts_it(x, y, z, d):
    """Up to 70 degrees off axis: pixels equal cv2.fisheye.projectPoints to 1e-9 px; pixels_to_normalized
    (cv2.fisheye.undistortPoints) gives the point's x/z, y/z back where the model is invertible (theta_d
    increasing up to the point's theta) and OpenCV inverts it (theta_d below pi/2, where it clamps)."""
    theta = np.linspace(0.0, np.arctan(np.hypot(x, y)), 50)
    assume(np.all(1 + sum((2 * i + 3) * d[i] * theta ** (2 * i + 2) for i in range(4)) > 0.2))
    assume(theta[-1] * (1 + sum(d[i] * theta[-1] ** (2 * i + 2) for i in range(4))) < np.pi / 2 - 0.01)
    cam = PinholeCamera(FISHEYE.K, d, 640, 480, distortion_model="equidistant")
    p = np.array([[x * z, y * z, z]])
    uv = cam.project(p)
    np.testing.assert_allclose(uv, _cv_fisheye(p, cam.K, cam.distortion), rtol=0, atol=1e-9)
    np.testing.assert_allclose(cam.pixels_to_normalized(uv), [[x, y]], rtol=0, atol=1e-9)
    np.testing.assert_allclose(cam.back_project(uv, z), p, rtol=0, atol=1e-8 * z)


def test_equidistant_with_zero_coefficients_is_not_the_pinhole():
    """theta_d = atan(r): a point 45 degrees off axis lands at f * pi / 4 from the centre, not at f."""
    cam = PinholeCamera(FISHEYE.K, np.zeros(4), 640, 480, distortion_model="equidistant")
    assert cam.has_distortion and cam.is_fisheye and not PinholeCamera(FISHEYE.K).is_fisheye
    np.testing.assert_allclose(cam.project([[1.0, 0.0, 1.0]]), [[322.0 + 310.0 * np.pi / 4, 241.0]], atol=1e-12)
    np.testing.assert_allclose(cam.project([[0.0, 0.0, 1.0]]), [[322.0, 241.0]], atol=1e-12)


def test_equidistant_camera_info_yaml_round_trip_and_ros_messages():
    back = PinholeCamera.from_yaml(FISHEYE.to_yaml(), "fe.yaml")
    assert "distortion_model: equidistant\n" in FISHEYE.to_yaml()
    assert back.distortion_model == "equidistant" and back.name == "fisheye"
    np.testing.assert_array_equal(back.K, FISHEYE.K)
    np.testing.assert_array_equal(back.distortion, FISHEYE_D)
    uv = np.array([[10.0, 20.0], [600.0, 400.0]])
    np.testing.assert_array_equal(back.pixels_to_normalized(uv), FISHEYE.pixels_to_normalized(uv))
    assert FISHEYE.scaled(0.5).distortion_model == "equidistant"
    assert FISHEYE.to_dict()["distortion_model"] == "equidistant"
    msg = {"k": FISHEYE.K.reshape(-1), "d": FISHEYE_D, "width": 640, "height": 480, "distortion_model": "equidistant"}
    cam = PinholeCamera.from_camera_info(msg)
    assert cam.is_fisheye
    np.testing.assert_array_equal(cam.distortion, FISHEYE_D)
    # four coefficients without the model name stay plumb_bob (k1 k2 p1 p2, k3 = 0), as before
    assert PinholeCamera(FISHEYE.K, FISHEYE_D).distortion_model == "plumb_bob"
    assert PinholeCamera(FISHEYE.K, np.zeros(8)).distortion_model == "rational_polynomial"
    with pytest.raises(InputError, match="distortion_model 'bogus' is not supported"):
        PinholeCamera.from_yaml(FISHEYE.to_yaml().replace("equidistant", "bogus"), "fe.yaml")
    with pytest.raises(InputError, match="has 5 values, expected 4 for equidistant"):
        PinholeCamera.from_yaml(PinholeCamera(K, D).to_yaml().replace("plumb_bob", "equidistant"), "fe.yaml")


def test_pose_estimator_on_a_fisheye_camera_gives_the_true_pose_from_exact_corners():
    """Corners projected by cv2.fisheye.projectPoints (the oracle, also checked against
    project_marker_corners) give the true pose back, including far off axis."""
    ideal = PinholeCamera(np.eye(3), np.zeros(5), 10**6, 10**6)
    for k, (t, rpy) in enumerate([([0.0, 0.0, 0.6], [np.pi, 0.2, 0.1]), ([0.45, -0.3, 0.5], [np.pi - 0.4, 0.5, 2.0]),
                                  ([-0.5, 0.2, 0.4], [np.pi + 0.3, -0.6, -1.0])]):
        T = make_transform(rpy_to_matrix(rpy), t)
        s = project_marker_corners(ideal, PLATE, T, visible_only=False)
        corners = _cv_fisheye(np.column_stack([s.corners.reshape(-1, 2), np.ones(s.corners.size // 2)]),
                              FISHEYE.K, FISHEYE.distortion).reshape(-1, 4, 2)
        mine = project_marker_corners(FISHEYE, PLATE, T, visible_only=False)
        np.testing.assert_allclose(mine.corners, corners, rtol=0, atol=1e-9)
        est = ObjectPoseEstimator(FISHEYE, PLATE).estimate_from_corners(s.ids, corners)
        assert est.ok, (k, est.reason)
        assert np.degrees(rotation_angle(est.T_cam_obj[:3, :3].T @ T[:3, :3])) < 1e-4
        assert np.linalg.norm(est.T_cam_obj[:3, 3] - T[:3, 3]) < 1e-6 and est.rms_px < 1e-5


def test_pose_estimator_on_rendered_fisheye_images_finds_the_true_pose():
    """Images rendered through the fisheye camera, markers detected and refined on their edges: the pose
    within 0.3 degrees and 2 mm, at the centre and off axis."""
    for t in ([0.0, 0.0, 0.6], [0.3, -0.2, 0.5], [-0.35, 0.2, 0.45]):
        T = make_transform(rpy_to_matrix([np.pi + 0.2, 0.3, 0.5]), t)
        img = render_markers(FISHEYE, PLATE, T, noise_sigma=1.0, rng=np.random.default_rng(0))
        dets, est = ObjectPoseEstimator(FISHEYE, PLATE).estimate(img)
        assert len(dets) == 4 and est.ok, (t, est.reason)
        assert np.degrees(rotation_angle(est.T_cam_obj[:3, :3].T @ T[:3, :3])) < 0.3
        assert 1000 * np.linalg.norm(est.T_cam_obj[:3, 3] - T[:3, 3]) < 2.0 and est.rms_px < 0.5
