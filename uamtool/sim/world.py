"""MuJoCo world generated from the vehicle description (no hand-kept second copy).

The multirotor is a free body with one thrust actuator per rotor (site actuators: thrust along
the rotor axis plus the drag torque about it, at the description's rotor positions); the arm is
generated from the description's chain ``arm.links`` alone (any number of hinge joints: each
body at its ``T_parent_joint``, its axis, range, mass, CoM and full inertia, its meshes or
primitives sized from its geometry), driven by joint servos that integrate the commanded rates
(MuJoCo ``intvelocity``); a
two-finger gripper sits on the end-effector frame; the camera is mounted at ``T_body_cam`` with
the description's intrinsics; every object of the description is a static body ``object_<name>`` with
its ArUco markers as textured quads (images generated with OpenCV from the layout); an object carried
in the gripper is a massless, contact-free body under it that shows its markers too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import cv2
import mujoco
import numpy as np

from uamtool.errors import ConfigError
from uamtool.geometry import Array, make_transform, matrix_to_quat, rotx
from uamtool.model.description import LinkDescription, ObjectDescription, VehicleDescription

__all__ = ["MARKER_BORDER", "World", "arm_names", "build_world", "marker_texture"]

#: White quiet zone around each marker texture, as a fraction of the marker side.
MARKER_BORDER = 0.25
#: Half thickness (m) of a carried object's marker quads (flat boxes, their faces 0.5 mm above the object's).
MARKER_THICKNESS = 0.0002
FINGER_MASS = 0.005
GRIPPER_OPEN = 0.03  # m, finger half-opening
#: Names of the generated world's own bodies and joints (an arm link's of the same name is renamed: arm_names).
_OWN_BODIES = frozenset({"world", "base", "gripper", "finger_left", "finger_right"})
_OWN_JOINTS = frozenset({"base", "finger_left", "finger_right"})
PROPELLER_RADIUS = 0.12  # m, the drawn propeller discs' (at most)


@dataclass(frozen=True)
class World:
    """An MJCF document with its in-memory assets and the poses objects are placed at."""

    xml: str
    assets: dict[str, bytes]
    rotor_positions: Array  # (N, 3) in the body frame
    rotor_spin: Array  # (N,) +1 CCW (seen from above), -1 CW
    arm_bodies: tuple[str, ...] = ()  # MuJoCo names of the arm's bodies and joints, in chain order (arm_names)
    arm_joints: tuple[str, ...] = ()

    def compile(self) -> mujoco.MjModel:
        return mujoco.MjModel.from_xml_string(self.xml, assets=self.assets)


def marker_texture(dictionary: str, marker_id: int, pixels_per_bit: int = 16) -> bytes:
    """PNG bytes of an ArUco marker with a white quiet zone of :data:`MARKER_BORDER` on each side."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    bits = d.markerSize + 2
    side = bits * pixels_per_bit
    img = cv2.aruco.generateImageMarker(d, marker_id, side, borderBits=1)
    pad = int(round(MARKER_BORDER * side))
    img = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    ok, png = cv2.imencode(".png", img)
    assert ok
    return png.tobytes()


def _vec(v: Array) -> str:
    return " ".join(f"{x:.17g}" for x in np.asarray(v, dtype=float).reshape(-1))


def _pose_attrs(T: Array) -> str:
    return f'pos="{_vec(T[:3, 3])}" quat="{_vec(matrix_to_quat(T[:3, :3]))}"'


def build_world(
    desc: VehicleDescription,
    T_world_objects: dict[str, Array] | None = None,
    timestep: float = 0.001,
    floor_height: float = 0.0,
    carried: dict[str, Array] | None = None,
) -> World:
    """Generate the MJCF of the vehicle, its arm, camera and the placed objects.

    Args:
        desc: the vehicle description (the single source of truth).
        T_world_objects: pose of each object of ``desc.objects`` in the world; objects not
            given are left out.
        timestep: physics step in s (the attitude loop runs at this rate).
        floor_height: z of the floor plane (m).
        carried: objects held in the gripper, each with its pose ``T_ee_obj`` in the EE frame
            (the plugging bar of Section VII); they move with the gripper, have no mass and no
            contacts, and show their markers (the estimator measures the bar beside the base).
    """
    T_world_objects = T_world_objects or {}
    arm, cam = desc.arm, desc.camera
    rotor_pos, spin = desc.rotors.positions, desc.rotors.spin
    assets: dict[str, bytes] = {}
    tex_xml: list[str] = []

    # --- arm: nested bodies, one per link of the description's chain ---------------------
    bodies, joints = arm_names(desc)

    def link_xml(i: int) -> str:
        link = arm.links[i]
        nxt = arm.links[i + 1].T_parent_joint[:3, 3] if i + 1 < arm.dof else arm.T_flange_ee[:3, 3]
        inner = link_xml(i + 1) if i + 1 < arm.dof else gripper_xml()
        return (
            f'<body name="{bodies[i]}" {_pose_attrs(link.T_parent_joint)}>'
            f'<joint name="{joints[i]}" type="hinge" axis="{_vec(link.axis)}" '
            f'range="{link.q_low:.17g} {link.q_high:.17g}" '
            'damping="0.05" armature="0.01"/>'
            f"{_inertial_xml(link, desc.source)}"
            f"{_link_visuals_xml(link, bodies[i], nxt, arm.dh is None, assets, tex_xml)}"
            f"{inner}</body>"
        )

    def gripper_xml() -> str:
        T = arm.T_flange_ee
        fi = 0.4 * FINGER_MASS * 0.01**2
        # the joint range extends past the open position: a finger resting on its range limit would
        # keep a limit constraint (and MuJoCo's constraint solver) active at every physics step
        fingers = "".join(
            f'<body name="finger_{side}" pos="0 0 0.03">'
            f'<joint name="finger_{side}" type="slide" axis="0 {sgn} 0" range="0 {1.2 * GRIPPER_OPEN}" damping="1"/>'
            f'<inertial pos="0 0 0.02" mass="{FINGER_MASS}" diaginertia="{fi} {fi} {fi}"/>'
            f'<geom type="box" pos="0 {sgn * 0.005} 0.02" size="0.004 0.004 0.02" rgba="0.9 0.6 0.1 1" '
            'contype="0" conaffinity="0" group="1" mass="0"/></body>'
            for side, sgn in (("left", 1), ("right", -1))
        )
        palm = ('<geom type="box" pos="0 0 0.015" size="0.012 0.04 0.006" rgba="0.9 0.6 0.1 1" '
                'contype="0" conaffinity="0" group="1" mass="0"/>')
        held = "".join(_object_xml(name, desc.objects[name], T_ee_obj, assets, tex_xml, massless=True)
                       for name, T_ee_obj in (carried or {}).items())
        return (f'<site name="ee" {_pose_attrs(T)} size="0.005"/>'
                f'<body name="gripper" {_pose_attrs(T)}>{palm}{fingers}{held}</body>')

    # --- camera: MuJoCo cameras look along -z with y up; the optical frame has z forward, y down
    R_body_mjcam = cam.T_body_cam[:3, :3] @ rotx(math.pi)
    fovy = math.degrees(2.0 * math.atan(0.5 * cam.height / cam.K[1, 1]))
    camera_xml = (f'<camera name="camera" pos="{_vec(cam.T_body_cam[:3, 3])}" '
                  f'quat="{_vec(matrix_to_quat(R_body_mjcam))}" fovy="{fovy:.17g}"/>'
                  f'<site name="camera_optical" {_pose_attrs(cam.T_body_cam)} size="0.01"/>')

    # one arm per distinct rotor position in the base plane (a coaxial pair shares one); the
    # propeller discs shrink where neighbours would overlap
    hubs: dict[tuple[float, float], Array] = {}
    for p in rotor_pos:
        hubs.setdefault((p[0], p[1]), p * [1, 1, 0])
    hub = list(hubs.values())
    gaps = [np.linalg.norm(a - b) for i, a in enumerate(hub) for b in hub[i + 1:]]
    disc = min(PROPELLER_RADIUS, 0.45 * min(gaps, default=np.inf))
    rotors_xml = "".join(
        f'<site name="rotor{k}" pos="{_vec(p)}" size="0.01"/>'
        f'<geom type="cylinder" pos="{_vec(p + [0, 0, 0.01])}" size="{disc:.17g} 0.004" rgba="0.1 0.1 0.1 0.5" '
        'contype="0" conaffinity="0" group="1" mass="0"/>'
        for k, p in enumerate(rotor_pos)
    )
    arms_xml = "".join(
        f'<geom type="capsule" fromto="0 0 0 {_vec(p)}" size="0.012" rgba="0.15 0.15 0.15 1" '
        'contype="0" conaffinity="0" group="1" mass="0"/>'
        for p in hub
    )
    I = desc.base.inertia
    base_xml = (
        f'<body name="base" pos="0 0 1"><freejoint name="base"/>'
        f'<inertial pos="0 0 0" mass="{desc.base.mass:.17g}" diaginertia="{_vec(I)}"/>'
        f'<geom name="base" type="box" size="{_vec(0.5 * desc.base.size * [0.5, 0.5, 1])}" rgba="0.2 0.3 0.6 1" mass="0"/>'
        f'<site name="imu" pos="0 0 0" size="0.01"/>'
        f"{rotors_xml}{arms_xml}{camera_xml}{link_xml(0)}</body>"
    )

    objects_xml = "".join(
        _object_xml(name, desc.objects[name], T, assets, tex_xml) for name, T in T_world_objects.items()
    )
    n_rot = len(rotor_pos)
    k = desc.rotors.torque_coefficient
    tau = max(desc.rotors.time_constant, 1e-4)
    actuators = "".join(
        f'<general name="rotor{i}" site="rotor{i}" gear="0 0 1 0 0 {spin[i] * k:.17g}" ctrlrange="0 {desc.rotors.max_thrust:.17g}" '
        f'dyntype="filter" dynprm="{tau:.17g}"/>'
        for i in range(n_rot)
    )
    actuators += "".join(
        # integrated-velocity servos: ctrl is q_dot*, MuJoCo integrates it into the position
        # reference (the actuator's activation, clamped to the joint limits) and tracks it
        f'<intvelocity name="servo{i + 1}" joint="{joints[i]}" kp="150" kv="3" '
        f'actrange="{link.q_low:.17g} {link.q_high:.17g}" ctrlrange="{-link.max_rate:.17g} {link.max_rate:.17g}" '
        'forcerange="-30 30"/>'
        for i, link in enumerate(arm.links)
    )
    actuators += "".join(
        f'<position name="finger_{s}" joint="finger_{s}" kp="20" kv="0.5" ctrlrange="0 {GRIPPER_OPEN}"/>' for s in ("left", "right")
    )
    xml = f"""<mujoco model={quoteattr(desc.name)}>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep:.17g}" integrator="implicitfast" gravity="0 0 -9.81"/>
  <!-- offsamples=0: no multisample anti-aliasing, which halves the CPU (llvmpipe) render time -->
  <visual><global offwidth="{max(cam.width, 640)}" offheight="{max(cam.height, 480)}"/>
    <quality shadowsize="0" offsamples="0"/><headlight ambient="0.5 0.5 0.5" diffuse="0.4 0.4 0.4"/></visual>
  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.55 0.55 0.5" rgb2="0.45 0.45 0.4" width="512" height="512"/>
    <material name="floor" texture="floor" texrepeat="10 10"/>
    {''.join(tex_xml)}
  </asset>
  <worldbody>
    <light directional="true" pos="0 0 5" dir="0 0 -1" diffuse="0.6 0.6 0.6" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 {floor_height:.17g}" size="20 20 0.1" material="floor"/>
    {base_xml}
    {objects_xml}
  </worldbody>
  <actuator>{actuators}</actuator>
  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accel" site="imu"/>
  </sensor>
</mujoco>
"""
    return World(xml=xml, assets=assets, rotor_positions=rotor_pos, rotor_spin=spin, arm_bodies=bodies,
                 arm_joints=joints)


def arm_names(desc: VehicleDescription) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The MuJoCo names of the arm's bodies and joints: the description's (``links[i].body`` and
    ``.joint``), with ``arm_`` in front of any the generated world already uses for its own
    elements (``base``, ``gripper``, ``finger_left``/``_right``, ``object_*``)."""
    def free(name: str, taken: frozenset[str]) -> str:
        return f"arm_{name}" if name in taken or name.startswith("object_") else name
    return (tuple(free(ln.body, _OWN_BODIES) for ln in desc.arm.links),
            tuple(free(ln.joint, _OWN_JOINTS) for ln in desc.arm.links))


def _inertial_xml(link: LinkDescription, source: str) -> str:
    """The link's mass, CoM and inertia (about the CoM, joint-frame axes): ``diaginertia`` when the
    matrix is diagonal in the joint frame, ``fullinertia`` otherwise.

    Raises:
        ConfigError: naming the link, for an inertia no rigid body has (a principal moment <= 0, or
            one larger than the sum of the other two), which MuJoCo refuses to simulate.
    """
    I = np.asarray(link.inertia, dtype=float)
    moments = np.linalg.eigvalsh(0.5 * (I + I.T))
    if moments[0] <= max(1e-15, 1e-12 * moments[2]) or moments[2] > (moments[0] + moments[1]) * (1.0 + 1e-9):
        raise ConfigError(f"{source}: arm link {link.body!r}: its inertia (principal moments "
                          f"{', '.join(f'{x:.6g}' for x in moments)} kg m^2) is not a rigid body's (each must be > 0 "
                          "and at most the sum of the other two); the simulator cannot fly it (fix the link's inertia)")
    if np.array_equal(I, np.diag(np.diag(I))):
        inertia = f'diaginertia="{_vec(np.diag(I))}"'
    else:
        inertia = f'fullinertia="{_vec([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"'
    return f'<inertial pos="{_vec(link.com)}" mass="{link.mass:.17g}" {inertia}/>'


def _link_visuals_xml(link: LinkDescription, body: str, next_origin: Array, sized_from_inertia: bool,
                      assets: dict[str, bytes], asset_xml: list[str]) -> str:
    """A link's visual geometry (massless, no contacts): its meshes as MuJoCo mesh assets, or, for a link
    without one, a sphere at the joint and a capsule to the next joint's origin (or the flange);
    with ``sized_from_inertia`` (arms not from a DH table), a link whose next origin coincides with its
    joint gets the ellipsoid of uniform density with its mass and inertia instead of the capsule."""
    flags = 'contype="0" conaffinity="0" group="1" mass="0"'
    meshes = [v for v in link.visuals if v.mesh is not None]
    out = []
    for k, v in enumerate(meshes):
        name = f"{body}_visual{k}"
        file = f"{name}{Path(v.mesh).suffix.lower()}"
        assets[file] = Path(v.mesh).read_bytes()
        asset_xml.append(f'<mesh name="{name}" file="{file}" scale="{_vec(v.scale)}"/>')
        out.append(f'<geom type="mesh" mesh="{name}" {_pose_attrs(v.T_joint_visual)} rgba="0.35 0.35 0.4 1" {flags}/>')
    if meshes:
        return "".join(out)
    out.append(f'<geom type="sphere" size="0.02" rgba="0.2 0.2 0.25 1" {flags}/>')
    if np.linalg.norm(next_origin) > 1e-6:
        out.append(f'<geom type="capsule" fromto="0 0 0 {_vec(next_origin)}" size="0.012" rgba="0.35 0.35 0.4 1" '
                   f'{flags}/>')
    elif sized_from_inertia:
        # a solid ellipsoid of semi-axes a_i has I_i = m (a_j^2 + a_k^2) / 5 about its principal axes
        moments, axes = np.linalg.eigh(np.asarray(link.inertia, dtype=float))
        if np.linalg.det(axes) < 0:
            axes[:, 2] = -axes[:, 2]
        semi = np.sqrt(np.maximum(2.5 / link.mass * (moments.sum() - 2.0 * moments), 0.0))
        semi = np.clip(semi, 0.005, 0.5)
        T = make_transform(axes, link.com)
        out.append(f'<geom type="ellipsoid" {_pose_attrs(T)} size="{_vec(semi)}" rgba="0.35 0.35 0.4 1" {flags}/>')
    return "".join(out)


def _object_xml(name: str, obj: ObjectDescription, T_parent_obj: Array, assets: dict[str, bytes], tex_xml: list[str],
                massless: bool = False) -> str:
    """An object: its box and one textured quad per marker, slightly above the marker plane.

    ``massless``: a carried object, whose box has neither mass nor contacts (the quads never have).
    """
    quads = []
    for m in obj.markers:
        tex = f"object_{name}_marker{m.id}"
        assets[f"{tex}.png"] = marker_texture(obj.dictionary, m.id)
        tex_xml.append(f'<texture name="{tex}" type="2d" file="{tex}.png"/>'
                       f'<material name="{tex}" texture="{tex}" texrepeat="1 1" specular="0" shininess="0"/>')
        half = 0.5 * m.size * (1.0 + 2.0 * MARKER_BORDER)
        T = m.T_obj_marker @ make_transform(np.eye(3), [0.0, 0.0, 0.0005])
        # MuJoCo allows planes in static bodies only: a moving (carried) object's quads are flat boxes
        kind, depth = ("box", f"{MARKER_THICKNESS:.17g}") if massless else ("plane", "0.001")
        quads.append(f'<geom name="{tex}" type="{kind}" {_pose_attrs(T)} size="{half:.17g} {half:.17g} {depth}" '
                     f'material="{tex}" contype="0" conaffinity="0" mass="0"/>')
    box_extra = ' mass="0" contype="0" conaffinity="0"' if massless else ""
    return (f'<body name="object_{name}" {_pose_attrs(T_parent_obj)}>'
            f'<geom name="object_{name}" type="box" size="{_vec(0.5 * obj.size)}" rgba="0.7 0.7 0.72 1"{box_extra}/>'
            f'{"".join(quads)}</body>')
