"""The pipeline's tracking gate: an ambiguous single-frame pose is used only when it agrees with the tracked one."""

from __future__ import annotations

import numpy as np

from uamtool.control import Controller, ControllerConfig
from uamtool.geometry import make_transform, rotx, rotz
from uamtool.model import UamModel
from uamtool.pipeline import Pipeline
from uamtool.vision import ObjectModel, ObjectPoseEstimator, PinholeCamera
from uamtool.vision.pose import PoseEstimate


def pipeline() -> Pipeline:
    model = UamModel.default()
    desc = model.description
    est = ObjectPoseEstimator(PinholeCamera.from_description(desc.camera), ObjectModel.from_description(desc.objects["target"]))
    return Pipeline(model, est, Controller(model, ControllerConfig.section6(stack=1)))


def test_ambiguous_pose_is_taken_only_near_the_last_trusted_one_and_only_while_it_is_recent():
    p = pipeline()
    T_cam = np.eye(4)
    T_obj = make_transform(rotz(0.3), [0.1, 0.2, 1.0])
    assert p._accept(0.0, PoseEstimate(False, "ambiguous", T_obj), T_cam) is None  # nothing tracked yet
    assert p._accept(0.0, PoseEstimate(True, "", T_obj), T_cam) is not None
    near = make_transform(rotz(0.3) @ rotx(np.radians(2.0)), [0.12, 0.2, 1.0])
    far = make_transform(rotz(0.3) @ rotx(np.radians(20.0)), [0.1, 0.2, 1.0])  # the mirror IPPE solution
    np.testing.assert_allclose(p._accept(0.04, PoseEstimate(False, "ambiguous", near), T_cam), near)
    assert p._accept(0.08, PoseEstimate(False, "ambiguous", far), T_cam) is None
    assert p._accept(0.12, PoseEstimate(False, "inconsistent_markers", near), T_cam) is not None
    assert p._accept(0.16, PoseEstimate(False, "high_reprojection_error", near), T_cam) is None
    assert p._accept(5.0, PoseEstimate(False, "ambiguous", near), T_cam) is None  # the track is too old
