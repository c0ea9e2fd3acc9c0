"""The one pipeline factory both drivers use, and replay's change of camera model mid-log."""

from __future__ import annotations

import numpy as np

from uamtool.geometry import invert, make_transform, rpy_to_matrix
from uamtool.pipeline import FrameInputs, build_pipeline
from uamtool.sim.scenario import load_scenario
from uamtool.vision import ObjectModel, PinholeCamera
from uamtool.vision.synthetic import project_marker_corners


def test_a_new_camera_model_keeps_the_controller_and_the_object_and_takes_its_extrinsics() -> None:
    sc = load_scenario("grasp")
    model = sc.model()
    ic = sc.initial_conditions(model)
    obj = ObjectModel.from_description(model.description.objects[sc.object])
    cam = PinholeCamera.from_description(model.description.camera)
    pipeline = build_pipeline(model, obj, sc.controller_config("4"), cam)
    np.testing.assert_array_equal(pipeline.T_body_cam, model.T_body_cam)  # the description's by default
    T_wb = make_transform(rpy_to_matrix(ic.state.rpy), ic.state.position)
    det = project_marker_corners(cam, obj, invert(T_wb @ model.T_body_cam) @ ic.T_world_obj)
    first = pipeline.step(FrameInputs(0.04, T_wb, ic.state.q, np.zeros(3), detections=det))
    assert first.vision_ok
    np.testing.assert_allclose(first.T_world_obj, ic.T_world_obj, atol=1e-6)  # noise-free corners

    K_half = np.array(cam.K, dtype=float)
    K_half[:2] /= 2.0  # the same camera binned 2x2
    half = PinholeCamera(K=K_half, distortion=np.zeros(5), width=cam.width // 2, height=cam.height // 2)
    other = pipeline.with_camera(half, T_body_cam=np.eye(4))
    assert other.controller is pipeline.controller and other.estimator.model is pipeline.estimator.model
    assert other.estimator.camera is half
    np.testing.assert_array_equal(other.T_body_cam, np.eye(4))
