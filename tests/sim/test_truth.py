"""The true errors beside the estimate (``true_e_p_norm``, ``true_e_o_deg`` of ``timeseries.parquet``):
the true gripper pose from MuJoCo's state against the controller's own target placed on the true
object pose (uamtool/sim/simulation.py ``Simulation.true_errors``, docs/design.md)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from uamtool.geometry import make_transform, matrix_to_rpy, rotation_angle, rpy_to_matrix
from uamtool.model import UamState
from uamtool.sim.run import simulate
from uamtool.sim.scenario import load_scenario
from uamtool.sim.simulation import Simulation

EXTRINSICS = {"translation": [0.008, -0.004, 0.005], "rpy_deg": [1.5, -0.5, 0.8]}


def _true_state(sim: Simulation) -> UamState:
    t = sim.plant.truth()
    return UamState(t.position, matrix_to_rpy(t.R_world_body), t.q)


@pytest.mark.parametrize("scenario", ["grasp", "plug"])
def test_the_true_gripper_pose_from_mujoco_is_pinocchio_s_at_the_true_state(scenario):
    """MuJoCo's end-effector site (plug: the pose the carried bar implies) against the model's forward
    kinematics (Pinocchio) at the true base pose and joint angles."""
    sim = Simulation(load_scenario(scenario), stack="1", vision="ideal")
    T_pin = sim.model.end_effector_pose(_true_state(sim))
    np.testing.assert_allclose(sim.true_gripper_pose(), T_pin, atol=1e-9)


@pytest.mark.parametrize("scenario", ["grasp", "plug"])
def test_the_true_errors_are_the_controller_s_own_errors_when_it_is_given_the_truth(scenario):
    """Fed the true state and the true object pose, the controller's e_p and theta~ are the true errors,
    in every phase (its target, phase offset and trajectory time are the ones the truth uses)."""
    sc = load_scenario(scenario)
    sim = Simulation(sc, stack="1", vision="ideal")
    ctl = sim.controller
    state = _true_state(sim)
    t = 0.0
    for phase_time in (None, 0.0, 0.5 * sc.mission["trajectory_duration"], 2.0 * sc.mission["trajectory_duration"]):
        if phase_time is not None:  # force the final phase at this point of its trajectory
            ctl.phases.phase, ctl.phases.elapsed = sc.mission["final_phase"], phase_time
        out = ctl.step(t, state, [0.0, 0.0], sim.ic.T_world_obj)
        true = sim.true_errors()
        assert true.e_p_norm == pytest.approx(out.e_p_norm, abs=1e-9)
        assert true.e_o_deg == pytest.approx(out.e_o_deg, abs=1e-6)
        t += 0.04
    assert out.e_p_norm > 0.1  # a real error, not zero against zero


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, pd.DataFrame | Path]:
    """The grasp, stack 1, ideal vision: without a fault, and with a camera extrinsics fault (no noise)."""
    out = tmp_path_factory.mktemp("truth")
    quiet = {"sensors.pixel_noise": 0.0, "sensors.mocap.noise": 0.0, "sensors.mocap.angle_noise": 0.0,
             "sensors.joints.noise": 0.0}
    sc = load_scenario("grasp")
    simulate(sc, ["1"], out / "clean", vision="ideal", record=False)
    simulate(sc.with_overrides({**quiet, "faults.camera_extrinsics_error": EXTRINSICS}), ["1"], out / "fault",
             vision="ideal", record=False)
    return {k: pd.read_parquet(out / k / "timeseries.parquet") for k in ("clean", "fault")} | {"_dir": out}


def _tum(path: Path) -> dict[float, np.ndarray]:
    """{t: T} of a TUM file (t x y z qx qy qz qw)."""
    out = {}
    for t, x, y, z, qx, qy, qz, qw in np.loadtxt(path, comments="#"):
        out[round(t, 6)] = make_transform(Rotation.from_quat([qx, qy, qz, qw]).as_matrix(), [x, y, z])
    return out


@pytest.mark.slow  # two closed-loop grasps
def test_without_a_fault_the_true_errors_follow_the_estimate_within_the_vision_noise(runs):
    """|true - estimated| is bounded, frame by frame, by how far the frame's object estimate moves the grasp
    pose (poses/estimate.tum against poses/groundtruth.tum) plus the base and joint measurements' noise and
    sample age (a few mm, a few tenths of a degree)."""
    ts = runs["clean"]
    est, gt = _tum(runs["_dir"] / "clean" / "poses" / "estimate.tum"), _tum(runs["_dir"] / "clean" / "poses" /
                                                                                 "groundtruth.tum")
    T_obj_grasp = load_scenario("grasp").model().description.objects["target"].T_obj_grasp
    seen = ts[ts.vision_ok & ts.e_p_norm.notna()]
    assert len(seen) > 500 and seen.true_e_p_norm.notna().all()
    for _, r in seen.iterrows():
        key = round(r.t, 6)
        G_est, G_true = est[key] @ T_obj_grasp, gt[key] @ T_obj_grasp
        dp = float(np.linalg.norm(G_est[:3, 3] - G_true[:3, 3]))
        da = math.degrees(rotation_angle(G_est[:3, :3].T @ G_true[:3, :3]))
        assert abs(r.true_e_p_norm - r.e_p_norm) <= dp + 0.003, r.t
        assert abs(r.true_e_o_deg - r.e_o_deg) <= da + 0.3, r.t
    near = seen[seen.e_p_norm < 0.05]
    assert (near.true_e_p_norm - near.e_p_norm).abs().max() < 0.004
    last = ts.iloc[-1]
    assert last.done and last.true_e_p_norm < 0.01 and last.true_e_o_deg < 1.0


@pytest.mark.slow  # two closed-loop grasps
def test_under_an_extrinsics_fault_the_true_error_is_the_goal_displacement_the_fault_makes(runs):
    """The kinematic path believes the object at ``T_wb C E^-1 C^-1 T_wb^-1 T_world_obj``: at the end its
    own error is ~0 and the true error is that displacement of the grasp pose (and the angle of E)."""
    ts = runs["fault"]
    sim = Simulation(load_scenario("grasp"), stack="1", vision="ideal")
    C = sim.model.description.camera.T_body_cam
    E = make_transform(rpy_to_matrix(np.radians(EXTRINSICS["rpy_deg"])), EXTRINSICS["translation"])
    T_final = sim.ic.T_world_obj @ sim.controller.T_obj_grasp
    done = ts[ts.phase == "done"]
    assert len(done) > 5
    for _, r in done.iterrows():
        T_wb = make_transform(rpy_to_matrix([r.base_roll, r.base_pitch, r.base_yaw]), [r.base_x, r.base_y, r.base_z])
        T_believed = T_wb @ C @ np.linalg.inv(E) @ np.linalg.inv(C) @ np.linalg.inv(T_wb) @ T_final
        dp = float(np.linalg.norm(T_believed[:3, 3] - T_final[:3, 3]))
        da = math.degrees(rotation_angle(T_believed[:3, :3].T @ T_final[:3, :3]))
        assert dp > 0.01  # the fault matters at this scale
        assert abs(r.true_e_p_norm - dp) <= r.e_p_norm + 5e-4
        assert abs(r.true_e_o_deg - da) <= r.e_o_deg + 0.02
    assert done.true_e_p_norm.min() > 0.01 > done.e_p_norm.max()
