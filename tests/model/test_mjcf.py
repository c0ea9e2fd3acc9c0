"""MJCF vehicles: a hand-written MJCF of the Section VI vehicle equals its DH model; bad MJCF arms give
one-line errors naming the body, site or joint."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool.errors import ConfigError
from uamtool.model import UamModel
from uamtool.model.description import load_description

from .helpers import DATA, DH, assert_same_model, configs

MJCF = UamModel.from_file(DATA / "section6_mjcf.toml")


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


@pytest.mark.parametrize(
    ("xml_edit", "toml_edit", "message"),
    [
        (None, lambda t: t.replace('tip_link = "gripper"', 'tip_link = "griper"'),
         r"v\.toml: arm\.tip_link: 'griper' is not a body or site of section6\.xml \(did you mean 'gripper'\?\)$"),
        (lambda t: t.replace('<joint name="joint3" axis="0 0 1" range="-2.6179938779914944 0.5235987755982988"/>',
                             '<joint name="joint3" axis="0 0 1"/>'), None,
         r"arm\.tip_link: section6\.xml: joint 'joint3' between 'base' and 'gripper' is continuous \(hinge without "
         r"range\); the arm's joints must be hinges with a range$"),
        (lambda t: t.replace('<joint name="joint3" axis="0 0 1"', '<joint name="joint3" type="slide" axis="0 0 1"'),
         None, r"joint 'joint3' between 'base' and 'gripper' is prismatic \(slide\)"),
        (lambda t: t.replace('<inertial pos="0 -0.1 0" mass="0.2" diaginertia="7.2e-05 7.2e-05 7.2e-05"/>',
                             '<inertial pos="0 -0.1 0" mass="0.2" diaginertia="7.2e-05 7.2e-05 7.2e-05"/><body '
                             'name="side_body"><joint name="side" axis="1 0 0" range="-1 1"/><inertial pos="0 0 0" '
                             'mass="0.1" diaginertia="1e-5 1e-5 1e-5"/></body>'), None,
         r"arm\.tip_link: section6\.xml: the arm branches between 'base' and 'gripper': joint 'side' moves body "
         r"'side_body' off the chain"),
        (None, lambda t: t.replace('link = "camera_optical"', 'link = "link2"'),
         r"camera\.link: section6\.xml: 'link2' moves with joint 'joint2'; the camera must be fixed to the base$"),
        (lambda t: t.replace("<mujoco", "<mujoco><oops/>", 1).replace("</mujoco>", "", 1), None,
         r"v\.toml: mjcf: section6\.xml: not an MJCF file MuJoCo can read"),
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
