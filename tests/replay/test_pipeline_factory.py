"""The one pipeline factory both drivers use, replay's change of camera model mid-log, and a carried object."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from uamtool.errors import InputError
from uamtool.geometry import invert, make_transform, rpy_to_matrix
from uamtool.pipeline import CarriedObject, FrameInputs, Pipeline, build_estimator, build_pipeline, measure
from uamtool.sim.scenario import load_scenario
from uamtool.vision import MarkerDetections, MultiObjectEstimator, ObjectModel, ObjectPoseEstimator, PinholeCamera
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


def _plug_frame():
    """The plug scenario's first frame with the base's and the bar's noise-free corners in one detections object."""
    sc = load_scenario("plug")
    model = sc.model()
    desc = model.description
    ic = sc.initial_conditions(model)
    cam = PinholeCamera.from_description(desc.camera)
    base = ObjectModel.from_description(desc.objects[sc.object])
    carried = CarriedObject.from_description(desc.objects, sc.carried)
    T_wb = make_transform(rpy_to_matrix(ic.state.rpy), ic.state.position)
    T_cw = invert(T_wb @ model.T_body_cam)
    parts = [project_marker_corners(cam, base, T_cw @ ic.T_world_obj),
             project_marker_corners(cam, carried.model, T_cw @ model.end_effector_pose(ic.state) @ carried.T_ee_obj)]
    det = MarkerDetections(np.concatenate([p.ids for p in parts]), np.concatenate([p.corners for p in parts]))
    return sc, model, cam, base, carried, FrameInputs(0.1, T_wb, ic.state.q, np.zeros(3), detections=det)


def test_a_carried_object_gives_a_two_object_estimator_kept_by_a_new_camera_model() -> None:
    sc, model, cam, base, carried, inputs = _plug_frame()
    config = sc.controller_config("4")
    assert config.relative  # plug.toml's [mission] relative = true
    pipeline = build_pipeline(model, base, config, cam, carried=carried)
    assert isinstance(pipeline.estimator, MultiObjectEstimator) and pipeline.estimator.names == ["base", "target"]
    assert pipeline.relative and pipeline.carried is carried
    res = pipeline.step(inputs)
    assert res.error_source == "relative" and res.T_world_carried is not None
    other = pipeline.with_camera(cam, T_body_cam=model.T_body_cam)
    assert other.carried is carried and other.relative and other.controller is pipeline.controller
    assert isinstance(other.estimator, MultiObjectEstimator) and other.estimator.names == ["base", "target"]
    # without the carried object the same config keeps the kinematic error
    alone = build_pipeline(model, base, config, cam).step(inputs)
    assert alone.error_source == "kinematic" and alone.carried_pose is None
    with pytest.raises(InputError, match="needs an estimator of both objects"):
        Pipeline(model, ObjectPoseEstimator(cam, base), pipeline.controller, carried=carried)


def test_a_measurement_made_elsewhere_steps_as_the_pipeline_s_own_with_a_carried_object() -> None:
    """What a replay worker does: measure() with its own build_estimator, pickled, then step()."""
    sc, model, cam, base, carried, inputs = _plug_frame()
    config = sc.controller_config("4")
    m = pickle.loads(pickle.dumps(measure(build_estimator(base, cam, carried=carried.model),
                                          detections=inputs.detections)))
    here = build_pipeline(model, base, config, cam, carried=carried).step(inputs)
    there = build_pipeline(model, base, config, cam, carried=carried).step(inputs, m)
    np.testing.assert_array_equal(here.command, there.command)
    assert here.row("4")["error_source"] == there.row("4")["error_source"] == "relative"
