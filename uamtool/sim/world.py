"""MuJoCo world generated from the vehicle description (no hand-kept second copy).

The multirotor is a free body with one thrust actuator per rotor (site actuators: thrust along
the rotor axis plus the drag torque about it); the arm is the description's modified-DH chain of
hinge joints with the description's masses, CoGs and limits, driven by joint servos that
integrate the commanded rates (MuJoCo ``intvelocity``); a
two-finger gripper sits on the end-effector frame; the camera is mounted at ``T_body_cam`` with
the description's intrinsics; every object of the description is a static body ``object_<name>`` with
its ArUco markers as textured quads (images generated with OpenCV from the layout); an object carried
in the gripper is a massless, contact-free body under it that shows its markers too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import cv2
import mujoco
import numpy as np

from uamtool.geometry import Array, make_transform, matrix_to_quat, rotx
from uamtool.model.description import ObjectDescription, VehicleDescription
from uamtool.model.kinematics import dh_transform, link_inertia_radius

__all__ = ["MARKER_BORDER", "World", "build_world", "marker_texture"]

#: White quiet zone around each marker texture, as a fraction of the marker side.
MARKER_BORDER = 0.25
#: Half thickness (m) of a carried object's marker quads (flat boxes, their faces 0.5 mm above the object's).
MARKER_THICKNESS = 0.0002
FINGER_MASS = 0.005
GRIPPER_OPEN = 0.03  # m, finger half-opening
PROPELLER_RADIUS = 0.12  # m, the drawn propeller discs' (at most)


@dataclass(frozen=True)
class World:
    """An MJCF document with its in-memory assets and the poses objects are placed at."""

    xml: str
    assets: dict[str, bytes]
    rotor_positions: Array  # (N, 3) in the body frame
    rotor_spin: Array  # (N,) +1 CCW (seen from above), -1 CW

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

    # --- arm: nested bodies, one per DH frame ---------------------------------------------
    def link_xml(i: int) -> str:
        offset, d, a, alpha = arm.dh[i]
        T = dh_transform(offset, d, a, alpha)
        if i == 0:
            T = arm.T_body_arm @ T
        inertia = 0.4 * arm.masses[i] * link_inertia_radius**2
        # visual capsule from this joint to the next frame's origin
        if i + 1 < arm.dof:
            nxt = dh_transform(*arm.dh[i + 1])[:3, 3]
        else:
            nxt = arm.T_flange_ee[:3, 3]
        seg = ""
        if np.linalg.norm(nxt) > 1e-6:
            seg = (f'<geom type="capsule" fromto="0 0 0 {_vec(nxt)}" size="0.012" rgba="0.35 0.35 0.4 1" '
                   'contype="0" conaffinity="0" group="1" mass="0"/>')
        inner = link_xml(i + 1) if i + 1 < arm.dof else gripper_xml()
        lo, hi = arm.q_low[i], arm.q_high[i]
        return (
            f'<body name="link{i + 1}" {_pose_attrs(T)}>'
            f'<joint name="joint{i + 1}" type="hinge" axis="0 0 1" range="{lo:.17g} {hi:.17g}" damping="0.05" armature="0.01"/>'
            f'<inertial pos="{_vec(arm.coms[i])}" mass="{arm.masses[i]:.17g}" diaginertia="{inertia:.17g} {inertia:.17g} {inertia:.17g}"/>'
            f'<geom type="sphere" size="0.02" rgba="0.2 0.2 0.25 1" contype="0" conaffinity="0" group="1" mass="0"/>'
            f"{seg}{inner}</body>"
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
        f'<intvelocity name="servo{i + 1}" joint="joint{i + 1}" kp="150" kv="3" '
        f'actrange="{arm.q_low[i]:.17g} {arm.q_high[i]:.17g}" ctrlrange="{-arm.max_joint_rate:.17g} {arm.max_joint_rate:.17g}" '
        'forcerange="-30 30"/>'
        for i in range(arm.dof)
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
    return World(xml=xml, assets=assets, rotor_positions=rotor_pos, rotor_spin=spin)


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
