"""URDF vehicles: a hand-written URDF of the Section VI arm equals its DH model, the URDF export
round-trips, 5- and 7-DoF URDF arms agree with an independent product of their URDF joints and with
finite differences, and bad URDFs give one-line errors naming the link or joint."""

from __future__ import annotations

import functools
import logging
import math
import re
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.errors import ConfigError
from uamtool.model import UamModel
from uamtool.model.description import builtin_path, load_description, parse_description
from uamtool.model.urdf import write_urdf

from .helpers import DATA, DH, assert_same_model, configs

SECTION6_URDF = UamModel.from_file(DATA / "section6_urdf.toml")
ARMS = {n: UamModel.from_file(DATA / f"uam{n}.toml") for n in (5, 7)}


@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_hand_written_section6_urdf_equals_the_dh_model(data):
    assert_same_model(DH, SECTION6_URDF, data.draw(configs(DH)))


def test_hand_written_section6_urdf_has_the_dh_vehicles_limits_masses_camera_and_base():
    a, b = DH.description, SECTION6_URDF.description
    np.testing.assert_allclose(b.arm.q_low, a.arm.q_low, rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.arm.q_high, a.arm.q_high, rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.arm.masses, a.arm.masses, rtol=1e-15)
    np.testing.assert_allclose(b.camera.T_body_cam, a.camera.T_body_cam, atol=1e-15)
    np.testing.assert_allclose(b.arm.q_initial, a.arm.q_initial, rtol=1e-15)
    assert b.total_mass == pytest.approx(a.total_mass, abs=1e-12)  # 3.81 kg base + four 10 g rotors, locked
    assert b.arm.joint_names == ("shoulder_yaw", "shoulder_pitch", "elbow", "wrist_roll", "wrist_pitch", "gripper_roll")
    assert SECTION6_URDF.joint_names == b.arm.joint_names
    assert b.arm.dh is None and b.arm.T_body_arm is None
    # the meshes resolve (package:// through package_dirs, and relative to the URDF)
    assert b.arm.links[0].visuals[0].mesh == (DATA / "meshes" / "box.stl").resolve()
    assert b.arm.links[1].visuals[0].mesh == (DATA / "meshes" / "box.stl").resolve()
    np.testing.assert_allclose(b.arm.links[1].visuals[0].scale, [0.2, 0.03, 0.03])


def round_trip(model: UamModel, tmp_path: Path, source: Path) -> UamModel:
    """The vehicle written as URDF by write_urdf, read back as the urdf of a description."""
    text, names = write_urdf(model.description)
    (tmp_path / "vehicle.urdf").write_text(text)
    doc = tomllib.loads(source.read_text())
    for key in ("urdf", "package_dirs"):
        doc.pop(key, None)
    doc["urdf"] = "vehicle.urdf"
    doc["base"] = {"link": names["base"], "size": doc["base"]["size"]}
    arm = doc["arm"]
    for key in ("lengths", "dh", "masses", "coms", "q_low_deg", "q_high_deg", "mount_translation", "mount_rpy_deg",
                "tool_translation", "tool_rpy_deg"):
        arm.pop(key, None)
    arm["tip_link"] = names["ee"]
    doc["camera"] = {k: v for k, v in doc["camera"].items() if not k.startswith("mount_")} | {"link": names["camera"]}
    return UamModel(parse_description(doc, source=str(tmp_path / "vehicle.toml")))


SOURCES = {"section6-quadrotor": builtin_path("section6-quadrotor"), "arcas-octorotor": builtin_path("arcas-octorotor"),
           "uam7": DATA / "uam7.toml"}


@pytest.mark.parametrize("name", SOURCES)
def test_urdf_export_round_trips_to_the_same_model(tmp_path, name):
    a = UamModel.from_file(SOURCES[name])
    b = round_trip(a, tmp_path, SOURCES[name])
    rng = np.random.default_rng(3)
    lo, hi = a.joint_limits
    for _ in range(50):
        assert_same_model(a, b, lo + rng.uniform(size=a.dof) * (hi - lo))
    da, db = a.description, b.description
    assert db.base.mass == da.base.mass
    np.testing.assert_allclose(db.base.inertia, da.base.inertia, rtol=1e-15)
    np.testing.assert_allclose(db.camera.T_body_cam, da.camera.T_body_cam, atol=1e-15)
    assert db.arm.joint_names == da.arm.joint_names
    for la, lb in zip(da.arm.links, db.arm.links, strict=True):
        assert (lb.q_low, lb.q_high, lb.max_rate, lb.mass) == (la.q_low, la.q_high, la.max_rate, la.mass)
        np.testing.assert_allclose(lb.inertia, la.inertia, atol=1e-18)
        np.testing.assert_allclose(lb.axis, la.axis, atol=1e-15)
    assert db.arm.max_joint_rate == da.arm.max_joint_rate


def test_cli_writes_the_urdf_and_the_mujoco_world(tmp_path):
    urdf, mjcf = tmp_path / "out" / "s6.urdf", tmp_path / "world" / "s6.xml"
    urdf.parent.mkdir()
    mjcf.parent.mkdir()
    res = CliRunner().invoke(app, ["model", str(DATA / "section6_urdf.toml"), "--urdf-out", str(urdf), "--mjcf-out",
                                   str(mjcf)])
    assert res.exit_code == 0, res.output
    assert urdf.read_text() == write_urdf(SECTION6_URDF.description)[0]
    assert "shoulder_yaw" in res.stdout and "reach_m" in res.stdout
    mm = mujoco.MjModel.from_xml_path(str(mjcf))  # what python -m mujoco.viewer does, assets beside it
    assert mm.njnt >= 1 + SECTION6_URDF.dof
    assert sorted(p.name for p in tmp_path.glob("world/*") if p.suffix != ".xml")  # the two link meshes


# -- independent oracle for the 5- and 7-DoF arms: the URDF's joints multiplied out with scipy ---------------------

@functools.cache
def urdf_chain(path: Path) -> tuple[list[tuple[np.ndarray, np.ndarray, np.ndarray, float]], np.ndarray]:
    """``[(T_parent_joint, axis, com, mass)]`` of the revolute joints and the tip offset, from the XML alone
    (the test arms: one revolute joint per link, then a fixed gripper)."""
    robot = ET.parse(path).getroot()
    inertial = {ln.get("name"): ln.find("inertial") for ln in robot.iter("link")}

    def pose(origin: ET.Element) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in origin.get("rpy").split()]).as_matrix()
        T[:3, 3] = [float(v) for v in origin.get("xyz").split()]
        return T

    chain, tip = [], np.eye(4)
    for j in robot.iter("joint"):
        if j.get("type") == "revolute":
            el = inertial[j.find("child").get("link")]
            chain.append((pose(j.find("origin")), np.array([float(v) for v in j.find("axis").get("xyz").split()]),
                          np.array([float(v) for v in el.find("origin").get("xyz").split()]),
                          float(el.find("mass").get("value"))))
        else:
            tip = pose(j.find("origin"))
    return chain, tip


def oracle(n: int, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """E pose and arm CoG in B: mount @ prod(T_origin_i Rot(axis_i, q_i)) @ T_tip."""
    chain, tip = urdf_chain(DATA / f"uam{n}.urdf")
    T = np.eye(4)
    T[2, 3] = -0.10  # mount_translation of uam5.toml / uam7.toml
    weighted, total = np.zeros(3), 0.0
    for (M, axis, com, mass), qi in zip(chain, q, strict=True):
        R = np.eye(4)
        R[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * qi).as_matrix()
        T = T @ M @ R
        weighted += mass * (T[:3, :3] @ com + T[:3, 3])
        total += mass
    return T @ tip, weighted / total


def so3_log(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_rotvec()


@pytest.mark.parametrize("n", ARMS)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_urdf_arms_match_their_urdf_product_and_finite_differences(n, data):
    model = ARMS[n]
    assert model.dof == n
    q = data.draw(configs(model))
    T_ee, cog = oracle(n, q)
    kin = model.arm(q)
    np.testing.assert_allclose(kin.T_body_ee, T_ee, atol=1e-12)
    np.testing.assert_allclose(kin.p_body_cog, cog, atol=1e-12)
    J, Jg = kin.J_body_ee.copy(), kin.J_body_cog.copy()
    h = 1e-6
    for k in range(n):
        dq = np.zeros(n)
        dq[k] = h
        (Tp, cp), (Tm, cm) = oracle(n, q + dq), oracle(n, q - dq)
        np.testing.assert_allclose(J[:3, k], (Tp[:3, 3] - Tm[:3, 3]) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(J[3:, k], so3_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(Jg[:, k], (cp - cm) / (2 * h), atol=1e-7)


def main_task_singular_values(model: UamModel, q: np.ndarray) -> np.ndarray:
    """Singular values of the gripper twist's Jacobian in v = [o_b_dot, omega_z, q_dot] (base level)."""
    kin = model.arm(q)
    base = np.zeros((6, 4))
    base[:3, :3] = np.eye(3)
    base[:3, 3] = np.cross([0.0, 0.0, 1.0], kin.T_body_ee[:3, 3])
    base[5, 3] = 1.0
    return np.linalg.svd(np.hstack([base, kin.J_body_ee]), compute_uv=False)


@pytest.mark.parametrize("n", ARMS)
def test_test_arms_are_plausible_and_can_reach_below_the_vehicle(n):
    """0.1-0.4 kg links, about 0.5 m reach, gripper pointing down ahead of the base at q_initial and every
    gripper twist reachable there (the main task is not singular), joints within limits, velocity limits
    from the URDF or max_joint_rate."""
    model = ARMS[n]
    assert main_task_singular_values(model, model.q_initial).min() > 0.5
    arm = model.description.arm
    assert all(0.1 <= m <= 0.4 for m in arm.masses)
    assert arm.reach == pytest.approx(0.51, abs=0.02)
    T = model.arm(model.q_initial).T_body_ee
    assert T[2, 2] < -0.999 and T[2, 3] < -0.5 and 0.0 < T[0, 3] < 0.15
    assert np.all((arm.q_low < model.q_initial) & (model.q_initial < arm.q_high))
    rates = [ln.max_rate for ln in arm.links]
    assert rates == ([3.0] * 5 if n == 5 else [2.5] * 6 + [2.0])  # uam7's last joint: velocity="0" -> 2.0
    assert arm.max_joint_rate == min(rates)
    assert model.description.total_mass == pytest.approx(3.85 + arm.masses.sum())


# -- errors ------------------------------------------------------------------------------------------------------

def arm5(tmp_path: Path, urdf_edit=lambda t: t, toml_edit=lambda t: t) -> Path:
    """uam5 copied into tmp_path with edits of its URDF and TOML text."""
    urdf = (DATA / "uam5.urdf").read_text()
    toml = (DATA / "uam5.toml").read_text()
    (tmp_path / "uam5.urdf").write_text(urdf_edit(urdf))
    (tmp_path / "uam5.toml").write_text(toml_edit(toml))
    return tmp_path / "uam5.toml"


SIDE_BRANCH = ('<joint name="side" type="revolute"><parent link="upper_arm"/><child link="side_link"/>'
               '<axis xyz="1 0 0"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>'
               '<link name="side_link"><inertial><mass value="0.1"/>'
               '<inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial></link></robot>')


def retype(joint: str, kind: str):
    return lambda t: t.replace(f'<joint name="{joint}" type="revolute">', f'<joint name="{joint}" type="{kind}">')


@pytest.mark.parametrize(
    ("urdf_edit", "toml_edit", "message"),
    [
        (None, lambda t: t.replace('tip_link = "gripper"', 'tip_link = "griper"'),
         r"uam5\.toml: arm\.tip_link: 'griper' is not a link of uam5\.urdf \(did you mean 'gripper'\?\)$"),
        (lambda t: t.replace("</robot>", SIDE_BRANCH), None,
         r"arm\.tip_link: uam5\.urdf: the arm branches between 'mount' and 'gripper': joint 'side' moves link "
         r"'side_link' off the chain"),
        (retype("elbow", "continuous"), None,
         r"arm\.tip_link: uam5\.urdf: joint 'elbow' between 'mount' and 'gripper' is continuous; the arm's joints "
         r"must be revolute with limits$"),
        (retype("elbow", "prismatic"), None, r"uam5\.urdf: joint 'elbow' between 'mount' and 'gripper' is prismatic"),
        (lambda t: t.replace('<mass value="0.25"/>', '<mass value="0"/>'), None,
         r"arm\.tip_link: uam5\.urdf: link 'forearm' \(moved by joint 'elbow'\) has zero mass"),
        (None, lambda t: t.replace('tip_link = "gripper"', 'tip_link = "turret"').replace(
            "q_initial_deg = [0.0, -40.0, 60.0, -20.0, 0.0]", ""),
         r"uam5\.toml: arm\.tip_link: the full gripper pose needs at least 2 arm joints \(4 \+ nu >= 6\); this arm "
         r"has 1$"),
        (None, lambda t: t.replace("[camera]", '[camera]\nlink = "hand"'),
         r"camera\.link: uam5\.urdf: 'hand' moves with joint 'wrist_yaw'; the camera must be fixed to the base"),
        (None, lambda t: t.replace('tip_link = "gripper"', 'tip_link = "gripper"\nmasses = [0.1]'),
         r"arm\.masses: not used with urdf: the URDF file gives the arm"),
        (None, lambda t: t.replace("mass = 3.85", ""),
         r"base\.mass: missing required field \(without base\.link the URDF file is the arm alone"),
        (None, lambda t: t.replace("q_initial_deg = [0.0, -40.0, 60.0,", "q_initial_deg = [0.0, -40.0, 170.0,"),
         r"arm\.q_initial_deg\[2\]: 170 is outside the limits of joint 'elbow' \[-10, 150\]"),
        (None, lambda t: t.replace('urdf = "uam5.urdf"', 'urdf = "nope.urdf"'),
         r"uam5\.toml: urdf: cannot read .*nope"),
        (lambda t: t.replace("<robot", "<robot><oops/>", 1).replace("</robot>", "", 1), None,
         r"uam5\.toml: urdf: uam5\.urdf: not"),
    ],
)
def test_bad_urdf_vehicles_give_one_line_errors_naming_link_or_joint(tmp_path, urdf_edit, toml_edit, message):
    path = arm5(tmp_path, urdf_edit or (lambda t: t), toml_edit or (lambda t: t))
    with pytest.raises(ConfigError) as info:
        load_description(path)
    text = str(info.value)
    assert "\n" not in text
    assert re.search(message, text), text


def test_a_tip_on_another_branch_is_refused_naming_the_fork(tmp_path):
    toml = (DATA / "section6_urdf.toml").read_text()
    for old, new in (('link = "base_link"', 'link = "upper_arm"'), ('tip_link = "gripper"', 'tip_link = "rotor1"'),
                     ("q_initial_deg = [10.0, 76.54, -23.24, 0.0, 36.65, 30.0]", ""),
                     ('urdf = "section6.urdf"', f'urdf = "{DATA / "section6.urdf"}"')):
        toml = toml.replace(old, new)
    (tmp_path / "v.toml").write_text(toml)
    with pytest.raises(ConfigError, match=r"arm\.tip_link: section6\.urdf: no chain from 'upper_arm' down to 'rotor1': "
                                          r"the tree branches at link 'base_link' above both"):
        load_description(tmp_path / "v.toml")


def test_a_dh_arm_of_one_joint_is_refused_at_load_time(tmp_path):
    text = builtin_path("section6-quadrotor").read_text()
    start, end = text.index("dh = ["), text.index("]\n# Link masses")
    one = text[:start] + 'dh = [{ theta_offset_deg = 0.0, d = 0.0, a = 0.0, alpha_deg = 0.0 },\n' + text[end:]
    for key in ("masses", "coms", "q_low_deg", "q_high_deg", "q_initial_deg"):
        doc_line = next(ln for ln in one.splitlines() if ln.startswith(f"{key} = "))
        first = {"masses": "[0.15]", "coms": "[[0.0, 0.0, 0.0]]", "q_low_deg": "[-90.0]", "q_high_deg": "[90.0]",
                 "q_initial_deg": "[0.0]"}[key]
        one = one.replace(doc_line, f"{key} = {first}")
    (tmp_path / "one.toml").write_text(one)
    with pytest.raises(ConfigError, match=r"one\.toml: arm\.dh: the full gripper pose needs at least 2 arm joints "
                                          r"\(4 \+ nu >= 6\); this arm has 1$"):
        load_description(tmp_path / "one.toml")


def test_missing_and_collada_meshes_fall_back_to_primitives_with_one_warning(tmp_path, caplog):
    (tmp_path / "arm.dae").write_text("<COLLADA/>")
    visuals = ('<visual><geometry><mesh filename="meshes/nothing.stl"/></geometry></visual>'
               '<visual><origin xyz="0 0 -0.1"/><geometry><mesh filename="arm.dae"/></geometry></visual></link>')
    path = arm5(tmp_path, lambda t: t.replace("</link>", visuals, 3))  # turret, upper_arm, forearm: 3 + 3 meshes
    with caplog.at_level(logging.WARNING, logger="uamtool"):
        desc = load_description(path)
    records = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(records) == 1
    msg = records[0].getMessage()
    assert "\n" not in msg and msg.startswith("uam5.urdf: 6 mesh(es) replaced by primitive shapes")
    assert "meshes/nothing.stl (link 'turret': not found)" in msg
    assert "arm.dae (link 'forearm': MuJoCo cannot read .dae)" in msg
    vis = desc.arm.links[2].visuals
    assert [v.mesh for v in vis] == [None, None]
    np.testing.assert_allclose(vis[1].T_joint_visual[:3, 3], [0, 0, -0.1])


def test_limits_given_to_the_arm_replace_the_links_limits():
    """dataclasses.replace(arm, q_low=...) keeps the links (what every consumer builds from) in agreement."""
    import dataclasses

    arm = DH.description.arm
    wider = dataclasses.replace(arm, q_low=arm.q_low - 0.1)
    assert [ln.q_low for ln in wider.links] == pytest.approx(list(arm.q_low - 0.1))
    np.testing.assert_array_equal(wider.q_high, arm.q_high)
    m = UamModel(dataclasses.replace(DH.description, arm=wider))
    np.testing.assert_allclose(m.pin_model.lowerPositionLimit, arm.q_low - 0.1)
    assert math.isclose(wider.links[0].q_low, arm.q_low[0] - 0.1)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace('name = "section6-quadrotor"', 'name = "x"\npackage_dirs = ["."]'),
         r"package_dirs: where a URDF's meshes resolve: only with urdf$"),
        (lambda t: t.replace("[camera]", '[camera]\nlink = "cam"'),
         r"camera\.link: names a link of a robot file: only with urdf or mjcf$"),
        (lambda t: t.replace("[arm]", '[arm]\ntip_link = "tip"'),
         r"arm\.tip_link: names a link of a robot file: only with urdf or mjcf$"),
    ],
)
def test_robot_file_keys_in_a_dh_vehicle_are_refused(tmp_path, edit, message):
    text = builtin_path("section6-quadrotor").read_text()
    (tmp_path / "v.toml").write_text(edit(text))
    with pytest.raises(ConfigError, match=message):
        load_description(tmp_path / "v.toml")


def test_mount_keys_with_a_base_link_are_refused(tmp_path):
    text = (DATA / "section6_urdf.toml").read_text().replace('tip_link = "gripper"',
                                                             'tip_link = "gripper"\nmount_rpy_deg = [0.0, 0.0, 1.0]')
    (tmp_path / "v.toml").write_text(text.replace('urdf = "section6.urdf"', f'urdf = "{DATA / "section6.urdf"}"'))
    with pytest.raises(ConfigError, match=r"v\.toml: arm\.mount_rpy_deg: only for an arm alone \(no base\.link\): the "
                                          r"URDF file places the arm on base 'base_link'$"):
        load_description(tmp_path / "v.toml")


def test_meshes_of_links_the_arm_does_not_carry_give_no_warning(tmp_path, caplog):
    """A base link's mesh is not drawn from the chain, so its absence is not reported."""
    urdf = (DATA / "section6.urdf").read_text().replace(
        '<inertia ixx="0.075" iyy="0.075" izz="0.13" ixy="0" ixz="0" iyz="0"/></inertial>',
        '<inertia ixx="0.075" iyy="0.075" izz="0.13" ixy="0" ixz="0" iyz="0"/></inertial>'
        '<visual><geometry><mesh filename="meshes/frame.dae"/></geometry></visual>')
    (tmp_path / "section6.urdf").write_text(urdf)
    (tmp_path / "meshes").symlink_to(DATA / "meshes")
    (tmp_path / "v.toml").write_text((DATA / "section6_urdf.toml").read_text().replace(
        'package_dirs = [".."]', f'package_dirs = ["{DATA.parent}"]'))
    with caplog.at_level(logging.WARNING, logger="uamtool"):
        desc = load_description(tmp_path / "v.toml")
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert desc.arm.links[0].visuals[0].mesh == (DATA / "meshes" / "box.stl").resolve()


def test_a_base_whose_cog_is_off_its_link_origin_is_warned_about(tmp_path, caplog):
    urdf = (DATA / "section6.urdf").read_text().replace('<inertial><mass value="3.81"/>',
                                                        '<inertial><origin xyz="0.05 0 0"/><mass value="3.81"/>')
    (tmp_path / "section6.urdf").write_text(urdf)
    (tmp_path / "meshes").symlink_to(DATA / "meshes")
    (tmp_path / "v.toml").write_text((DATA / "section6_urdf.toml").read_text().replace(
        'package_dirs = [".."]', f'package_dirs = ["{DATA.parent}"]'))
    with caplog.at_level(logging.WARNING, logger="uamtool"):
        load_description(tmp_path / "v.toml")
    assert [r.getMessage() for r in caplog.records] == [
        f"{tmp_path / 'v.toml'}: the base's centre of mass in section6.urdf is 4.9 cm from link 'base_link'; uamtool "
        "takes the body frame B at the base's CoG (move the link's origin there, or give base.mass and base.inertia)"]
