"""The MuJoCo world generated from the description agrees with the Pinocchio model, and renders markers right."""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool.errors import ConfigError
from uamtool.geometry import invert, make_transform, matrix_to_quat, quat_to_matrix, rotz
from uamtool.model import UamModel, UamState
from uamtool.model.description import ArmDescription, LinkDescription, VehicleDescription, Visual
from uamtool.sim.world import build_world

DATA = Path(__file__).resolve().parents[1] / "model" / "data"
#: the DH built-ins and URDF vehicles: the Section VI arm as URDF (with meshes), a 5-DoF and a 7-DoF arm
VEHICLES = {"section6-quadrotor": "section6-quadrotor", "arcas-octorotor": "arcas-octorotor",
            "section6-urdf": DATA / "section6_urdf.toml", "section6-mjcf": DATA / "section6_mjcf.toml",
            "uam5": DATA / "uam5.toml", "uam7": DATA / "uam7.toml"}
MODELS = {name: UamModel.from_file(path) for name, path in VEHICLES.items()}
WORLDS = {name: build_world(m.description, {}) for name, m in MODELS.items()}
COMPILED = {name: w.compile() for name, w in WORLDS.items()}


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
    u = np.array(data.draw(st.lists(st.floats(0, 1), min_size=model.dof, max_size=model.dof)))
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
    links = [mm.body(b).id for b in WORLDS[name].arm_bodies]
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


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return quat_to_matrix(q / np.linalg.norm(q))


def random_chain(seed: int, n: int, visuals: dict[int, tuple[Visual, ...]] | None = None) -> VehicleDescription:
    """The section6 vehicle with a random chain of ``n`` revolute joints (any axis, pose, CoM, full inertia)."""
    rng = np.random.default_rng(seed)
    links = []
    for i in range(n):
        axis = np.eye(3)[rng.integers(3)] if rng.random() < 0.3 else rng.normal(size=3)
        half = rng.uniform(0.01, 0.15, size=3)  # a box's half sides: a physical inertia (triangle inequality)
        mass = rng.uniform(0.05, 0.6)
        moments = mass / 3.0 * np.array([half[1]**2 + half[2]**2, half[0]**2 + half[2]**2, half[0]**2 + half[1]**2])
        R = _random_rotation(rng)
        links.append(LinkDescription(
            joint=f"j{i}", body=f"b{i}",
            T_parent_joint=make_transform(_random_rotation(rng), rng.uniform(-0.2, 0.2, 3)),
            axis=axis / np.linalg.norm(axis), q_low=-rng.uniform(0.1, 2.5), q_high=rng.uniform(0.1, 2.5),
            max_rate=rng.uniform(1.0, 3.0), mass=mass, com=rng.uniform(-0.1, 0.1, 3),
            inertia=R @ np.diag(moments) @ R.T,
            visuals=(visuals or {}).get(i, ())))
    T_flange_ee = make_transform(_random_rotation(rng), rng.uniform(-0.1, 0.1, 3))
    arm = ArmDescription(links=tuple(links), T_flange_ee=T_flange_ee, q_initial=np.zeros(n), max_joint_rate=2.0)
    return dataclasses.replace(MODELS["section6-quadrotor"].description, arm=arm)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 8), data=st.data())
def test_any_chain_gives_a_world_that_agrees_with_pinocchio(seed, n, data):
    """The world's arm is generated from ``arm.links`` alone, for any number of joints: end effector, camera and
    arm CoG agree with Pinocchio to 1e-9; each body has the link's mass and full inertia; one servo per joint
    with its range and rate limit."""
    desc = random_chain(seed, n)
    model = UamModel(desc)
    world = build_world(desc, {})
    mm = world.compile()
    assert world.arm_joints == tuple(f"j{i}" for i in range(n)) and world.arm_bodies == tuple(f"b{i}" for i in range(n))
    lo, hi = model.joint_limits
    u = np.array(data.draw(st.lists(st.floats(0, 1), min_size=n, max_size=n)))
    state = UamState([0.3, -1.0, 2.0], [0.2, -0.3, 1.0], lo + u * (hi - lo))
    d = mujoco.MjData(mm)
    put(mm, d, state)
    T_ee = model.end_effector_pose(state)
    ee, cam = mm.site("ee").id, mm.site("camera_optical").id
    np.testing.assert_allclose(d.site_xpos[ee], T_ee[:3, 3], atol=1e-9)
    np.testing.assert_allclose(d.site_xmat[ee].reshape(3, 3), T_ee[:3, :3], atol=1e-9)
    np.testing.assert_allclose(d.site_xpos[cam], model.camera_pose(state)[:3, 3], atol=1e-9)
    bodies = [mm.body(b).id for b in world.arm_bodies]
    masses = mm.body_mass[bodies]
    np.testing.assert_allclose(masses, desc.arm.masses, rtol=1e-12)
    cog = (masses[:, None] * d.xipos[bodies]).sum(0) / masses.sum()
    np.testing.assert_allclose(cog, model.arm_cog(state).world, atol=1e-9)
    for b, link in zip(bodies, desc.arm.links, strict=True):
        R = quat_to_matrix(mm.body_iquat[b])  # principal axes in the body (joint) frame
        np.testing.assert_allclose(R @ np.diag(mm.body_inertia[b]) @ R.T, link.inertia, atol=1e-12)
    for i, link in enumerate(desc.arm.links):
        servo = mm.actuator(f"servo{i + 1}")
        assert mm.joint(int(servo.trnid[0])).name == link.joint
        np.testing.assert_array_equal(servo.actrange, [link.q_low, link.q_high])
        np.testing.assert_array_equal(servo.ctrlrange, [-link.max_rate, link.max_rate])
        np.testing.assert_allclose(mm.joint(link.joint).axis, link.axis, atol=1e-12)


def _box_stl(path: Path, half: np.ndarray) -> np.ndarray:
    """A binary STL of an axis-aligned box centred at (0.1, 0, 0); returns its 8 corners."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half + [0.1, 0.0, 0.0]
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6), (0, 2, 6),
             (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    data = bytearray(b"\0" * 80 + struct.pack("<I", len(faces)))
    for f in faces:
        data += struct.pack("<12fH", 0, 0, 0, *corners[list(f)].ravel(), 0)
    path.write_bytes(bytes(data))
    return corners


def test_link_meshes_are_mesh_assets_at_their_visual_pose_and_names_the_world_uses_are_renamed(tmp_path):
    """A link's mesh (STL bytes in the world's assets) sits at ``T_joint_visual`` with its scale: every corner
    of the box mesh lands where the Pinocchio link pose puts it (MuJoCo stores the vertices in float32).
    A link named like one of the world's own bodies or joints is renamed, and still compiles."""
    corners = _box_stl(tmp_path / "box.stl", np.array([0.05, 0.02, 0.01]))
    T_vis, scale = make_transform(rotz(0.4), [0.01, 0.02, -0.03]), np.array([1.0, 2.0, 0.5])
    desc = random_chain(5, 3, visuals={1: (Visual(mesh=tmp_path / "box.stl", T_joint_visual=T_vis, scale=scale),)})
    links = list(desc.arm.links)
    links[2] = dataclasses.replace(links[2], body="gripper", joint="base")
    desc = dataclasses.replace(desc, arm=dataclasses.replace(desc.arm, links=tuple(links)))
    world = build_world(desc, {})
    assert world.arm_bodies[2] == "arm_gripper" and world.arm_joints[2] == "arm_base"
    assert (tmp_path / "box.stl").read_bytes() in world.assets.values()
    mm = world.compile()
    model = UamModel(desc)
    d = mujoco.MjData(mm)
    state = UamState([0, 0, 1], [0.1, 0.2, 0.3], [0.3, -0.4, 0.5])
    put(mm, d, state)
    [g] = [g for g in range(mm.ngeom) if mm.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    assert mm.geom_bodyid[g] == mm.body(world.arm_bodies[1]).id
    k = mm.geom_dataid[g]
    verts = mm.mesh_vert[mm.mesh_vertadr[k]:mm.mesh_vertadr[k] + mm.mesh_vertnum[k]]
    got = verts @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
    T_world_link = state.T_world_body @ model.link_poses(state.q)[1]
    want = (T_world_link @ T_vis @ np.c_[corners * scale, np.ones(8)].T)[:3].T
    assert len(got) == 8
    dist = np.linalg.norm(got[:, None] - want[None], axis=2)
    assert dist.min(axis=0).max() < 1e-6 and dist.min(axis=1).max() < 1e-6


@pytest.mark.parametrize(("moments", "fine"), [((1e-3, 1e-3, 2e-3), True), ((1e-3, 1e-3, 2.1e-3), False),
                                               ((0.0, 1e-3, 1e-3), False)])
def test_an_inertia_no_rigid_body_has_is_refused_naming_the_link(moments, fine):
    """MuJoCo's own check (A + B >= C, all > 0) is the oracle: what the world accepts compiles, what it refuses
    MuJoCo refuses too, and the error names the link instead of MuJoCo's element id."""
    desc = random_chain(11, 2)
    R = rotz(0.7)
    links = list(desc.arm.links)
    links[1] = dataclasses.replace(links[1], body="forearm", inertia=R @ np.diag(moments) @ R.T)
    desc = dataclasses.replace(desc, arm=dataclasses.replace(desc.arm, links=tuple(links)), source="v.toml")
    if fine:
        build_world(desc, {}).compile()
        return
    with pytest.raises(ConfigError, match=r"^v\.toml: arm link 'forearm': its inertia \(principal moments .*\) "
                                          r"is not a rigid body's"):
        build_world(desc, {})
    xml = build_world(random_chain(11, 2), {}).xml  # the same inertia written without the check: MuJoCo refuses it
    bad = dataclasses.replace(links[1], body="b1")
    I = bad.inertia
    full = " ".join(f"{x:.17g}" for x in (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]))
    start = xml.index('<body name="b1"')
    k = xml.index("<inertial", start)
    end = xml.index("/>", k)
    patched = xml[:k] + f'<inertial pos="0 0 0" mass="0.3" fullinertia="{full}"' + xml[end:]
    with pytest.raises(ValueError, match="inertia"):
        mujoco.MjModel.from_xml_string(patched)


def test_a_link_without_length_or_mesh_is_drawn_as_the_ellipsoid_of_its_mass_and_inertia():
    """The oracle is MuJoCo's own inertia of a solid ellipsoid: a body holding only that geom, with the link's mass,
    has the link's CoM and inertia."""
    desc = random_chain(3, 3)
    links = list(desc.arm.links)
    links[1] = dataclasses.replace(links[1], T_parent_joint=make_transform(rotz(0.3), [0.0, 0.0, 0.0]))
    desc = dataclasses.replace(desc, arm=dataclasses.replace(desc.arm, links=tuple(links)))
    mm = build_world(desc, {}).compile()
    body = mm.body(links[0].body).id
    [g] = [g for g in range(mm.ngeom) if mm.geom_type[g] == mujoco.mjtGeom.mjGEOM_ELLIPSOID]
    assert mm.geom_bodyid[g] == body
    def vec(v: np.ndarray) -> str:
        return " ".join(f"{x:.17g}" for x in v)

    solid = mujoco.MjModel.from_xml_string(
        f'<mujoco><worldbody><body><freejoint/><geom type="ellipsoid" size="{vec(mm.geom_size[g])}" '
        f'pos="{vec(mm.geom_pos[g])}" quat="{vec(mm.geom_quat[g])}" mass="{links[0].mass:.17g}"/>'
        '</body></worldbody></mujoco>')
    np.testing.assert_allclose(solid.body_ipos[1], links[0].com, atol=1e-12)
    R = quat_to_matrix(solid.body_iquat[1])
    np.testing.assert_allclose(R @ np.diag(solid.body_inertia[1]) @ R.T, links[0].inertia, rtol=0, atol=1e-9)
