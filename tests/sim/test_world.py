"""The MuJoCo world generated from the description agrees with the Pinocchio model, and renders markers right."""

from __future__ import annotations

import cv2
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool.geometry import invert, make_transform, matrix_to_quat, rotz
from uamtool.model import UamModel, UamState
from uamtool.sim.world import build_world

MODELS = {name: UamModel.from_file(name) for name in ("section6-quadrotor", "arcas-octorotor")}
COMPILED = {name: build_world(m.description, {}).compile() for name, m in MODELS.items()}


def put(mm, d, state: UamState) -> None:
    d.qpos[:3] = state.position
    d.qpos[3:7] = matrix_to_quat(state.R_world_body)  # MuJoCo quaternions are (w, x, y, z), as the core's
    d.qpos[7:7 + state.q.size] = state.q
    mujoco.mj_forward(mm, d)


@pytest.mark.parametrize("name", MODELS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_mujoco_and_pinocchio_agree_on_ee_camera_and_arm_cog(name, data):
    model, mm = MODELS[name], COMPILED[name]
    lo, hi = model.joint_limits
    u = np.array(data.draw(st.lists(st.floats(0, 1), min_size=6, max_size=6)))
    rpy = data.draw(st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-3.1, 3.1)))
    pos = data.draw(st.tuples(*[st.floats(-3, 3)] * 3))
    state = UamState(pos, rpy, lo + u * (hi - lo))
    d = mujoco.MjData(mm)
    put(mm, d, state)
    ee, cam = mm.site("ee").id, mm.site("camera_optical").id
    T_ee, T_cam = model.end_effector_pose(state), model.camera_pose(state)
    np.testing.assert_allclose(d.site_xpos[ee], T_ee[:3, 3], atol=1e-9)
    np.testing.assert_allclose(d.site_xmat[ee].reshape(3, 3), T_ee[:3, :3], atol=1e-9)
    np.testing.assert_allclose(d.site_xpos[cam], T_cam[:3, 3], atol=1e-9)
    np.testing.assert_allclose(d.site_xmat[cam].reshape(3, 3), T_cam[:3, :3], atol=1e-9)
    links = [mm.body(f"link{i + 1}").id for i in range(model.dof)]
    masses = mm.body_mass[links]
    cog = (masses[:, None] * d.xipos[links]).sum(0) / masses.sum()
    np.testing.assert_allclose(cog, model.arm_cog(state).world, atol=1e-9)
    np.testing.assert_allclose(masses, model.description.arm.masses, rtol=1e-12)


def test_total_mass_and_rotor_count_follow_the_description():
    for name, model in MODELS.items():
        mm = COMPILED[name]
        finger_mass = mm.body_mass[mm.body("finger_left").id] + mm.body_mass[mm.body("finger_right").id]
        assert mm.body_subtreemass[mm.body("base").id] - finger_mass == pytest.approx(model.description.total_mass)
        rotors = [i for i in range(mm.nu) if mm.actuator(i).name.startswith("rotor")]
        assert len(rotors) == model.description.rotors.count


def test_rendered_markers_are_detected_at_their_projected_corners():
    """The camera (pose and intrinsics) and the marker textures are consistent: OpenCV finds each corner within 1 px."""
    model = MODELS["section6-quadrotor"]
    desc = model.description
    T_world_obj = make_transform(rotz(0.3), [0.15, -0.25, 0.3])  # beside the arm, which would hide a corner
    mm = build_world(desc, {"target": T_world_obj}).compile()
    d = mujoco.MjData(mm)
    state = UamState([0, 0, 1.0], [0.05, -0.03, 0.2], [0.0, 60.0 * np.pi / 180, 0.0, 0.0, 0.0, 0.0])
    put(mm, d, state)
    with mujoco.Renderer(mm, desc.camera.height, desc.camera.width) as r:
        r.update_scene(d, camera="camera")
        gray = cv2.cvtColor(r.render(), cv2.COLOR_RGB2GRAY)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)
    corners, ids, _ = det.detectMarkers(gray)
    assert ids is not None and set(ids.ravel()) == {1, 2}
    T_cam_world = invert(model.camera_pose(state))
    for marker in desc.objects["target"].markers:
        s = marker.size / 2
        pts = np.array([[-s, s, 0, 1], [s, s, 0, 1], [s, -s, 0, 1], [-s, -s, 0, 1]]).T
        p_cam = (T_cam_world @ T_world_obj @ marker.T_obj_marker @ pts)[:3]
        uv = (desc.camera.K @ p_cam)[:2] / p_cam[2]
        k = list(ids.ravel()).index(marker.id)
        np.testing.assert_allclose(corners[k].reshape(4, 2), uv.T, atol=1.0)


def test_a_carried_object_shows_its_markers_moves_with_the_gripper_and_adds_no_mass():
    """The plugging bar held in the gripper (Section VII): its markers render where the arm kinematics
    put them (OpenCV finds each corner within 1 px), and the vehicle's mass is unchanged."""
    model = MODELS["arcas-octorotor"]
    desc = model.description
    bar = desc.objects["target"]
    T_ee_bar = invert(bar.T_obj_grasp)
    mm = build_world(desc, {}, carried={"target": T_ee_bar}).compile()
    base = mm.body("base").id
    assert mm.body_subtreemass[base] == pytest.approx(COMPILED["arcas-octorotor"].body_subtreemass[base], abs=1e-15)
    held = [g for g in range(mm.ngeom) if mm.geom_bodyid[g] == mm.body("object_target").id]
    assert held and all(mm.geom_contype[g] == 0 and mm.geom_conaffinity[g] == 0 for g in held)
    d = mujoco.MjData(mm)
    q = model.q_initial + np.radians([0.0, 0.0, 0.0, 0.0, 0.0, 60.0])  # the bar turned across the arm's shadow
    state = UamState([0.2, -0.1, 1.0], [0.03, -0.02, 0.4], q)
    put(mm, d, state)
    with mujoco.Renderer(mm, desc.camera.height, desc.camera.width) as r:
        r.update_scene(d, camera="camera")
        gray = cv2.cvtColor(r.render(), cv2.COLOR_RGB2GRAY)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, bar.dictionary)), params)
    corners, ids, _ = det.detectMarkers(gray)
    assert ids is not None and set(ids.ravel()) == {m.id for m in bar.markers}
    T_cam_bar = invert(model.camera_pose(state)) @ model.end_effector_pose(state) @ T_ee_bar
    for marker in bar.markers:
        s = marker.size / 2
        pts = np.array([[-s, s, 0, 1], [s, s, 0, 1], [s, -s, 0, 1], [-s, -s, 0, 1]]).T
        p_cam = (T_cam_bar @ marker.T_obj_marker @ pts)[:3]
        uv = (desc.camera.K @ p_cam)[:2] / p_cam[2]
        k = list(ids.ravel()).index(marker.id)
        np.testing.assert_allclose(corners[k].reshape(4, 2), uv.T, atol=1.0)
