"""Calibration: intrinsics (published left*.jpg values, synthetic boards), hand-eye (AX = XB), check mode."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool.errors import CalibrationError, InputError
from uamtool.geometry import invert, make_transform, rpy_to_matrix
from uamtool.vision import PinholeCamera
from uamtool.vision.calibration import (
    HAND_EYE_METHODS,
    ROBOT_WORLD_METHODS,
    CalibrationPattern,
    CheckReport,
    PatternView,
    calibrate_from_views,
    calibrate_hand_eye,
    calibrate_intrinsics,
    check_extrinsics,
    check_intrinsics,
    extrinsics_from_yaml,
    extrinsics_to_yaml,
    parse_tolerances,
)
from uamtool.vision.calibration.handeye import transform_difference
from uamtool.vision.synthetic import render_planes

TRUE_CAM = PinholeCamera(np.array([[520.0, 0, 322.0], [0, 518.0, 241.0], [0, 0, 1]]),
                         [-0.21, 0.06, 0.0008, -0.0005, 0.0], 640, 480)


def board_views(pattern, n=8, seed=0, camera=TRUE_CAM):
    """Rendered images of ``pattern`` at varied poses, and the poses T_cam_board."""
    rng = np.random.default_rng(seed)
    tex, w, h, T_bt = pattern.texture()
    imgs, poses = [], []
    centre = T_bt[:3, 3]
    for _ in range(n):
        R = rpy_to_matrix([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        t = np.array([rng.uniform(-0.12, 0.12), rng.uniform(-0.08, 0.08), rng.uniform(0.45, 0.6)]) - R @ centre
        T = make_transform(R, t)
        imgs.append(render_planes(camera, [(tex, w, h, T @ T_bt)], background=110, noise_sigma=1.0, rng=rng))
        poses.append(T)
    return imgs, poses


def test_opencv_left_images_give_the_published_intrinsics(external):
    """OpenCV python tutorial on left*.jpg, pattern (7,6): fx 534.07 fy 534.12 cx 341.53 cy 232.95
    (as the third-party data folder records them; within 1 px in f, 1.5 px in c)."""
    files = sorted((external / "visp" / "intrinsic" / "data-chessboard").glob("chessboard-*.jpg"))
    assert len(files) == 13
    images = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files]
    res = calibrate_intrinsics(images, [f.name for f in files], CalibrationPattern.parse("chessboard:7x6:1"))
    cam = res.camera
    assert abs(cam.fx - 534.07088364) < 1.0 and abs(cam.fy - 534.11914595) < 1.0
    assert abs(cam.cx - 341.53407554) < 1.5 and abs(cam.cy - 232.94565259) < 1.5
    assert res.n_used >= 9 and res.rms_px < 0.3
    assert sum(not v.found for v in res.views) == 13 - res.n_used
    assert all(v.rms_px < 0.3 for v in res.views if v.used)


@pytest.mark.parametrize("spec", ["chessboard:9x6:0.025", "charuco:5x7:0.04:0.03:DICT_6X6_250"])
def test_rendered_boards_recover_the_true_intrinsics(spec):
    pattern = CalibrationPattern.parse(spec)
    imgs, _ = board_views(pattern, 10)
    res = calibrate_intrinsics(imgs, [f"v{i}" for i in range(10)], pattern, flags=cv2.CALIB_FIX_K3)
    assert res.n_used >= 7
    cam = res.camera
    assert abs(cam.fx - 520) < 2.0 and abs(cam.fy - 518) < 2.0 and abs(cam.cx - 322) < 2.0 and abs(cam.cy - 241) < 2.0
    # the distortion coefficients trade off against each other; their effect must match where the boards were
    u, v = np.meshgrid(np.linspace(120, 520, 11), np.linspace(100, 380, 8))
    rays = TRUE_CAM.back_project(np.column_stack([u.ravel(), v.ravel()]))
    assert np.abs(cam.project(rays) - TRUE_CAM.project(rays)).max() < 1.5
    assert res.rms_px < 0.3 and not res.outliers


def _views_from_true_camera(n, seed, noise_px=0.1):
    pattern = CalibrationPattern.parse("chessboard:9x6:0.025")
    rng = np.random.default_rng(seed)
    obj = pattern.object_points()
    views = []
    for _ in range(n):
        R = rpy_to_matrix([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        T = make_transform(R, [rng.uniform(-0.2, 0.0), rng.uniform(-0.13, 0.01), rng.uniform(0.4, 0.6)])
        uv = TRUE_CAM.project(obj @ T[:3, :3].T + T[:3, 3]) + rng.normal(0, noise_px, (len(obj), 2))
        views.append(PatternView(uv, obj))
    return pattern, views


FISHEYE_CAM = PinholeCamera(np.array([[310.0, 0, 322.0], [0, 308.0, 241.0], [0, 0, 1]]),
                            [0.04, -0.012, 0.004, -0.001], 640, 480, distortion_model="equidistant")


def _views_from_true_fisheye(n, seed, noise_px=0.1):
    """Board corners projected by ``cv2.fisheye.projectPoints`` (the oracle) at poses whose views lie in the
    image, from the centre out to the corners, plus Gaussian noise; and the noise-free corners."""
    pattern = CalibrationPattern.parse("chessboard:9x6:0.025")
    rng = np.random.default_rng(seed)
    obj = pattern.object_points()
    views, exact = [], []
    while len(views) < n:
        R = rpy_to_matrix([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        t = np.array([rng.uniform(-0.45, 0.25), rng.uniform(-0.3, 0.18), rng.uniform(0.25, 0.4)])
        uv = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3).astype(float), cv2.Rodrigues(R)[0], t.reshape(3, 1),
                                       FISHEYE_CAM.K, FISHEYE_CAM.distortion)[0].reshape(-1, 2)
        if np.any(uv < 0) or np.any(uv > [639, 479]):
            continue
        views.append(PatternView(uv + rng.normal(0, noise_px, uv.shape), obj))
        exact.append(uv)
    return pattern, views, np.vstack(exact)


def test_fisheye_views_recover_the_true_camera_and_report_unknown_standard_deviations():
    """cv2.fisheye.calibrate on views of a true equidistant camera: fx, fy, cx, cy within 1 px; the distortion's
    effect (true rays through the calibrated camera) within 1 px wherever the boards were; per-view errors
    at the noise level; no standard deviation is invented (NaN, null in JSON) and a warning says so."""
    pattern, views, exact = _views_from_true_fisheye(14, 1)
    res = calibrate_from_views(views, [str(i) for i in range(14)], (640, 480), pattern, model="fisheye")
    cam = res.camera
    assert res.model == "fisheye" and cam.distortion_model == "equidistant" and cam.distortion.size == 4
    for got, true in ((cam.fx, 310.0), (cam.fy, 308.0), (cam.cx, 322.0), (cam.cy, 241.0)):
        assert abs(got - true) < 1.0, (got, true)
    rays = FISHEYE_CAM.back_project(exact)
    assert np.abs(cam.project(rays) - exact).max() < 1.0
    # the per-view error is that of cv2.fisheye.projectPoints at the view's best pose: the 0.1 px noise
    assert res.n_used == 14 and not res.outliers and all(0.05 < v.rms_px < 0.2 for v in res.views)
    assert abs(res.rms_px - 0.1 * np.sqrt(2)) < 0.03  # 0.1 px on each axis
    assert list(res.parameters) == ["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"]
    assert all(np.isnan(sd) for _, sd in res.parameters.values()) and np.all(np.isnan(res.std_intrinsics))
    assert any("no standard deviations" in w for w in res.warnings)
    assert not any(w.startswith("k") for w in res.warnings)
    doc = res.to_dict()
    assert all(p["std"] is None for p in doc["parameters"].values()) and doc["std_fx_fy_cx_cy"] == [None] * 4
    assert doc["camera"]["distortion_model"] == "equidistant"
    # the plumb_bob model cannot follow this lens as well: the fisheye fit is the better one
    assert calibrate_from_views(views, [str(i) for i in range(14)], (640, 480), pattern).rms_px > 1.15 * res.rms_px


def test_fisheye_fix_holds_a_coefficient_at_zero_with_zero_std():
    pattern, views, _ = _views_from_true_fisheye(10, 2)
    res = calibrate_from_views(views, [str(i) for i in range(10)], (640, 480), pattern, model="fisheye",
                               fix=["k3", "k4"])
    assert res.parameters["k3"] == (0.0, 0.0) and res.parameters["k4"] == (0.0, 0.0)
    assert np.isnan(res.parameters["k1"][1]) and abs(res.camera.fx - 310.0) < 1.0
    assert res.flags & cv2.fisheye.CALIB_FIX_K3 and res.flags & cv2.fisheye.CALIB_FIX_SKEW
    with pytest.raises(CalibrationError, match="cannot fix 'k5' with the fisheye model"):
        calibrate_from_views(views, [str(i) for i in range(10)], (640, 480), pattern, model="fisheye", fix=["k5"])


def test_a_corrupted_view_is_flagged_and_can_be_dropped():
    pattern, views = _views_from_true_camera(8, 3)
    views[5] = PatternView(views[5].image_points + np.random.default_rng(0).normal(0, 2.0, (54, 2)),
                           views[5].object_points)
    names = [f"img{i}.png" for i in range(8)]
    res = calibrate_from_views(views, names, (640, 480), pattern, flags=cv2.CALIB_FIX_K3)
    assert res.outliers == ["img5.png"] and res.n_used == 8
    res2 = calibrate_from_views(views, names, (640, 480), pattern, flags=cv2.CALIB_FIX_K3, drop_outliers=True)
    assert res2.n_used == 7 and res2.outliers == ["img5.png"]
    assert res2.rms_px < 0.5 * res.rms_px and abs(res2.camera.fx - 520) < 3 * res2.std_intrinsics[0]


def test_every_parameter_has_opencvs_standard_deviation_and_the_truth_lies_within_it():
    """Values and standard deviations of fx..k3 from ``calibrateCameraExtended``; the truth within 4 sigma."""
    pattern, views = _views_from_true_camera(12, 5, noise_px=0.2)
    res = calibrate_from_views(views, [str(i) for i in range(12)], (640, 480), pattern)
    assert list(res.parameters) == ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]
    truth = dict(zip(res.parameters, [520.0, 518.0, 322.0, 241.0, *TRUE_CAM.distortion.tolist()]))
    for name, (value, std) in res.parameters.items():
        assert 0 < std < np.inf, name
        assert abs(value - truth[name]) < 4 * std + 1e-9, (name, value, std, truth[name])
    d = res.to_dict()
    assert d["parameters"]["k3"]["std"] == res.parameters["k3"][1] and d["model"] == "plumb_bob"


def test_k3_from_three_views_gets_a_warning_that_names_the_fix():
    """Three views from a narrow range of poses cannot determine k3: its std exceeds its value; the warning
    says so and names --fix k3, and fixing it holds k3 at 0 with zero std and no warning."""
    pattern, views = _views_from_true_camera(3, 2, noise_px=0.3)
    res = calibrate_from_views(views, ["a", "b", "c"], (640, 480), pattern)
    value, std = res.parameters["k3"]
    assert std > abs(value)
    assert any(w.startswith("k3 = ") and "--fix k3" in w for w in res.warnings), res.warnings
    fixed = calibrate_from_views(views, ["a", "b", "c"], (640, 480), pattern, fix=["k3"])
    assert fixed.parameters["k3"] == (0.0, 0.0) and not any(w.startswith("k3") for w in fixed.warnings)


def test_rational_model_has_eight_coefficients_and_bad_names_are_refused():
    pattern, views = _views_from_true_camera(10, 4)
    res = calibrate_from_views(views, [str(i) for i in range(10)], (640, 480), pattern, model="rational",
                               fix=["k4", "k5", "k6"])
    assert res.model == "rational" and res.camera.distortion.size == 8
    assert [n for n in res.parameters][4:] == ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"]
    assert abs(res.camera.fx - 520) < 2
    with pytest.raises(CalibrationError, match="unknown distortion model 'fishy'"):
        calibrate_from_views(views, [str(i) for i in range(10)], (640, 480), pattern, model="fishy")
    with pytest.raises(CalibrationError, match="cannot fix 'k4' with the plumb_bob model"):
        calibrate_from_views(views, [str(i) for i in range(10)], (640, 480), pattern, fix=["k4"])


def test_fewer_than_three_views_is_a_clear_error_naming_the_images():
    pattern, views = _views_from_true_camera(2, 1)
    with pytest.raises(CalibrationError) as exc:
        calibrate_from_views([*views, None, None], ["a.png", "b.png", "c.png", "d.png"], (640, 480), pattern)
    msg = str(exc.value)
    assert "found in 2 of 4 images" in msg and "no pattern in c.png, d.png" in msg
    blank = np.full((480, 640), 200, np.uint8)
    with pytest.raises(CalibrationError, match="found in 0 of 3"):
        calibrate_intrinsics([blank] * 3, ["x", "y", "z"], pattern)


@pytest.mark.parametrize("spec, message", [
    ("chessboard:9x6", "bad pattern"),
    ("chessboard:9x6:0.025:0.01:DICT_4X4_50", "only COLSxROWS:SQUARE"),
    ("charuco:5x7:0.04", "needs :MARKER:DICT"),
    ("charuco:5x7:0.04:0.05:DICT_4X4_50", "marker side must be > 0 and below"),
    ("charuco:5x7:0.04:0.02:DICT_NOPE", "unknown marker dictionary"),
    ("circles:4x11:0.02", "bad pattern"),
    ("chessboard:1x6:0.02", "at least 2x2"),
])
def test_bad_pattern_specs_say_what_the_syntax_is(spec, message):
    with pytest.raises(InputError, match=message):
        CalibrationPattern.parse(spec)


def test_pattern_specs_follow_opencv_sizes():
    cb = CalibrationPattern.parse("chessboard:9x6:0.025")
    assert (cb.cols, cb.rows, cb.square) == (9, 6, 0.025) and cb.object_points().shape == (54, 3)
    ch = CalibrationPattern.parse("charuco:5x7:0.04:0.02:DICT_6X6_250")
    assert ch.board().getChessboardSize() == (5, 7) and ch.object_points().shape == (24, 3)
    assert ch.spec == "charuco:5x7:0.04:0.02:DICT_6X6_250"


# ------------------------------------------------------------------------------------------ hand-eye
X_TRUE = make_transform(rpy_to_matrix(np.radians([150.0, 0.0, -90.0])), [0.5, 0.0, -0.05])
T_WORLD_TARGET = make_transform(rpy_to_matrix([0.0, 0.0, 0.3]), [1.2, 0.3, 0.0])


def _perturb(T, rng, rot_deg, trans_m):
    R = cv2.Rodrigues(rng.normal(0, np.radians(rot_deg), 3))[0]
    return make_transform(R @ T[:3, :3], T[:3, 3] + rng.normal(0, trans_m, 3))


def hand_eye_data(n, seed, rot_deg=0.0, trans_m=0.0, tracked=False):
    rng = np.random.default_rng(seed)
    T_wb, T_ct, T_wt = [], [], []
    for _ in range(n):
        T_b = make_transform(rpy_to_matrix([*rng.uniform(-0.4, 0.4, 2), rng.uniform(-np.pi, np.pi)]),
                             [1.0, 0.3, 1.0] + rng.uniform(-0.3, 0.3, 3))
        T_t = make_transform(rpy_to_matrix(rng.uniform(-0.2, 0.2, 3)), [1.2, 0.3, 0.0] + rng.uniform(-0.2, 0.2, 3)) \
            if tracked else T_WORLD_TARGET
        T_c = invert(X_TRUE) @ invert(T_b) @ T_t
        T_wb.append(_perturb(T_b, rng, rot_deg, trans_m))
        T_ct.append(_perturb(T_c, rng, rot_deg, trans_m))
        T_wt.append(_perturb(T_t, rng, rot_deg, trans_m))
    return T_wb, T_ct, (T_wt if tracked else None)


@settings(max_examples=5, deadline=None)
@given(st.integers(0, 2**31))
def test_hand_eye_is_exact_without_noise_for_every_method(seed):
    """AX = XB on exact pose pairs: all five calibrateHandEye methods, Shah and Li within 1e-8."""
    T_wb, T_ct, _ = hand_eye_data(12, seed)
    res = calibrate_hand_eye(T_wb, T_ct)
    assert set(res.solutions) == set(HAND_EYE_METHODS) | set(ROBOT_WORLD_METHODS)
    for name, X in res.solutions.items():
        assert np.abs(X - X_TRUE).max() < 1e-8, name
    assert res.spread_mm < 1e-8 and res.residuals[res.method]["trans_mm_max"] < 1e-6
    np.testing.assert_allclose(res.T_world_target, T_WORLD_TARGET, atol=1e-8)


def test_hand_eye_with_1mm_01deg_noise_is_within_2mm_02deg():
    T_wb, T_ct, _ = hand_eye_data(40, 7, rot_deg=0.1, trans_m=0.001)
    res = calibrate_hand_eye(T_wb, T_ct)
    rot, trans = transform_difference(res.T_body_cam, X_TRUE)
    assert rot < 0.2 and trans < 2.0, (res.method, rot, trans)
    diffs = [transform_difference(res.T_body_cam, S) for S in res.solutions.values()]
    assert res.spread_deg == max(d[0] for d in diffs) and res.spread_mm == max(d[1] for d in diffs)
    # every method lands near the truth; the chosen one (lowest AX = XB residual) is within the bound
    for name in res.solutions:
        r, t = transform_difference(res.solutions[name], X_TRUE)
        assert r < 0.3 and t < 12.0, name


def test_tracked_target_direct_and_hand_eye_agree():
    """Target carried and tracked by mocap: the direct two-step estimate and hand-eye both recover X."""
    T_wb, T_ct, T_wt = hand_eye_data(30, 9, rot_deg=0.1, trans_m=0.001, tracked=True)
    res = calibrate_hand_eye(T_wb, T_ct, T_world_target=T_wt)
    assert res.tracked_target and res.method == "direct"
    rot, trans = transform_difference(res.T_body_cam, X_TRUE)
    assert rot < 0.2 and trans < 2.0
    # hand-eye as a cross-check: three noisy poses enter each pair, so it is looser than direct
    best = min(HAND_EYE_METHODS, key=lambda k: res.residuals[k]["trans_mm_rms"])
    rot, trans = transform_difference(res.solutions[best], X_TRUE)
    assert rot < 0.3 and trans < 4.0, best
    exact = calibrate_hand_eye(*hand_eye_data(10, 1, tracked=True)[:2], T_world_target=hand_eye_data(10, 1, tracked=True)[2],
                               method="direct")
    assert np.abs(exact.T_body_cam - X_TRUE).max() < 1e-9


def test_low_rotation_views_are_filtered_and_too_few_is_an_error():
    T_wb, T_ct, _ = hand_eye_data(10, 3)
    # 20 copies of the first pose with tiny rotations: they add no usable pairs
    rng = np.random.default_rng(0)
    extra_b = [_perturb(T_wb[0], rng, 0.5, 0.01) for _ in range(20)]
    extra_c = [invert(X_TRUE) @ invert(T) @ T_WORLD_TARGET for T in extra_b]
    res = calibrate_hand_eye(T_wb + extra_b, T_ct + extra_c, min_rotation_deg=5.0)
    assert res.n_views == 30 and res.n_used <= 10
    assert np.abs(res.T_body_cam - X_TRUE).max() < 1e-8
    with pytest.raises(CalibrationError, match="only 1 of 21 views differ by >= 5 deg"):
        calibrate_hand_eye(T_wb[:1] + extra_b, T_ct[:1] + extra_c)


# ------------------------------------------------------------------------------------------ check
def test_check_mode_passes_within_and_fails_beyond_tolerance_with_junit_xml():
    tol = parse_tolerances(["rot_deg=0.5,trans_mm=5", "reproj_px=0.5"])
    T_wb, T_ct, _ = hand_eye_data(12, 2)
    res = calibrate_hand_eye(T_wb, T_ct)
    good = check_extrinsics(X_TRUE, res, "flight1.mcap", tol)
    moved = X_TRUE.copy()
    moved[:3, 3] += [0.008, 0.0, 0.0]
    bad = check_extrinsics(moved, res, "flight2.mcap", tol)
    assert all(i.passed for i in good) and [i.passed for i in bad] == [True, False]
    report = CheckReport("extrinsics", good + bad, [("flight3.mcap", "no images")])
    assert not report.passed and report.n_failed == 1
    root = ET.fromstring(report.to_junit_xml())
    suite = root.find("testsuite")
    assert suite.get("tests") == "5" and suite.get("failures") == "1" and suite.get("errors") == "1"
    failure = [tc for tc in suite.iter("testcase") if tc.find("failure") is not None]
    assert failure[0].get("classname") == "calib.extrinsics.flight2.mcap"
    assert "8" in failure[0].find("failure").get("message")
    assert report.to_dict()["n_failed"] == 1


def test_intrinsics_check_detects_a_drifted_focal_length():
    pattern, views = _views_from_true_camera(6, 5)
    res = calibrate_from_views(views, [str(i) for i in range(6)], (640, 480), pattern)
    tol = parse_tolerances(["reproj_px=0.3"])
    assert all(i.passed for i in check_intrinsics(TRUE_CAM, res, "set1", tol))
    drifted = PinholeCamera(TRUE_CAM.K * np.array([[1.02, 1, 1], [1, 1.02, 1], [1, 1, 1]]), TRUE_CAM.distortion, 640, 480)
    items = {i.case: i for i in check_intrinsics(drifted, res, "set1", tol)}
    assert not items["fx"].passed and not items["fy"].passed and items["cx"].passed
    # a changed lens distortion shows in the reprojection with the stored camera
    d = TRUE_CAM.distortion.copy()
    d[0] = -0.1
    items = {i.case: i for i in check_intrinsics(PinholeCamera(TRUE_CAM.K, d, 640, 480), res, "set1", tol)}
    assert not items["reprojection_rms_with_stored"].passed, items["reprojection_rms_with_stored"]


def test_extrinsics_yaml_round_trip_and_bad_files():
    T_wb, T_ct, _ = hand_eye_data(8, 4)
    res = calibrate_hand_eye(T_wb, T_ct)
    np.testing.assert_allclose(extrinsics_from_yaml(extrinsics_to_yaml(res), "e.yaml"), res.T_body_cam, atol=1e-15)
    with pytest.raises(InputError, match=r"e.yaml: T_body_cam is 3x4, expected 4x4"):
        extrinsics_from_yaml("T_body_cam: [[1,0,0,0],[0,1,0,0],[0,0,1,0]]\n", "e.yaml")
    with pytest.raises(InputError, match="e.yaml: T_body_cam is not a rigid transform"):
        extrinsics_from_yaml("T_body_cam: [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n", "e.yaml")
    with pytest.raises(InputError, match="e.yaml: no T_body_cam"):
        extrinsics_from_yaml("foo: 1\n", "e.yaml")
    with pytest.raises(InputError, match="--tolerance: speed: unknown key"):  # named by uamtool.config
        parse_tolerances(["speed=3"])


# ------------------------------------------------------------------------------------------ the calib command
def _calib(*args):
    from typer.testing import CliRunner

    from uamtool.cli import app

    return CliRunner().invoke(app, ["calib", *map(str, args)])


@pytest.fixture(scope="module")
def board_folder(tmp_path_factory):
    """Eight rendered views of a 9x6 chessboard as PNG files."""
    folder = tmp_path_factory.mktemp("views")
    imgs, _ = board_views(CalibrationPattern.parse("chessboard:9x6:0.025"), 8, seed=11)
    for k, img in enumerate(imgs):
        cv2.imwrite(str(folder / f"view-{k:02d}.png"), img)
    return folder


def test_calib_intrinsics_skips_a_corrupt_file_and_a_blank_image_and_gives_the_same_result(board_folder, tmp_path):
    import json
    import shutil

    mixed = tmp_path / "mixed"
    shutil.copytree(board_folder, mixed)
    (mixed / "view-03b.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")  # a corrupt file among the views
    cv2.imwrite(str(mixed / "view-05b.png"), np.full((480, 640), 128, np.uint8))  # a blank image
    args = ["--pattern", "chessboard:9x6:0.025", "--fix", "k3", "--json"]
    clean = _calib("intrinsics", board_folder, *args)
    res = _calib("intrinsics", mixed, *args)
    assert clean.exit_code == 0 and res.exit_code == 0, res.output
    a, b = json.loads(clean.stdout), json.loads(res.stdout)
    assert {s["image"]: s["reason"] for s in b["skipped"]} == {
        str(mixed / "view-03b.png"): "cannot read the image (not an image file, or a format OpenCV cannot decode)",
        str(mixed / "view-05b.png"): "no pattern found"}
    assert a["skipped"] == [] and b["n_used"] == a["n_used"] == 8
    assert b["camera"] == a["camera"] and b["parameters"] == a["parameters"]  # the same result, to the bit
    for name in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"):
        assert 0 < b["parameters"][name]["std"] < 1e3, name
    assert b["parameters"]["k3"] == {"value": 0.0, "std": 0.0}
    text = _calib("intrinsics", mixed, *args[:-1])
    assert text.exit_code == 0
    assert "skipped 2 input(s):" in text.stdout and f"{mixed / 'view-05b.png'}: no pattern found" in text.stdout
    assert re.search(r"fx += +[\d.]+ \u00b1 [\d.]+ px", text.stdout) and re.search(r"k3 += +0 fixed", text.stdout)


def test_calib_intrinsics_strict_makes_a_skipped_image_an_error(board_folder, tmp_path):
    import shutil

    blank_only = tmp_path / "blank"
    shutil.copytree(board_folder, blank_only)
    cv2.imwrite(str(blank_only / "view-05b.png"), np.full((480, 640), 128, np.uint8))
    res = _calib("intrinsics", blank_only, "--pattern", "chessboard:9x6:0.025", "--strict")
    assert res.exit_code == 1 and "view-05b.png: no chessboard:9x6:0.025 pattern found (--strict)" in res.stderr
    corrupt = tmp_path / "corrupt"
    shutil.copytree(board_folder, corrupt)
    (corrupt / "view-03b.png").write_bytes(b"not an image")
    res = _calib("intrinsics", corrupt, "--pattern", "chessboard:9x6:0.025", "--strict")
    assert res.exit_code == 2 and "view-03b.png: cannot read the image" in res.stderr and res.stdout == ""


def test_calib_intrinsics_k3_from_three_views_warns_and_names_the_fix(board_folder):
    import json

    three = sorted(board_folder.glob("*.png"))[:3]
    res = _calib("intrinsics", *three, "--pattern", "chessboard:9x6:0.025", "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    k3 = doc["parameters"]["k3"]
    assert abs(k3["value"]) < 4 * k3["std"]  # the truth (0) is inside the stated uncertainty
    assert any(w.startswith("k3 = ") and "use --fix k3" in w for w in doc["warnings"]), doc["warnings"]
    text = _calib("intrinsics", *three, "--pattern", "chessboard:9x6:0.025")
    assert re.search(r"^warning: k3 = .* \u00b1 .*: too few or too similar views .*use --fix k3$", text.stdout, re.M)
    fixed = json.loads(_calib("intrinsics", *three, "--pattern", "chessboard:9x6:0.025", "--fix", "k3",
                              "--json").stdout)
    assert not any(w.startswith("k3") for w in fixed["warnings"])


def test_calib_intrinsics_model_and_fix_options(board_folder):
    import json

    base = ["intrinsics", board_folder, "--pattern", "chessboard:9x6:0.025", "--json"]
    comma = json.loads(_calib(*base, "--fix", "k3,tangential").stdout)
    repeated = json.loads(_calib(*base, "--fix", "k3", "--fix", "tangential").stdout)
    assert comma["parameters"] == repeated["parameters"] and comma["fixed"] == ["k3", "tangential"]
    assert comma["parameters"]["p1"] == comma["parameters"]["p2"] == {"value": 0.0, "std": 0.0}
    rational = json.loads(_calib(*base, "--model", "rational", "--fix", "k3,k4,k5,k6").stdout)
    assert rational["model"] == "rational" and len(rational["camera"]["distortion"]) == 8
    res = _calib(*base, "--model", "fisheye", "--fix", "tangential")
    assert res.exit_code == 1 and res.stdout == ""
    assert res.stderr.strip().splitlines() == ["uamtool: error: cannot fix 'tangential' with the fisheye model "
                                               "(fixable: k1, k2, k3, k4, principal_point)"]
    res = _calib(*base, "--model", "kannala")
    assert res.exit_code == 1 and "unknown distortion model 'kannala' (use one of: plumb_bob, rational, fisheye)" \
        in res.stderr
    res = _calib(*base, "--fix", "k9")
    assert res.exit_code == 1 and "cannot fix 'k9'" in res.stderr


def test_hand_eye_reports_the_residual_of_each_pose_pair_and_the_spread_of_each_method():
    """Exact data with one view's mocap pose moved by 5 mm: the pairs with the largest residual are those
    of that view, every other pair stays small; each method's distance from the chosen solution is given."""
    T_wb, T_ct, _ = hand_eye_data(10, 3)
    bad = 4
    T_wb[bad] = make_transform(T_wb[bad][:3, :3], T_wb[bad][:3, 3] + [0.005, 0.0, 0.0])
    res = calibrate_hand_eye(T_wb, T_ct)
    assert len(res.pairs) == res.n_pairs == res.n_used * (res.n_used - 1) // 2
    assert {(i, j) for i, j, _, _ in res.pairs} == {(i, j) for i in range(10) for j in range(i + 1, 10)}
    worst = res.worst_pairs(res.n_used - 1)
    assert all(bad in (i, j) for i, j, _, _ in worst), worst
    # each pair's residual from its definition: A X against X B for that pair (independent of ax_xb_residuals)
    X = res.T_body_cam
    for i, j, rot, trans in res.pairs:
        A = invert(T_wb[i]) @ T_wb[j]
        B = T_ct[i] @ invert(T_ct[j])
        D = invert(A @ X) @ (X @ B)
        assert rot == pytest.approx(np.degrees(np.linalg.norm(cv2.Rodrigues(D[:3, :3])[0])), abs=1e-6)
        assert trans == pytest.approx(1000 * np.linalg.norm((A @ X)[:3, 3] - (X @ B)[:3, 3]), abs=1e-6)
    assert res.method_spread[res.method] == (0.0, 0.0)
    assert set(res.method_spread) == set(res.solutions)
    assert res.spread_mm == max(m for _, m in res.method_spread.values()) > 0
    doc = res.to_dict()
    assert len(doc["pairs"]) == res.n_pairs and set(doc["method_spread"]) == set(res.solutions)
