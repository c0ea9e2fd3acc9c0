"""MJCF vehicles, read through Pinocchio: a hand-written MJCF of the Section VI vehicle equals its DH model;
the chain read from an MJCF equals MuJoCo's compile of the same file (the independent oracle: poses,
Jacobians, CoG, inertias, limits, base); what Pinocchio's MJCF reader gets differently from MuJoCo is
refused, and bad MJCF arms give one-line errors naming the line, body, site or joint."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool import config
from uamtool.errors import ConfigError
from uamtool.geometry import invert, make_transform
from uamtool.model import UamModel
from uamtool.model.description import load_description, parse_description
from uamtool.model.mjcf import read_mjcf_chain

from .helpers import DATA, DH, assert_same_model, configs

MJCF = UamModel.from_file(DATA / "section6_mjcf.toml")
FEATURES = DATA / "mjcf_features.xml"


@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_hand_written_section6_mjcf_equals_the_dh_model(data):
    assert_same_model(DH, MJCF, data.draw(configs(DH)))


def test_hand_written_section6_mjcf_has_the_dh_vehicles_limits_masses_camera_and_base():
    a, b = DH.description, MJCF.description
    np.testing.assert_allclose(b.arm.q_low, a.arm.q_low, rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.arm.q_high, a.arm.q_high, rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.arm.masses, a.arm.masses, rtol=1e-15)
    np.testing.assert_allclose(b.camera.T_body_cam, a.camera.T_body_cam, atol=1e-15)
    assert b.base.mass == a.base.mass
    np.testing.assert_allclose(b.base.inertia, a.base.inertia, rtol=1e-15)
    assert MJCF.joint_names == ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
    assert all(ln.max_rate == 2.0 for ln in b.arm.links)  # MJCF has no velocity limits: arm.max_joint_rate
    for la, lb in zip(a.arm.links, b.arm.links, strict=True):
        np.testing.assert_allclose(lb.inertia, la.inertia, atol=1e-18)


# -- MuJoCo's compile of the same file ---------------------------------------------------------------------------

def features_vehicle(tip: str) -> UamModel:
    """mjcf_features.xml as a vehicle: base body "base", camera site "cam", tip ``tip`` (a site or a body)."""
    doc = tomllib.loads((DATA / "section6_mjcf.toml").read_text())
    doc |= {"name": "mjcf-features", "mjcf": FEATURES.name}
    doc["arm"] = {"tip_link": tip, "max_joint_rate": 2.0}
    doc["camera"]["link"] = "cam"
    return UamModel(parse_description(doc, source=str(DATA / "features.toml")))


#: (MJCF file, vehicle, base body, first arm body, tip (site or body), camera site)
ORACLE_CASES = {
    "section6": (DATA / "section6.xml", MJCF, "base", "link1", "gripper", "camera_optical"),
    "features-site-tip": (FEATURES, features_vehicle("tip"), "base", "link1", "tip", "cam"),
    "features-body-tip": (FEATURES, features_vehicle("tool"), "base", "link1", "tool", "cam"),
}


def body_inertia(m: mujoco.MjModel, d: mujoco.MjData, b: int) -> pin.Inertia:
    R = d.ximat[b].reshape(3, 3)
    return pin.Inertia(float(m.body_mass[b]), d.xipos[b].copy(), R @ np.diag(m.body_inertia[b]) @ R.T)


def subtree(m: mujoco.MjModel, top: int) -> list[int]:
    out = []
    for b in range(m.nbody):
        a = b
        while a not in (top, 0):
            a = int(m.body_parentid[a])
        if a == top:
            out.append(b)
    return out


def mujoco_at(m: mujoco.MjModel, names: tuple[str, ...], q: np.ndarray) -> mujoco.MjData:
    """MuJoCo's data at arm angles ``q``; every other joint at qpos0 (the free base at its body pose)."""
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    for name, v in zip(names, q, strict=True):
        d.qpos[m.joint(name).qposadr[0]] = v
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    return d


@pytest.mark.parametrize("case", sorted(ORACLE_CASES))
@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_an_mjcf_vehicle_equals_mujocos_compile_of_the_same_file(case, data):
    path, model, base, first, tip, cam = ORACLE_CASES[case]
    m = mujoco.MjModel.from_xml_path(str(path))
    q = data.draw(configs(model))
    d = mujoco_at(m, model.joint_names, q)
    b = m.body(base).id
    T_world_base = make_transform(d.xmat[b].reshape(3, 3), d.xpos[b])
    T_base_world = invert(T_world_base)
    R = T_base_world[:3, :3]
    dofs = [int(m.joint(n).dofadr[0]) for n in model.joint_names]
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    if tip in [m.site(s).name for s in range(m.nsite)]:
        s = m.site(tip).id
        T_world_tip = make_transform(d.site_xmat[s].reshape(3, 3), d.site_xpos[s])
        mujoco.mj_jacSite(m, d, jacp, jacr, s)
    else:
        t = m.body(tip).id
        T_world_tip = make_transform(d.xmat[t].reshape(3, 3), d.xpos[t])
        mujoco.mj_jac(m, d, jacp, jacr, d.xpos[t], t)
    k = model.arm(q)
    np.testing.assert_allclose(k.T_body_ee, T_base_world @ T_world_tip, atol=1e-12)
    np.testing.assert_allclose(k.J_body_ee, np.vstack([R @ jacp[:, dofs], R @ jacr[:, dofs]]), atol=1e-12)
    a = m.body(first).id
    np.testing.assert_allclose(k.p_body_cog, T_base_world[:3, :3] @ d.subtree_com[a] + T_base_world[:3, 3], atol=1e-12)
    jac_cog = np.zeros((3, m.nv))
    mujoco.mj_jacSubtreeCom(m, d, jac_cog, a)
    np.testing.assert_allclose(k.J_body_cog, R @ jac_cog[:, dofs], atol=1e-12)
    c = m.site(cam).id
    np.testing.assert_allclose(model.T_body_cam, T_base_world @ make_transform(d.site_xmat[c].reshape(3, 3),
                                                                                d.site_xpos[c]), atol=1e-12)
    # the arm's inertia at q (every body below the first arm body, locked ones too) and its limits
    X = pin.SE3(T_base_world[:3, :3].copy(), T_base_world[:3, 3].copy())
    arm = sum((X.act(body_inertia(m, d, i)) for i in subtree(m, a)), pin.Inertia.Zero())
    ours = sum((pin.SE3(T[:3, :3].copy(), T[:3, 3].copy()).act(pin.Inertia(ln.mass, ln.com, ln.inertia))
                for T, ln in zip(model.link_poses(q), model.description.arm.links, strict=True)), pin.Inertia.Zero())
    np.testing.assert_allclose(ours.toDynamicParameters(), arm.toDynamicParameters(), atol=1e-12)
    ranges = np.array([m.joint(n).range for n in model.joint_names])
    np.testing.assert_allclose(np.column_stack(model.joint_limits), ranges, rtol=1e-15)
    assert all(m.jnt_limited[m.joint(n).id] for n in model.joint_names)


@pytest.mark.parametrize("case", sorted(ORACLE_CASES))
def test_the_base_of_an_mjcf_vehicle_is_mujocos_bodies_off_the_arm(case):
    """Base body, camera mount and locked rotors at 0: mass, CoM and inertia (about the CoM, B axes)."""
    path, model, base, first, tip, cam = ORACLE_CASES[case]
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco_at(m, model.joint_names, np.zeros(model.dof))
    b = m.body(base).id
    T = invert(make_transform(d.xmat[b].reshape(3, 3), d.xpos[b]))
    X = pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())
    arm = set(subtree(m, m.body(first).id))
    expected = sum((X.act(body_inertia(m, d, i)) for i in subtree(m, b) if i not in arm), pin.Inertia.Zero())
    chain = read_mjcf_chain(path, config.Context("v.toml"), base_link=base, tip_link=tip, camera_link=cam,
                            package_dirs=[], T_body_root=np.eye(4), max_joint_rate=2.0)
    assert chain.base_mass == pytest.approx(expected.mass, rel=1e-15)
    np.testing.assert_allclose(chain.base_com, expected.lever, atol=1e-15)
    np.testing.assert_allclose(chain.base_inertia, expected.inertia, atol=1e-15)
    assert model.description.base.mass == chain.base_mass


def test_mjcf_features_are_all_in_the_file_the_oracle_test_reads():
    """The oracle test covers what docs/vehicles.md says MJCF input accepts."""
    text = FEATURES.read_text()
    for feature in ('angle="degree"', 'eulerseq="zyx"', "childclass=", 'class="wrist_narrow"', "fullinertia=",
                    'axis="0 2 1"', "axisangle=", "xyaxes=", "zaxis=", "quat=", 'pos="0 0 0.02"', 'type="slide"',
                    "damping=", "armature=", '<body name="marker"', '<site name="tip"'):
        assert feature in text, feature
    model = features_vehicle("tip")
    assert model.joint_names == ("j1", "j2", "j3", "j4")
    np.testing.assert_allclose(model.description.arm.links[3].axis, np.array([0.0, 2.0, 1.0]) / np.sqrt(5.0))


# -- refusals and errors -----------------------------------------------------------------------------------------

def vehicle(tmp_path: Path, xml_edit=lambda t: t, toml_edit=lambda t: t) -> Path:
    (tmp_path / "section6.xml").write_text(xml_edit((DATA / "section6.xml").read_text()))
    (tmp_path / "v.toml").write_text(toml_edit((DATA / "section6_mjcf.toml").read_text()))
    return tmp_path / "v.toml"


def test_an_mjcf_arm_alone_is_placed_by_the_mount(tmp_path):
    """Without base.link the tip's top body is the arm's root, placed at mount_* in B."""
    camera = 'mount_translation = [0.5, 0.0, 0.0]\nmount_rpy_deg = [150.0, 0.0, -90.0]\n#'

    def alone(t: str) -> str:
        for old, new in (('link = "base" ', 'mass = 3.85\ninertia = [0.075, 0.075, 0.13]\n#'),
                         ('link = "camera_optical"', camera),
                         ('tip_link = "gripper"', 'tip_link = "gripper"\nmount_translation = [0.1, 0.0, 0.0]')):
            t = t.replace(old, new)
        return t

    path = vehicle(tmp_path, lambda t: t.replace('<freejoint name="floating_base"/>', ""), alone)
    b = UamModel.from_file(path)
    q = DH.q_initial
    expected = DH.arm(q).T_body_ee.copy()
    expected[0, 3] += 0.1  # the arm's root "base" body at x = 0.1 m in B
    np.testing.assert_allclose(b.arm(q).T_body_ee, expected, atol=1e-12)


CAMERA = '<site name="camera_optical" pos="0.5 0 0" xyaxes="0 -1 0 -0.8660254037844386 0 0.5"/>'
JOINT3 = '<joint name="joint3" axis="0 0 1" range="-2.6179938779914944 0.5235987755982988"/>'
INERTIAL3 = '<inertial pos="0 -0.1 0" mass="0.2" diaginertia="7.2e-05 7.2e-05 7.2e-05"/>'


def line_of(text: str, needle: str) -> int:
    return text[:text.index(needle)].count("\n") + 1


def replace(old: str, new: str):
    def edit(t: str) -> str:
        assert old in t, old
        return t.replace(old, new, 1)
    return edit


@pytest.mark.parametrize(
    ("xml_edit", "needle", "message"),
    [
        (replace(CAMERA, f'<frame pos="0 0 0">{CAMERA}</frame>'), "<frame",
         r"<frame> is not supported \(Pinocchio ignores it and all it holds\); inline the frame's pos/quat into its "
         r"children$"),
        (replace("<worldbody>", '<include file="arm.xml"/><worldbody>'), "<include",
         r"<include> is not supported .*; inline the included file, or name the included robot file as mjcf$"),
        (replace("<worldbody>", '<compiler eulerseq="zyx"/><worldbody>'), '<compiler eulerseq="zyx"',
         r"a second <compiler>: Pinocchio applies only one; merge their attributes into one$"),
        (replace('eulerseq="xyz"', 'eulerseq="XYZ"'), "<compiler",
         r"eulerseq='XYZ': Pinocchio reads uppercase \(extrinsic\) axes as intrinsic; use the reversed lowercase "
         r"sequence \(XYZ -> zyx\) and reverse each euler's angles$"),
        (replace('autolimits="true"', 'autolimits="false"'), "<compiler", r"autolimits='false' is not supported"),
        (replace('autolimits="true"', 'inertiafromgeom="true"'), "<compiler",
         r"inertiafromgeom='true' is not supported \(Pinocchio infers inertia from geoms differently\)"),
        (replace('autolimits="true"', 'boundmass="0.01"'), "<compiler",
         r"compiler attribute 'boundmass' is not supported \(Pinocchio does not apply it as MuJoCo does\); remove it$"),
        (replace('angle="radian"', 'angle="grad"'), "<compiler", r"angle='grad': must be 'degree' or 'radian'$"),
        (replace(JOINT3, JOINT3.replace("/>", ' limited="false"/>')), '<joint name="joint3"',
         r"limited='false' is not supported \(Pinocchio keeps the range\); remove the range and limited$"),
        (replace(JOINT3, JOINT3.replace("/>", ' ref="0.1"/>')), '<joint name="joint3"',
         r"a joint ref is not supported \(Pinocchio shifts the range by it\); remove ref$"),
        (replace("<worldbody>", '<default><joint pos="0 0 0.1"/></default><worldbody>'), '<joint pos="0 0 0.1"',
         r"a joint pos in <default> is not supported \(Pinocchio ignores it\); give pos on the joint$"),
        (replace('<body name="link2" pos="-0.03 0 0" euler="1.5707963267948966 0 0">',
                 '<body name="link2" pos="-0.03 0 0" axisangle="2 0 0 1.5707963267948966">'), '<body name="link2"',
         r"axisangle '2 0 0 1\.5707963267948966': the axis must be a unit vector \(Pinocchio does not normalize it\)$"),
        (replace(INERTIAL3, '<geom type="sphere" size="0.03"/>'), '<body name="link3"',
         r"body 'link3' has geoms but no <inertial> \(MuJoCo infers its mass from its geoms, Pinocchio differently\); "
         r"give it an <inertial>$"),
        (replace("</worldbody>", '<body name="table"><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body>'
                 "</worldbody>"), '<body name="table"',
         r"a second top-level body 'table': Pinocchio reads only the first body of <worldbody>; keep the vehicle alone "
         r"in the file$"),
    ],
)
def test_what_pinocchio_reads_differently_from_mujoco_is_refused_naming_the_line(tmp_path, xml_edit, needle, message):
    path = vehicle(tmp_path, xml_edit)
    line = line_of((tmp_path / "section6.xml").read_text(), needle)
    with pytest.raises(ConfigError) as info:
        load_description(path)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(f"{path}: mjcf: section6.xml line {line}: "), text
    assert re.search(message, text), text


def test_a_frame_is_refused_even_where_pinocchio_would_silently_drop_the_arm(tmp_path):
    """The case that kept MJCF on MuJoCo: a body inside a <frame> gives Pinocchio a model without the arm."""
    edit = replace('<body name="link1"', '<frame pos="0 0 0"><body name="link1"')
    close = replace("    </body>\n  </worldbody>", "    </frame></body>\n  </worldbody>")
    path = vehicle(tmp_path, lambda t: close(edit(t)))
    assert pin.buildModelFromMJCF(str(tmp_path / "section6.xml")).njoints == 2  # universe and the free joint only
    with pytest.raises(ConfigError, match=r"section6\.xml line \d+: <frame> is not supported"):
        load_description(path)


def test_bodies_pinocchio_drops_for_any_other_reason_are_refused(tmp_path):
    """The safety net after the refusals: a body inside an element Pinocchio does not descend into."""
    edit = replace(INERTIAL3, INERTIAL3 + '<wrapper><body name="hidden"><inertial pos="0 0 0" mass="0.1" '
                   'diaginertia="1e-5 1e-5 1e-5"/></body></wrapper>')
    with pytest.raises(ConfigError, match=r"mjcf: section6\.xml: Pinocchio's MJCF reader keeps 7 of its 8 bodies; "
                                          r"write the vehicle as plain nested <body> elements$"):
        load_description(vehicle(tmp_path, edit))


def test_a_site_on_a_body_without_joint_is_refused(tmp_path):
    """Pinocchio drops or misplaces the sites of bodies without joints; the body itself is read right."""
    fixed = '<body name="camera_mount" pos="0.5 0 0">' + CAMERA.replace('pos="0.5 0 0" ', "") + "</body>"
    path = vehicle(tmp_path, replace(CAMERA, fixed))
    line = line_of((tmp_path / "section6.xml").read_text(), '<site name="camera_optical"')
    with pytest.raises(ConfigError) as info:
        load_description(path)
    assert str(info.value) == (
        f"{path}: camera.link: section6.xml line {line}: site 'camera_optical' is on body 'camera_mount', which has no "
        f"joint: Pinocchio's MJCF reader drops or misplaces such sites; name the body instead (placing the frame with "
        f"arm.tool_* or camera.mount_*), or move the site into a body with a joint")


def test_a_moving_body_without_inertial_is_refused_as_mujoco_refuses_it(tmp_path):
    """No <inertial> and no geoms: zero mass in both readers; MuJoCo refuses to compile, uamtool names the body."""
    path = vehicle(tmp_path, replace(INERTIAL3, ""))
    with pytest.raises(ValueError, match="mass and inertia of moving bodies"):
        mujoco.MjModel.from_xml_path(str(tmp_path / "section6.xml"))
    with pytest.raises(ConfigError, match=r"arm\.tip_link: section6\.xml: body 'link3' \(moved by joint 'joint3'\) "
                                          r"has zero mass; every moving body needs an <inertial> with a mass > 0$"):
        load_description(path)


@pytest.mark.parametrize(
    ("xml_edit", "toml_edit", "message"),
    [
        (None, lambda t: t.replace('tip_link = "gripper"', 'tip_link = "griper"'),
         r"v\.toml: arm\.tip_link: 'griper' is not a body or site of section6\.xml \(did you mean 'gripper'\?\)$"),
        (None, lambda t: t.replace('link = "base" ', 'link = "bsae" '),
         r"v\.toml: base\.link: 'bsae' is not a body of section6\.xml \(did you mean 'base'\?\)$"),
        (replace(JOINT3, '<joint name="joint3" axis="0 0 1"/>'), None,
         r"arm\.tip_link: section6\.xml: joint 'joint3' between 'base' and 'gripper' is continuous; the arm's joints "
         r"must be revolute with limits$"),
        (lambda t: t.replace('<joint name="joint3" axis="0 0 1"', '<joint name="joint3" type="slide" axis="0 0 1"'),
         None, r"joint 'joint3' between 'base' and 'gripper' is prismatic"),
        (replace(JOINT3, JOINT3 + '<joint name="joint3b" axis="1 0 0" range="-1 1"/>'), None,
         r"joint 'Composite_joint3' between 'base' and 'gripper' is several joints in one body"),
        (replace(INERTIAL3, INERTIAL3 + '<body name="side_body"><joint name="side" axis="1 0 0" range="-1 1"/>'
                 '<inertial pos="0 0 0" mass="0.1" diaginertia="1e-5 1e-5 1e-5"/></body>'), None,
         r"arm\.tip_link: section6\.xml: the arm branches between 'base' and 'gripper': joint 'side' moves body "
         r"'side_body' off the chain"),
        (None, lambda t: t.replace('link = "camera_optical"', 'link = "link2"'),
         r"camera\.link: section6\.xml: 'link2' moves with joint 'joint2'; the camera must be fixed to the base$"),
        (lambda t: t.replace("<mujoco", "<mujoco><oops/>", 1).replace("</mujoco>", "", 1), None,
         r"v\.toml: mjcf: section6\.xml: not valid XML \(.*line \d+"),
        (replace(JOINT3, JOINT3.replace("/>", ' class="nope"/>')), None,
         r"v\.toml: mjcf: section6\.xml: not an MJCF file Pinocchio can read \("),
        (None, lambda t: t.replace('mjcf = "section6.xml"', 'mjcf = "nope.xml"'), r"v\.toml: mjcf: cannot read .*nope"),
        (None, lambda t: t.replace('mjcf = "section6.xml"', 'mjcf = "section6.xml"\nurdf = "x.urdf"'),
         r"v\.toml: mjcf: a vehicle takes its arm from urdf or from mjcf, not both$"),
    ],
)
def test_bad_mjcf_vehicles_give_one_line_errors(tmp_path, xml_edit, toml_edit, message):
    path = vehicle(tmp_path, xml_edit or (lambda t: t), toml_edit or (lambda t: t))
    with pytest.raises(ConfigError) as info:
        load_description(path)
    text = str(info.value)
    assert "\n" not in text
    assert re.search(message, text), text
