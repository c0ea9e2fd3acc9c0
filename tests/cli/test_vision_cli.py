"""The vision and calibration commands, end to end (typer CliRunner): outputs, exit codes, bad input."""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from uamtool.cli import app
from uamtool.geometry import make_transform, rotation_angle
from uamtool.vision import PinholeCamera

from vision.bagdata import TOPICS, TRACKED, X_TRUE, write_calibration_log

LAYOUT = """name = "plate"
dictionary = "DICT_4X4_50"
markers = [
  { id = 0, size = 0.08, translation = [-0.1, 0.1, 0.0] },
  { id = 1, size = 0.08, translation = [0.1, 0.1, 0.0] },
  { id = 2, size = 0.08, translation = [0.1, -0.1, 0.0] },
  { id = 3, size = 0.08, translation = [-0.1, -0.1, 0.0] },
]
"""


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _close(T, T_ref, deg, mm):
    d_rot = np.degrees(rotation_angle(T[:3, :3].T @ T_ref[:3, :3]))
    d_mm = 1000 * np.linalg.norm(T[:3, 3] - T_ref[:3, 3])
    return d_rot < deg and d_mm < mm, (d_rot, d_mm)


@pytest.fixture(scope="module")
def calib_logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("logs")
    logs = {}
    for name, kw in {"board": {}, "markers": {"target": "markers"}, "tracked": {"tracked": True},
                     "short": {"n": 2}}.items():
        logs[name] = root / name
        write_calibration_log(logs[name], **kw)
    (root / "topics.toml").write_text(TOPICS)
    (root / "tracked.toml").write_text(TRACKED)
    (root / "plate.toml").write_text(LAYOUT)
    return root, logs


# ------------------------------------------------------------------------------------------ detect
def test_detect_prints_ids_and_corners_as_json(external):
    img = external / "opencv_contrib_aruco" / "singlemarkersoriginal.jpg"
    res = run("detect", img, "--dict", "DICT_6X6_250", "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    markers = doc["images"][0]["markers"]
    assert sorted(m["id"] for m in markers) == [23, 40, 62, 98, 124, 203]
    m40 = next(m for m in markers if m["id"] == 40)
    assert np.abs(np.array(m40["corners"]) - [[359, 310], [404, 310], [410, 350], [362, 350]]).max() <= 1.0


def test_detect_with_a_custom_dictionary_file(external):
    d = external / "opencv_contrib_aruco"
    res = run("detect", d / "gboriginal.png", "--dict-file", d / "tutorial_dict.yml")
    assert res.exit_code == 0 and "35 marker(s)" in res.stdout


def test_detect_unreadable_image_names_the_file_and_prints_nothing(tmp_path):
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), np.full((50, 50), 255, np.uint8))
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not a png")
    res = run("detect", good, bad, "--json")
    assert res.exit_code == 2 and res.stdout == ""
    assert res.stderr.strip() == f"uamtool: error: {bad}: cannot read the image (not an image file, or a format " \
                                 "OpenCV cannot decode)"
    res = run("detect", good, "--dict", "DICT_NOPE")
    assert res.exit_code == 2 and "unknown marker dictionary" in res.stderr


# ------------------------------------------------------------------------------------------ intrinsics
def test_calib_intrinsics_on_left_images_writes_camera_info(external, tmp_path):
    out = tmp_path / "camera.yaml"
    res = run("calib", "intrinsics", external / "visp" / "intrinsic" / "data-chessboard",
              "--pattern", "chessboard:7x6:1", "--out", out, "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    cam = PinholeCamera.from_yaml(out.read_text(), str(out))
    assert abs(cam.fx - 534.07) < 1.0 and abs(cam.cy - 232.95) < 1.5
    assert doc["camera"]["fx"] == pytest.approx(cam.fx) and doc["n_used"] >= 9
    assert len([v for v in doc["views"] if not v["found"]]) == 13 - doc["n_used"]


def test_calib_intrinsics_without_the_pattern_fails_without_output(external, tmp_path):
    out = tmp_path / "camera.yaml"
    res = run("calib", "intrinsics", external / "visp" / "intrinsic" / "data-chessboard",
              "--pattern", "chessboard:5x5:1", "--out", out)
    assert res.exit_code == 1 and "found in 0 of 13 images" in res.stderr and not out.exists()
    assert list(tmp_path.iterdir()) == []
    res = run("calib", "intrinsics", tmp_path, "--pattern", "chessboard:9x6")
    assert res.exit_code == 2 and "bad pattern 'chessboard:9x6'" in res.stderr


def test_calib_intrinsics_fewer_than_three_views_is_an_error(external, tmp_path):
    files = sorted((external / "visp" / "intrinsic" / "data-chessboard").glob("*.jpg"))[:2]
    out = tmp_path / "c.yaml"
    res = run("calib", "intrinsics", *files, "--pattern", "chessboard:7x6:1", "--out", out)
    assert res.exit_code == 1 and "need at least 3 views" in res.stderr and not out.exists()


# ------------------------------------------------------------------------------------------ extrinsics
@pytest.mark.parametrize("log, target", [("board", ["--pattern", "chessboard:9x6:0.025"]),
                                         ("markers", ["--object", "plate.toml"])])
def test_calib_extrinsics_recovers_T_body_cam_from_a_synthetic_bag(calib_logs, log, target):
    root, logs = calib_logs
    out = root / f"extr-{log}.yaml"
    target = [root / t if t.endswith(".toml") else t for t in target]
    res = run("calib", "extrinsics", logs[log], "--topics", root / "topics.toml", *target, "--out", out, "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    T = np.array(doc["T_body_cam"])
    ok, err = _close(T, X_TRUE, 0.2, 2.0)
    assert ok, err
    assert set(doc["solutions"]) >= {"tsai", "park", "horaud", "andreff", "daniilidis", "shah", "li"}
    assert doc["log"]["frames_used"] == 12 and doc["n_used"] >= 3
    from uamtool.vision.calibration import extrinsics_from_yaml

    np.testing.assert_allclose(extrinsics_from_yaml(out.read_text(), str(out)), T, atol=1e-8)


def test_calib_extrinsics_with_a_mocap_tracked_target_uses_the_direct_method(calib_logs):
    root, logs = calib_logs
    res = run("calib", "extrinsics", logs["tracked"], "--topics", root / "tracked.toml", "--pattern",
              "chessboard:9x6:0.025", "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["method"] == "direct" and doc["tracked_target"]
    assert _close(np.array(doc["T_body_cam"]), X_TRUE, 0.2, 2.0)[0]


def test_calib_extrinsics_with_two_views_fails_and_writes_nothing(calib_logs):
    root, logs = calib_logs
    out = root / "never.yaml"
    res = run("calib", "extrinsics", logs["short"], "--topics", root / "topics.toml", "--pattern",
              "chessboard:9x6:0.025", "--out", out)
    assert res.exit_code == 1 and str(logs["short"]) in res.stderr and "need at least 3" in res.stderr
    assert not out.exists()
    res = run("calib", "extrinsics", logs["board"], "--topics", root / "topics.toml")
    assert res.exit_code == 2 and "exactly one target" in res.stderr


# ------------------------------------------------------------------------------------------ check
def _write_extrinsics(path, T):
    rows = "\n".join(f"  - [{', '.join(repr(float(v)) for v in r)}]" for r in T)
    path.write_text(f"T_body_cam:\n{rows}\n")


def test_calib_check_passes_and_fails_with_junit_and_json_results(calib_logs):
    root, logs = calib_logs
    good = root / "good.yaml"
    _write_extrinsics(good, X_TRUE)
    junit, result = root / "check.xml", root / "check.json"
    common = ["--topics", root / "topics.toml", "--pattern", "chessboard:9x6:0.025",
              "--tolerance", "rot_deg=0.5,trans_mm=3", "--junit", junit, "--result", result]
    res = run("calib", "check", logs["board"], "--expected", good, *common)
    assert res.exit_code == 0, res.output
    assert json.loads(result.read_text())["passed"] is True
    moved = root / "moved.yaml"
    _write_extrinsics(moved, X_TRUE @ make_transform(np.eye(3), [0.0, 0.006, 0.0]))
    res = run("calib", "check", logs["board"], logs["short"], "--expected", moved, *common)
    assert res.exit_code == 3 and "out of tolerance" in res.stderr
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite.get("failures") == "1" and suite.get("errors") == "1"
    failed = [tc.get("name") for tc in suite.iter("testcase") if tc.find("failure") is not None]
    assert failed == ["T_body_cam_translation"]
    doc = json.loads(result.read_text())
    assert doc["passed"] is False and doc["errors"][0]["source"] == str(logs["short"])


def test_calib_check_with_a_wrong_size_matrix_fails_clearly_without_result_files(calib_logs, external):
    root, logs = calib_logs
    bad = root / "bad_extrinsics.yaml"
    bad.write_text("T_body_cam:\n  - [1, 0, 0]\n  - [0, 1, 0]\n  - [0, 0, 1]\n")
    junit = root / "none.xml"
    res = run("calib", "check", logs["board"], "--expected", bad, "--pattern", "chessboard:9x6:0.025",
              "--topics", root / "topics.toml", "--junit", junit)
    assert res.exit_code == 2 and res.stderr.strip() == f"uamtool: error: {bad}: T_body_cam is 3x3, expected 4x4"
    assert not junit.exists()
    cam = root / "bad_camera.yaml"
    cam.write_text("image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 2\n  cols: 3\n"
                   "  data: [534, 0, 341, 0, 534, 232]\n")
    res = run("calib", "check", external / "visp" / "intrinsic" / "data-chessboard", "--expected", cam,
              "--pattern", "chessboard:7x6:1", "--junit", junit)
    assert res.exit_code == 2 and f"{cam}: camera_matrix is 2x3, expected 3x3" in res.stderr
    assert not junit.exists()


def test_calib_check_intrinsics_against_the_published_values(external, tmp_path):
    stored = tmp_path / "left.yaml"
    K = np.array([[534.07088364, 0, 341.53407554], [0, 534.11914595, 232.94565259], [0, 0, 1]])
    stored.write_text(PinholeCamera(K, [-0.29297164, 0.10770696, 0.00131038, -3.11e-05, 0.0434798], 640, 480).to_yaml())
    images = external / "visp" / "intrinsic" / "data-chessboard"
    res = run("calib", "check", images, "--expected", stored, "--pattern", "chessboard:7x6:1",
              "--tolerance", "reproj_px=0.3,f_px=1,c_px=1.5", "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["n_items"] == 5
    shutil.copy(stored, tmp_path / "copy.yaml")
    res = run("calib", "check", images, "--expected", tmp_path / "copy.yaml", "--pattern", "chessboard:7x6:1",
              "--tolerance", "f_px=0.01")
    assert res.exit_code == 3 and "FAIL" in res.stdout


def test_calib_intrinsics_from_the_image_topic_of_a_log(calib_logs):
    """A log's image topic is a source of views too (its CameraInfo is not needed)."""
    root, logs = calib_logs
    res = run("calib", "intrinsics", logs["board"], "--topics", root / "topics.toml", "--pattern",
              "chessboard:9x6:0.025", "--fix", "k3", "--json")
    assert res.exit_code == 0, res.output
    cam = json.loads(res.stdout)["camera"]
    assert abs(cam["fx"] - 525) < 3 and abs(cam["cx"] - 319.5) < 3 and abs(cam["cy"] - 239.5) < 3


def test_calib_intrinsics_unreadable_image_names_it_and_writes_nothing(external, tmp_path):
    files = sorted((external / "visp" / "intrinsic" / "data-chessboard").glob("*.jpg"))[:4]
    broken = tmp_path / "chessboard-99.jpg"
    broken.write_bytes(b"\xff\xd8\xff\xe0 truncated")
    out = tmp_path / "out" / "camera.yaml"
    res = run("calib", "intrinsics", *files, broken, "--pattern", "chessboard:7x6:1", "--out", out, "--json",
              "--strict")  # without --strict an unreadable image is skipped and listed
    assert res.exit_code == 2 and res.stdout == "" and str(broken) in res.stderr
    assert not out.exists()


def test_calib_extrinsics_with_a_bad_camera_yaml_fails_before_reading_the_log(calib_logs):
    root, logs = calib_logs
    cam = root / "cam_bad.yaml"
    cam.write_text("camera_matrix:\n  rows: 3\n  cols: 3\n  data: [525, 0, 319.5, 0, 525, 239.5]\n")
    res = run("calib", "extrinsics", logs["board"], "--topics", root / "topics.toml", "--pattern",
              "chessboard:9x6:0.025", "--camera", cam)
    assert res.exit_code == 2 and f"{cam}: camera_matrix says 3x3 but has 6 values" in res.stderr


def test_detect_with_camera_and_size_prints_each_marker_pose(tmp_path):
    from uamtool.geometry import rpy_to_matrix
    from uamtool.vision import ObjectModel
    from uamtool.vision.synthetic import render_markers

    from vision.helpers import CAMERA, pose_error

    model = ObjectModel.single_marker(7, 0.1)
    T = make_transform(rpy_to_matrix([np.pi + 0.5, 0.2, 0.4]), [0.05, -0.03, 0.6])
    img = tmp_path / "m.png"
    cv2.imwrite(str(img), render_markers(CAMERA, model, T))
    cam = tmp_path / "cam.yaml"
    cam.write_text(CAMERA.to_yaml())
    res = run("detect", img, "--camera", cam, "--size", 0.1, "--json")
    assert res.exit_code == 0, res.output
    m = json.loads(res.stdout)["images"][0]["markers"][0]
    assert m["id"] == 7 and m["pose_ok"]
    dt, dr = pose_error(T, np.array(m["T_cam_marker"]))
    assert dt < 0.005 and dr < 1.0
    res = run("detect", img, "--size", 0.1)
    assert res.exit_code == 2 and "both --camera and --size" in res.stderr
