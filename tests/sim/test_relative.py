"""The relative plug error of Section VII (docs/math.md S.4.5).

Fast tests feed the pipeline one frame of noise-free projected corners from a world with
calibration errors (camera extrinsics, joint offsets, a bar held off its nominal grasp) and compare
the controller's error with the relative error computed independently from the true poses. The
slow tests fly the plug scenario with a camera extrinsics error of 1.5 deg / 8 mm in all four
stacks, ideal and rendered vision, relative error on and off (one shared run per configuration),
and judge the plug by the simulator's true error (``true_e_p_norm``, ``true_e_o_deg``).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from uamtool.control import Controller
from uamtool.geometry import invert, make_transform, rotation_angle
from uamtool.model import UamState
from uamtool.pipeline import CarriedObject, FrameInputs, build_pipeline
from uamtool.sim.run import simulate
from uamtool.sim.scenario import load_scenario
from uamtool.vision import MarkerDetections, ObjectModel, PinholeCamera
from uamtool.vision.synthetic import project_marker_corners

#: 1.5 deg about one axis and 8 mm along one axis of the optical frame (the fault of the checks)
EXTRINSICS = {"translation": [0.008, 0.0, 0.0], "rpy_deg": [1.5, 0.0, 0.0]}
SCENARIO = load_scenario("plug")
MODEL = SCENARIO.model()
DESC = MODEL.description
CAMERA = PinholeCamera.from_description(DESC.camera)
BASE = ObjectModel.from_description(DESC.objects["base"])
CARRIED = CarriedObject.from_description(DESC.objects, "target")
T_BASE_GRASP = DESC.objects["base"].T_obj_grasp
T_BAR_GRASP = DESC.objects["target"].T_obj_grasp
T_BASE_BAR_GOAL = T_BASE_GRASP @ invert(T_BAR_GRASP)


def _error(T: np.ndarray, rpy_deg: list[float], translation: list[float]) -> np.ndarray:
    return T @ make_transform(Rotation.from_euler("ZYX", rpy_deg[::-1], degrees=True).as_matrix(), translation)


class World:
    """A frame of the plug with calibration errors: the true camera mount, the true joint angles,
    the bar's true grasp; and the measurements the pipeline gets."""

    def __init__(self, q_offset: np.ndarray, extrinsics: bool = True, slip: bool = True) -> None:
        ic = SCENARIO.initial_conditions(MODEL)
        self.T_world_base = ic.T_world_obj
        self.state = ic.state  # the true vehicle state, 41 cm from the goal
        self.q_offset = q_offset
        self.T_body_cam = MODEL.T_body_cam @ _error(np.eye(4), EXTRINSICS["rpy_deg"], EXTRINSICS["translation"]) \
            if extrinsics else MODEL.T_body_cam
        self.T_ee_bar = CARRIED.T_ee_obj @ (_error(np.eye(4), [0.8, -1.2, 2.0], [0.004, -0.006, 0.003])
                                            if slip else np.eye(4))

    def moved(self, dp: list[float], dq: np.ndarray) -> World:
        w = World.__new__(World)
        w.__dict__.update(self.__dict__)
        w.state = UamState(self.state.position + np.asarray(dp), self.state.rpy, self.state.q + dq)
        return w

    def T_world_bar(self) -> np.ndarray:
        return MODEL.end_effector_pose(self.state) @ self.T_ee_bar

    def inputs(self, t: float) -> FrameInputs:
        T_cam_world = invert(self.state.T_world_body @ self.T_body_cam)
        both = [project_marker_corners(CAMERA, BASE, T_cam_world @ self.T_world_base),
                project_marker_corners(CAMERA, CARRIED.model, T_cam_world @ self.T_world_bar())]
        assert [len(d) for d in both] == [2, 2]
        dets = MarkerDetections(np.concatenate([d.ids for d in both]), np.concatenate([d.corners for d in both]))
        return FrameInputs(t, self.state.T_world_body, self.state.q + self.q_offset, np.zeros(3), detections=dets)

    def relative_error(self) -> tuple[float, float]:
        """The bar's true pose in the true base frame against the goal: (m at the grasp point, deg)."""
        T = invert(self.T_world_base) @ self.T_world_bar()
        e_p = float(np.linalg.norm((T @ T_BAR_GRASP)[:3, 3] - T_BASE_GRASP[:3, 3]))
        return e_p, math.degrees(rotation_angle(T_BASE_BAR_GOAL[:3, :3].T @ T[:3, :3]))


def _pipeline(relative: bool):
    config = SCENARIO.controller_config("1").with_(pre_grasp_offset=0.0, relative=relative)  # target = the goal
    return build_pipeline(MODEL, BASE, config, CAMERA, carried=CARRIED)


OFFSETS = np.radians([0.8, -0.6, 0.5, -0.7, 0.4, 0.6])[:MODEL.dof]


def test_the_controllers_error_is_the_measured_relative_error_whatever_the_calibration() -> None:
    """Extrinsics 1.5 deg / 8 mm, joint offsets up to 0.8 deg, the bar 8 mm / 2.5 deg off its grasp:
    with the relative error the controller's e_p, e_o are the true relative error (noise-free
    corners); the kinematic path is off by centimetres."""
    world = World(OFFSETS)
    e_p, e_o = world.relative_error()
    assert e_p > 0.3 and e_o > 10.0  # the start of the plug scenario
    res = _pipeline(True).step(world.inputs(0.1))
    assert res.error_source == "relative" and res.carried_pose.ok and res.pose.ok
    assert res.output.e_p_norm == pytest.approx(e_p, abs=1e-7)
    assert res.output.e_o_deg == pytest.approx(e_o, abs=1e-5)
    row = res.row("1")
    assert row["error_source"] == "relative" and row["carried_vision_ok"] and row["carried_n_markers"] == 2
    kin = _pipeline(False).step(world.inputs(0.1))
    assert kin.error_source == "kinematic" and kin.T_world_carried is not None
    # the kinematic error vector is off by the calibration errors' centimetres
    p_ee = MODEL.end_effector_pose(UamState(world.state.position, world.state.rpy, world.state.q + OFFSETS))[:3, 3]
    e_true = (world.T_world_base @ T_BASE_GRASP)[:3, 3] - (world.T_world_bar() @ T_BAR_GRASP)[:3, 3]
    assert np.linalg.norm(kin.output.target_position - p_ee - e_true) > 0.01
    # the observed object's pose and the FoV point are the real measurement, not the effective pose
    np.testing.assert_allclose(res.T_world_obj, kin.T_world_obj, atol=1e-12)
    np.testing.assert_allclose(res.output.e_s_norm, kin.output.e_s_norm, atol=1e-12)


def test_the_error_moves_with_the_gripper_the_bar_rigidly_held() -> None:
    """The Jacobian maps through the gripper: with the effective base pose of one frame, the
    controller's error at a moved state is the true relative error there, exactly when only the
    extrinsics are off (they do not enter the kinematics), to first order with joint offsets."""
    dp, dq = [0.03, -0.02, -0.04], np.radians([3.0, -2.0, 4.0, -3.0, 2.0, 3.0])[:MODEL.dof]
    for q_offset, rtol in ((np.zeros(MODEL.dof), 1e-6), (OFFSETS, 0.05)):
        world = World(q_offset, slip=False)
        pipeline = _pipeline(True)
        res = pipeline.step(world.inputs(0.1))
        T_eff = pipeline.effective_object_pose(res.state, res.T_world_obj, res.T_world_carried)
        moved = world.moved(dp, dq)
        measured = UamState(moved.state.position, moved.state.rpy, moved.state.q + q_offset)
        out = Controller(MODEL, pipeline.controller.config).step(0.1, measured, np.zeros(2), T_eff)
        before, after = world.relative_error(), moved.relative_error()
        assert abs(after[0] - before[0]) > 0.01 and abs(after[1] - before[1]) > 1.0  # a real motion
        assert out.e_p_norm - before[0] == pytest.approx(after[0] - before[0], rel=rtol, abs=1e-9)
        assert out.e_o_deg - before[1] == pytest.approx(after[1] - before[1], rel=rtol, abs=1e-7)


def test_without_the_bar_in_view_the_error_is_kinematic() -> None:
    world = World(np.zeros(MODEL.dof), extrinsics=False, slip=False)
    inputs = world.inputs(0.1)
    base_only = np.isin(inputs.detections.ids, BASE.ids)
    inputs.detections = MarkerDetections(inputs.detections.ids[base_only], inputs.detections.corners[base_only])
    res = _pipeline(True).step(inputs)
    assert res.error_source == "kinematic" and res.carried_pose is not None and not res.carried_pose.ok
    assert res.T_world_carried is None and res.row("1")["carried_n_markers"] == 0
    e_p, e_o = world.relative_error()  # no calibration error: the kinematic path is right too
    assert res.output.e_p_norm == pytest.approx(e_p, abs=1e-6)
    assert res.output.e_o_deg == pytest.approx(e_o, abs=1e-4)


# -- closed loop: the plug under a camera extrinsics error ----------------------------------

def _runs(tmp_path_factory, vision: str, relative: bool) -> dict[str, pd.DataFrame]:
    sc = SCENARIO.with_overrides({"faults.camera_extrinsics_error": EXTRINSICS, "mission.relative": relative})
    out = tmp_path_factory.mktemp(f"plug-{vision}-{'relative' if relative else 'kinematic'}")
    simulate(sc, ["1", "2", "3", "4"], out, vision=vision, seed=0, record=False)
    return {s: pd.read_parquet(out / f"stack-{s}" / "timeseries.parquet") for s in "1234"}


@pytest.fixture(scope="module", params=["ideal", "rendered"])
def plug_pair(request, tmp_path_factory) -> tuple[str, dict[str, pd.DataFrame], dict[str, pd.DataFrame]]:
    """Both settings of one vision mode, four stacks each."""
    return request.param, _runs(tmp_path_factory, request.param, True), _runs(tmp_path_factory, request.param, False)


@pytest.mark.slow  # four closed-loop stacks per setting and vision mode
def test_relative_plug_holds_1cm_1deg_of_true_error_under_an_extrinsics_error(plug_pair) -> None:
    vision, relative, kinematic = plug_pair
    record = {}
    for s in "1234":
        rel, kin = relative[s], kinematic[s]
        last_rel, last_kin = rel.iloc[-1], kin.iloc[-1]
        record[s] = {"relative": (round(last_rel.true_e_p_norm, 4), round(last_rel.true_e_o_deg, 3)),
                     "kinematic": (round(last_kin.true_e_p_norm, 4), round(last_kin.true_e_o_deg, 3))}
        assert last_rel.done, f"{vision} stack {s}: the relative plug did not complete"
        assert last_rel.true_e_p_norm <= 0.01 and last_rel.true_e_o_deg <= 1.0, (vision, s, record[s])
        plugging = rel[rel.phase != "approach"]
        assert (plugging.error_source == "relative").all(), f"{vision} stack {s}: the bar was lost while plugging"
        assert (kin.error_source == "kinematic").all()
        # the kinematic path meets the calibration error: its true error is larger
        assert last_kin.true_e_p_norm > last_rel.true_e_p_norm + 0.005, (vision, s, record[s])
        assert last_kin.true_e_p_norm > 0.01, (vision, s, record[s])
        assert rel.joint_limit_distance.min() > 0.2  # Fig. 6: the joint-limit margin stays > 20 %
    print(vision, record)


def test_a_scenario_whose_observed_and_carried_objects_share_a_marker_id_is_refused(tmp_path):
    import tomllib
    from pathlib import Path

    from uamtool.errors import ConfigError
    from uamtool.model.description import builtin_path
    from uamtool.sim.scenario import parse_scenario

    vehicle = tmp_path / "shared_ids.toml"
    vehicle.write_text(builtin_path("arcas-octorotor").read_text().replace("{ id = 3,", "{ id = 1,"))
    doc = tomllib.loads(Path(SCENARIO.source).read_text())
    doc["vehicle"] = str(vehicle)
    with pytest.raises(ConfigError, match=r"carried: objects 'base' and 'target' of vehicle 'arcas-octorotor' "
                                          r"share marker id\(s\) \[1\]; give each object its own ids"):
        parse_scenario(doc, source="plug.toml")
