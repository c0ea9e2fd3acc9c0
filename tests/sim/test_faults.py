"""The calibration faults of a scenario's ``[faults]`` (uamtool/sim/scenario.py ``CalibrationFaults``): the
simulated vehicle differs from the calibration its pipeline uses, and each fault is checked against an
independent oracle (scipy's rotations, OpenCV's projection and ArUco detector, the recorded MCAP)."""

from __future__ import annotations

import json

import cv2
import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from uamtool.io.logs import topics as T
from uamtool.sim.run import simulate
from uamtool.sim.scenario import load_scenario
from uamtool.sim.simulation import Simulation

EXTRINSICS = {"translation": [0.008, -0.004, 0.006], "rpy_deg": [1.5, -0.8, 1.2]}


class Frames:
    """A sink that keeps every :class:`~uamtool.sim.simulation.FrameRecord`."""

    def __init__(self) -> None:
        self.records: list = []

    def sensor(self, kind, t, value) -> None:
        pass

    def frame(self, rec) -> None:
        self.records.append(rec)


def _pose_of(d: mujoco.MjData, kind: str, name: str) -> np.ndarray:
    x = getattr(d, kind)(name)
    T_ = np.eye(4)
    T_[:3, :3] = x.xmat.reshape(3, 3)
    T_[:3, 3] = x.xpos
    return T_


def _error_transform(fault: dict) -> np.ndarray:
    """The documented T_error, built with scipy (intrinsic Z-Y-X of yaw, pitch, roll: R = Rz Ry Rx)."""
    r, p, y = fault["rpy_deg"]
    E = np.eye(4)
    E[:3, :3] = Rotation.from_euler("ZYX", [y, p, r], degrees=True).as_matrix()
    E[:3, 3] = fault["translation"]
    return E


def test_the_simulated_camera_is_mounted_at_t_body_cam_times_the_error_and_the_pipeline_keeps_the_description():
    sc = load_scenario("plug").with_overrides({"faults.camera_extrinsics_error": EXTRINSICS})
    sim = Simulation(sc, stack="1", vision="ideal")
    sim.plant.sync_kinematics()
    d = sim.plant.d
    T_body_cam_sim = np.linalg.inv(_pose_of(d, "body", "base")) @ _pose_of(d, "site", "camera_optical")
    T_body_cam = sim.model.description.camera.T_body_cam
    np.testing.assert_allclose(T_body_cam_sim, T_body_cam @ _error_transform(EXTRINSICS), atol=1e-9)
    assert np.linalg.norm(T_body_cam_sim[:3, 3] - T_body_cam[:3, 3]) > 5e-3  # the fault is there
    np.testing.assert_array_equal(sim.pipeline.T_body_cam, T_body_cam)  # the calibration is not
    # the MuJoCo camera looks along the true optical axis (-z of the MuJoCo camera = +z optical)
    cam = d.cam("camera")
    np.testing.assert_allclose(-cam.xmat.reshape(3, 3)[:, 2], _pose_of(d, "site", "camera_optical")[:3, 2], atol=1e-9)
    manifest_faults = sc.raw["faults"]  # what the run's manifest records as its scenario
    assert manifest_faults["camera_extrinsics_error"] == EXTRINSICS


def _first_frame(sc, vision: str) -> tuple[Simulation, object]:
    sim = Simulation(sc.with_overrides({"duration": 0.05}), stack="1", vision=vision)
    frames = Frames()
    sim.run(frames)
    return sim, frames.records[0]


def _projected_corners(sim: Simulation, rec, K: np.ndarray, T_body_cam: np.ndarray) -> dict[int, np.ndarray]:
    """The object's marker corners by cv2.projectPoints, from the true body pose of the frame."""
    obj = sim.model.description.objects[sim.scenario.object]
    T_world_body = np.eye(4)
    T_world_body[:3, :3], T_world_body[:3, 3] = rec.truth.R_world_body, rec.truth.position
    T_cam_obj = np.linalg.inv(T_world_body @ T_body_cam) @ rec.T_world_obj_true
    rvec, _ = cv2.Rodrigues(T_cam_obj[:3, :3])
    out = {}
    for m in obj.markers:
        h = 0.5 * m.size
        corners = np.array([[-h, h, 0, 1], [h, h, 0, 1], [h, -h, 0, 1], [-h, -h, 0, 1]]) @ m.T_obj_marker.T
        px, _ = cv2.projectPoints(np.ascontiguousarray(corners[:, :3]), rvec, T_cam_obj[:3, 3].copy(), K, np.zeros(5))
        out[m.id] = px.reshape(4, 2)
    return out


def test_ideal_vision_projects_through_the_true_camera_pose_and_intrinsics():
    intr = {"fx": 1.02, "fy": 0.985, "cx": 3.0, "cy": -2.0}
    sc = load_scenario("grasp").with_overrides({"faults.camera_extrinsics_error": EXTRINSICS,
                                                "faults.intrinsics_error": intr, "sensors.pixel_noise": 0.0})
    sim, rec = _first_frame(sc, "ideal")
    K = sim.model.description.camera.K
    K_true = K * [[intr["fx"], 1, 1], [1, intr["fy"], 1], [1, 1, 1]] + [[0, 0, intr["cx"]], [0, 0, intr["cy"]], [0, 0, 0]]
    dets = rec.result.detections
    assert len(dets.ids) == 2
    T_true = sim.model.description.camera.T_body_cam @ _error_transform(EXTRINSICS)
    truth = _projected_corners(sim, rec, K_true, T_true)
    nominal = _projected_corners(sim, rec, K, sim.model.description.camera.T_body_cam)
    for i, c in zip(dets.ids, dets.corners, strict=True):
        np.testing.assert_allclose(c.reshape(4, 2), truth[int(i)], atol=1e-6)
        assert np.abs(c.reshape(4, 2) - nominal[int(i)]).max() > 5.0  # the faults move the corners


def test_rendered_images_come_from_the_true_intrinsics():
    """ArUco on the rendered image (OpenCV's detector) finds the corners where the true K projects them."""
    intr = {"fx": 1.03, "fy": 0.98, "cx": 4.0, "cy": -3.0}
    sc = load_scenario("grasp").with_overrides({"faults.intrinsics_error": intr})
    sim, rec = _first_frame(sc, "rendered")
    K = sim.model.description.camera.K
    K_true = K * [[intr["fx"], 1, 1], [1, intr["fy"], 1], [1, 1, 1]] + [[0, 0, intr["cx"]], [0, 0, intr["cy"]], [0, 0, 0]]
    obj = sim.model.description.objects["target"]
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, obj.dictionary)))
    corners, ids, _ = detector.detectMarkers(rec.image)
    assert ids is not None and len(ids) == 2
    T_body_cam = sim.model.description.camera.T_body_cam
    truth, nominal = _projected_corners(sim, rec, K_true, T_body_cam), _projected_corners(sim, rec, K, T_body_cam)
    for i, c in zip(ids.ravel(), corners, strict=True):
        err_true = np.abs(c.reshape(4, 2) - truth[int(i)]).max()
        err_nominal = np.abs(c.reshape(4, 2) - nominal[int(i)]).max()
        assert err_true < 1.5, err_true
        assert err_nominal > 3.0 * err_true and err_nominal > 4.0, (err_true, err_nominal)


def test_joint_offsets_are_added_to_every_joint_measurement():
    offsets = [0.5, -0.3, 0.2, 0.0, 0.7, -1.0]
    sc = load_scenario("grasp").with_overrides({"faults.joint_offsets_deg": offsets, "duration": 0.3,
                                                "sensors.joints.noise": 0.0, "sensors.joints.rate_hz": 1000.0})
    sim = Simulation(sc, stack="1", vision="ideal")
    frames = Frames()
    sim.run(frames)
    diffs = np.array([r.result.state.q - r.truth.q for r in frames.records])
    np.testing.assert_allclose(diffs, np.broadcast_to(np.radians(offsets), diffs.shape), atol=2e-4)


def test_a_joint_offset_list_must_fit_the_vehicle():
    from uamtool.errors import ConfigError

    with pytest.raises(ConfigError, match=r"faults.joint_offsets_deg: must have one offset per arm joint \(6"):
        load_scenario("plug").with_overrides({"faults.joint_offsets_deg": [1.0, 2.0]})


def _camera_stamps(run_dir) -> list[tuple[int, int]]:
    """(log time, header stamp) in ns of each CameraInfo of the recording (read with the mcap library)."""
    from mcap_ros2.decoder import DecoderFactory

    out = []
    with open(run_dir / "recording.mcap", "rb") as f:
        for _, _, message, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=[T.CAMERA_INFO]):
            out.append((message.log_time, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec))
    return out


def test_camera_time_offset_shifts_the_camera_header_stamps_only(tmp_path):
    """Stamps = capture time + d; log times and the closed loop (which works in log time) unchanged."""
    d = -0.037
    base = load_scenario("grasp").with_overrides({"duration": 0.5})
    [(clean, _)] = simulate(base, ["1"], tmp_path / "clean", vision="ideal")
    [(shifted, _)] = simulate(base.with_overrides({"faults.camera_time_offset": d}), ["1"], tmp_path / "shifted",
                              vision="ideal")
    a, b = _camera_stamps(clean), _camera_stamps(shifted)
    assert len(a) == len(b) >= 10
    assert [log for log, _ in a] == [log for log, _ in b]
    assert all(stamp == log for log, stamp in a)
    assert all(abs(stamp - log - round(d * 1e9)) <= 1 for log, stamp in b)
    import pandas as pd

    ta, tb = pd.read_parquet(clean / "timeseries.parquet"), pd.read_parquet(shifted / "timeseries.parquet")
    np.testing.assert_array_equal(ta.cmd_vx.to_numpy(), tb.cmd_vx.to_numpy())
    manifest = json.loads((shifted / "manifest.json").read_text())
    assert manifest["config"]["scenario"]["faults"]["camera_time_offset"] == d


def test_the_documented_calibration_sweep_is_plug_stack_4_up_to_2_deg_and_10_mm_both_error_paths():
    """docs/ci/calibration_sweep.toml (docs/batch.md "What calibration does") loads and expands as it says."""
    from pathlib import Path

    from uamtool.batch import load_batch

    spec = load_batch(Path(__file__).resolve().parents[2] / "docs" / "ci" / "calibration_sweep.toml")
    assert len(spec.jobs) == 18
    combos = set()
    for job in spec.jobs:
        p = job.params
        assert (p["scenario"], p["stack"], p["vision"]) == ("plug", "4", "ideal")
        ov = p["overrides"]
        E = _error_transform({"translation": ov["faults.camera_extrinsics_error.translation"],
                              "rpy_deg": ov["faults.camera_extrinsics_error.rpy_deg"]})
        mm = 1000.0 * float(np.linalg.norm(E[:3, 3]))
        deg = float(np.degrees(Rotation.from_matrix(E[:3, :3]).magnitude()))
        assert mm <= 10.0 + 1e-9 and deg <= 2.0 + 1e-9
        combos.add((round(mm, 3), round(deg, 2), ov["mission.relative"]))
    assert {c[2] for c in combos} == {True, False} and max(c[0] for c in combos) == 10.0
    assert max(c[1] for c in combos) == 2.0 and len(combos) == 18
