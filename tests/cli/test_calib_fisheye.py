"""``uamtool calib intrinsics --model fisheye`` end to end: rendered views of a fisheye (equidistant) camera."""

from __future__ import annotations

import json
import re

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from uamtool.cli import app
from uamtool.geometry import make_transform, rpy_to_matrix
from uamtool.vision import PinholeCamera
from uamtool.vision.calibration import CalibrationPattern
from uamtool.vision.synthetic import render_planes

PATTERN = "chessboard:9x6:0.025"
TRUE = PinholeCamera(np.array([[330.0, 0.0, 321.0], [0.0, 328.0, 242.0], [0.0, 0.0, 1.0]]),
                     [0.05, -0.02, 0.005, -0.001], 640, 480, distortion_model="equidistant")


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def fisheye_views(tmp_path_factory):
    """Ten rendered PNG views of a 9x6 chessboard through the true fisheye camera, spread over the image."""
    folder = tmp_path_factory.mktemp("fisheye")
    pattern = CalibrationPattern.parse(PATTERN)
    tex, w, h, T_bt = pattern.texture()
    rng = np.random.default_rng(4)
    for k in range(10):
        R = rpy_to_matrix([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        t = np.array([rng.uniform(-0.12, 0.12), rng.uniform(-0.08, 0.08), rng.uniform(0.3, 0.4)]) - R @ T_bt[:3, 3]
        img = render_planes(TRUE, [(tex, w, h, make_transform(R, t) @ T_bt)], background=110, noise_sigma=1.0, rng=rng)
        cv2.imwrite(str(folder / f"fe-{k:02d}.png"), img)
    return folder


def test_calib_intrinsics_model_fisheye_recovers_the_camera_and_writes_equidistant_camera_info(fisheye_views, tmp_path):
    out = tmp_path / "fisheye.yaml"
    res = run("calib", "intrinsics", fisheye_views, "--pattern", PATTERN, "--model", "fisheye", "--out", out, "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["model"] == "fisheye" and doc["n_used"] >= 8 and doc["rms_px"] < 0.5
    assert list(doc["parameters"]) == ["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"]
    assert all(p["std"] is None for p in doc["parameters"].values())  # OpenCV gives none for fisheye
    assert any("no standard deviations" in w for w in doc["warnings"])
    cam = PinholeCamera.from_yaml(out.read_text(), str(out))
    assert cam.distortion_model == "equidistant" and "distortion_model: equidistant" in out.read_text()
    assert abs(cam.fx - 330) < 2 and abs(cam.fy - 328) < 2 and abs(cam.cx - 321) < 2 and abs(cam.cy - 242) < 2
    u, v = np.meshgrid(np.linspace(200, 440, 7), np.linspace(150, 330, 5))
    rays = TRUE.back_project(np.column_stack([u.ravel(), v.ravel()]))
    assert np.abs(cam.project(rays) - TRUE.project(rays)).max() < 1.5


def test_calib_intrinsics_model_fisheye_text_says_std_n_a_and_fix_holds_k4(fisheye_views):
    res = run("calib", "intrinsics", fisheye_views, "--pattern", PATTERN, "--model", "fisheye", "--fix", "k4")
    assert res.exit_code == 0, res.output
    assert "chessboard:9x6:0.025, fisheye, fixed: k4)" in res.stdout
    assert re.search(r"^  fx += +[\d.]+ std n/a px$", res.stdout, re.M), res.stdout
    assert re.search(r"^  k4 += +0 fixed$", res.stdout, re.M), res.stdout
    assert re.search(r"^warning: fisheye: OpenCV's fisheye calibration gives no standard deviations", res.stdout, re.M)
    bad = run("calib", "intrinsics", fisheye_views, "--pattern", PATTERN, "--model", "fisheye", "--fix", "aspect")
    assert bad.exit_code == 1 and bad.stdout == ""
    assert "cannot fix 'aspect' with the fisheye model (fixable: k1, k2, k3, k4, principal_point)" in bad.stderr
