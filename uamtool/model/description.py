"""The vehicle description: one TOML file, the single source of truth for Pinocchio and MuJoCo.

:func:`parse_description` validates a parsed TOML document against :data:`VEHICLE_TABLE` (the
strict reader of :mod:`uamtool.config`) and returns a frozen :class:`VehicleDescription`; every
error is a :class:`~uamtool.errors.ConfigError` that names the file and the offending field
(``arm.masses[2]: must be > 0, got -0.1``; ``rotors.time_constnt: unknown key (did you mean
'time_constant'?)``).

The arm is a chain of :class:`LinkDescription` (joint placement, axis, limits, mass, CoG,
inertia, visuals), the one thing Pinocchio, the MuJoCo world and the exports build from. It comes
from a modified-DH table (:func:`dh_arm`, the only conversion of one), a URDF
(:mod:`uamtool.model.urdf`) or an MJCF file (:mod:`uamtool.model.mjcf`); docs/vehicles.md has
the keys of each.
"""

from __future__ import annotations

import logging
import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from uamtool import config
from uamtool.errors import ConfigError
from uamtool.geometry import Array, make_transform, rotx, rotz, rpy_to_matrix
from uamtool.model.rotors import ROTORS_TABLE, RotorDescription, rotor_description

__all__ = [
    "BUILTIN_VEHICLES",
    "MIN_ARM_JOINTS",
    "ArmDescription",
    "BaseDescription",
    "CameraDescription",
    "LinkDescription",
    "MarkerDescription",
    "OBJECT_TABLE",
    "ObjectDescription",
    "RotorDescription",
    "VEHICLE_TABLE",
    "VehicleDescription",
    "Visual",
    "builtin_path",
    "dh_arm",
    "dh_transform",
    "link_inertia_radius",
    "load_description",
    "parse_description",
    "parse_objects",
]

log = logging.getLogger(__name__)

BUILTIN_VEHICLES = {"section6-quadrotor": "section6_quadrotor.toml", "arcas-octorotor": "arcas_octorotor.toml"}
_LENGTH_REF = re.compile(r"^\s*([+-]?)\s*([A-Za-z_][A-Za-z0-9_]*)\s*$")

#: DH links are modelled as solid spheres of this radius (m) about their CoG for the inertia; only
#: the masses and CoG positions enter the paper's tasks.
link_inertia_radius = 0.03


def dh_transform(theta: float, d: float, a: float, alpha: float) -> Array:
    """Modified (Craig) DH: ``T_{i-1,i} = RotX(alpha) TransX(a) RotZ(theta) TransZ(d)``."""
    T = np.eye(4)
    T[:3, :3] = rotx(alpha) @ rotz(theta)
    T[:3, 3] = np.array([a, 0.0, 0.0]) + rotx(alpha) @ np.array([0.0, 0.0, d])
    return T


@dataclass(frozen=True)
class BaseDescription:
    """Rigid multirotor base: mass (kg), principal inertia about its CoG (kg m^2), box size (m)."""

    mass: float
    inertia: Array
    size: Array


@dataclass(frozen=True)
class Visual:
    """Visual geometry of one link, for the simulator's scene (optional).

    Attributes
    ----------
    mesh : Path or None
        Resolved mesh file MuJoCo can read (``.stl``, ``.obj``, ``.msh``); None: a primitive shape
        sized from the link's inertia and joint offsets stands in.
    T_joint_visual : (4, 4) array
        Pose of the mesh frame in the link's joint frame.
    scale : (3,) array
        Mesh scale along its own axes.
    """

    mesh: Path | None
    T_joint_visual: Array
    scale: Array


@dataclass(frozen=True)
class LinkDescription:
    """One revolute joint of the arm and the rigid body it moves.

    Attributes
    ----------
    joint, body : str
        Names of the joint (``joint1``.. for a DH arm; the URDF/MJCF names otherwise) and its body.
    T_parent_joint : (4, 4) array
        The joint frame at q = 0 in the previous joint's frame (the first link's: in the body frame B).
    axis : (3,) array
        Unit rotation axis in the joint frame (z for a DH arm).
    q_low, q_high : float
        Position limits (rad).
    max_rate : float
        Velocity limit (rad/s).
    mass : float
        Mass of the body (kg), everything rigidly attached to it included.
    com : (3,) array
        Its centre of mass in the joint frame (m).
    inertia : (3, 3) array
        Its rotational inertia about the centre of mass, joint-frame axes (kg m^2).
    visuals : tuple of Visual
        Optional visual geometry.
    """

    joint: str
    body: str
    T_parent_joint: Array
    axis: Array
    q_low: float
    q_high: float
    max_rate: float
    mass: float
    com: Array
    inertia: Array
    visuals: tuple[Visual, ...] = ()


@dataclass(frozen=True)
class ArmDescription:
    """The arm: a serial chain of revolute joints from the body frame B to the end effector E.

    Every consumer (Pinocchio, the MuJoCo world, exports) builds from ``links``. The DH table
    (``dh``, ``lengths``, ``T_body_arm``) is kept for display only, and is None for a URDF/MJCF arm.

    Attributes
    ----------
    links : tuple of LinkDescription
        The joints and bodies in chain order.
    T_flange_ee : (4, 4) array
        The end-effector frame E in the last joint's frame.
    q_initial : (nu,) array
        Initial joint angles (rad).
    max_joint_rate : float
        Joint rate bound of the controller (rad/s).
    q_low, q_high : (nu,) arrays
        The joint limits. Derived from ``links`` when not given; given (``dataclasses.replace(arm,
        q_low=...)``), they replace the links' limits, so the two always agree. (To replace the
        links with their own limits, pass ``q_low=None, q_high=None`` too.)
    dh : (nu, 4) array or None
        Modified (Craig) DH rows ``(theta_offset, d, a_{i-1}, alpha_{i-1})`` of a DH arm (rad, m).
    lengths : dict or None
        The named link lengths of a DH arm (m).
    T_body_arm : (4, 4) array or None
        The DH arm's frame {0} in B.
    """

    links: tuple[LinkDescription, ...]
    T_flange_ee: Array
    q_initial: Array
    max_joint_rate: float
    q_low: Array | None = None
    q_high: Array | None = None
    dh: Array | None = None
    lengths: dict[str, float] | None = None
    T_body_arm: Array | None = None

    def __post_init__(self) -> None:
        low = np.array([ln.q_low for ln in self.links]) if self.q_low is None else np.asarray(self.q_low, float)
        high = np.array([ln.q_high for ln in self.links]) if self.q_high is None else np.asarray(self.q_high, float)
        links = tuple(ln if (ln.q_low, ln.q_high) == (lo, hi) else replace(ln, q_low=float(lo), q_high=float(hi))
                      for ln, lo, hi in zip(self.links, low, high, strict=True))
        object.__setattr__(self, "links", links)
        object.__setattr__(self, "q_low", low)
        object.__setattr__(self, "q_high", high)

    @property
    def dof(self) -> int:
        """Number of arm joints nu."""
        return len(self.links)

    @property
    def masses(self) -> Array:
        """Link masses (kg), (nu,)."""
        return np.array([ln.mass for ln in self.links])

    @property
    def coms(self) -> Array:
        """Link centres of mass in their joint frames (m), (nu, 3)."""
        return np.array([ln.com for ln in self.links]).reshape(-1, 3)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(ln.joint for ln in self.links)

    @property
    def reach(self) -> float:
        """Length of the arm (m): the joint-to-joint offsets from the first joint to E, summed (the
        farthest E can be from the first joint)."""
        offsets = [ln.T_parent_joint[:3, 3] for ln in self.links[1:]] + [self.T_flange_ee[:3, 3]]
        return float(sum(np.linalg.norm(t) for t in offsets))


@dataclass(frozen=True)
class CameraDescription:
    """Pinhole camera rigidly mounted on the base (``T_body_cam``), OpenCV plumb_bob distortion."""

    T_body_cam: Array
    width: int
    height: int
    K: Array
    distortion: Array
    rate_hz: float


@dataclass(frozen=True)
class MarkerDescription:
    """A square marker: dictionary id, side (m), and its pose in the object frame."""

    id: int
    size: float
    T_obj_marker: Array


@dataclass(frozen=True)
class ObjectDescription:
    """An object with markers (target bar, plugging base): layout and the gripper's grasp pose."""

    name: str
    dictionary: str
    size: Array
    markers: tuple[MarkerDescription, ...]
    T_obj_grasp: Array


@dataclass(frozen=True)
class VehicleDescription:
    """Everything uamtool knows about one UAM and the objects it works with."""

    name: str
    description: str
    base: BaseDescription
    rotors: RotorDescription
    arm: ArmDescription
    camera: CameraDescription
    objects: dict[str, ObjectDescription] = field(default_factory=dict)
    source: str = "<memory>"

    @property
    def total_mass(self) -> float:
        return self.base.mass + float(self.arm.masses.sum())


def builtin_path(name: str) -> Path:
    """Path of a shipped vehicle description (``section6-quadrotor``, ``arcas-octorotor``)."""
    if name not in BUILTIN_VEHICLES:
        raise ConfigError(f"unknown vehicle {name!r}; built-in vehicles: {', '.join(BUILTIN_VEHICLES)}")
    return Path(str(resources.files("uamtool.model") / "vehicles" / BUILTIN_VEHICLES[name]))


def load_description(path: str | Path) -> VehicleDescription:
    """Read and validate a vehicle description TOML file, or a built-in name."""
    if str(path) in BUILTIN_VEHICLES:
        path = builtin_path(str(path))
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read vehicle description ({exc.strerror})") from exc
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from exc
    return parse_description(doc, source=str(path))


def _pose(prefix: str) -> dict[str, config.Field]:
    """``<prefix>translation`` (m) and ``<prefix>rpy_deg``, both [0, 0, 0] by default."""
    return {f"{prefix}translation": config.optional(config.vector(3), [0.0, 0.0, 0.0]),
            f"{prefix}rpy_deg": config.optional(config.vector(3), [0.0, 0.0, 0.0])}


_POSITIVE, _ANY = config.Number(gt=0.0), config.Number()
_NUMBERS = config.Array(_ANY)
_LENGTH = config.Either((_ANY, config.String()))  # a number (m) or a name from arm.lengths, optionally signed
_MARKER = config.Table({"id": config.required(config.Integer(ge=0)), "size": config.required(_POSITIVE), **_pose("")})
#: An object with markers (``[objects.<name>]`` of a description or a topic map, a layout file).
OBJECT_TABLE = config.Table({
    "dictionary": config.optional(config.String(), "DICT_4X4_50"),
    "size": config.optional(config.vector(3, gt=0.0), [0.1, 0.1, 0.1]),
    "markers": config.required(config.Array(_MARKER, min_length=1)),
    **_pose("grasp_"),
})
#: A vehicle description (see ``vehicles/*.toml`` and docs/vehicles.md). Which keys a vehicle needs
#: depends on where its arm comes from (a DH table, ``urdf`` or ``mjcf``); :func:`parse_description`
#: checks that.
VEHICLE_TABLE = config.Table({
    "name": config.required(config.String()),
    "description": config.optional(config.String(empty=True), ""),
    "urdf": config.optional(config.String()),
    "mjcf": config.optional(config.String()),
    "package_dirs": config.optional(config.Array(config.String())),
    "base": config.required(config.Table({"link": config.optional(config.String()),
                                          "mass": config.optional(_POSITIVE),
                                          "inertia": config.optional(config.vector(3, gt=0.0)),
                                          "size": config.optional(config.vector(3, gt=0.0))})),
    "rotors": config.required(ROTORS_TABLE),
    "arm": config.required(config.Table({
        **_pose("mount_"),
        "lengths": config.optional(config.Table(extra=config.Number(ge=0.0))),
        "dh": config.optional(config.Array(config.Table({
            "theta_offset_deg": config.required(_ANY), "d": config.required(_LENGTH), "a": config.required(_LENGTH),
            "alpha_deg": config.required(_ANY)}), min_length=1)),
        "masses": config.optional(config.Array(_POSITIVE)),
        "coms": config.optional(config.Array(config.vector(3))),
        "q_low_deg": config.optional(_NUMBERS),
        "q_high_deg": config.optional(_NUMBERS),
        "tip_link": config.optional(config.String()),
        "q_initial_deg": config.optional(_NUMBERS),
        "max_joint_rate": config.optional(_POSITIVE, 2.0),
        **_pose("tool_"),
    })),
    "camera": config.required(config.Table({
        "link": config.optional(config.String()),
        **_pose("mount_"),
        "width": config.required(config.Integer(gt=0)),
        "height": config.required(config.Integer(gt=0)),
        "fx": config.required(_POSITIVE), "fy": config.required(_POSITIVE),
        "cx": config.required(_ANY), "cy": config.required(_ANY),
        "distortion": config.optional(config.vector(5), [0.0] * 5),
        "rate_hz": config.required(_POSITIVE),
    })),
    "objects": config.optional(config.Table(extra=OBJECT_TABLE), {}),
})
#: The arm keys of a DH vehicle (none of them with ``urdf``/``mjcf``).
_DH_KEYS = ("lengths", "dh", "masses", "coms", "q_low_deg", "q_high_deg")
#: Fewest arm joints for the main task, the full gripper pose: 4 + nu >= 6.
MIN_ARM_JOINTS = 2
#: A URDF/MJCF base whose CoG is farther than this (m) from its link's origin is warned about.
BASE_COG_TOLERANCE = 0.01


def _transform(t: dict[str, Any], prefix: str) -> Array:
    return make_transform(rpy_to_matrix(np.radians(t[f"{prefix}rpy_deg"])), np.array(t[f"{prefix}translation"]))


def parse_description(doc: dict[str, Any], source: str = "<memory>") -> VehicleDescription:
    """Validate a parsed vehicle description document (see ``vehicles/*.toml`` and docs/vehicles.md).

    ``urdf``/``mjcf`` paths and ``package_dirs`` are relative to the directory of ``source``
    (the working directory for ``<memory>``).
    """
    ctx = config.Context(source)
    v = config.validate(VEHICLE_TABLE, doc, ctx)
    robot = [k for k in ("urdf", "mjcf") if k in v]
    if len(robot) == 2:
        raise ctx.fail("mjcf", "a vehicle takes its arm from urdf or from mjcf, not both")
    if robot:
        base, arm, T_body_cam_link = _robot_vehicle(ctx, v, doc, robot[0])
    else:
        base, arm, T_body_cam_link = _dh_vehicle(ctx, v)
    return VehicleDescription(
        name=v["name"],
        description=v["description"],
        base=base,
        rotors=rotor_description(ctx, v["rotors"], base.size),
        arm=arm,
        camera=_camera(v["camera"], T_body_cam_link),
        objects={k: _object(ctx, k, t) for k, t in v["objects"].items()},
        source=source,
    )


def _dh_vehicle(ctx: config.Context, v: dict[str, Any]) -> tuple[BaseDescription, ArmDescription, Array]:
    """Base, arm and camera link of a vehicle whose arm is a DH table."""
    for table, keys in (("base", ("mass", "inertia", "size")), ("arm", _DH_KEYS)):
        for key in keys:
            if key not in v[table]:
                raise ctx.fail(f"{table}.{key}", "missing required field")
    for key in ("base.link", "arm.tip_link", "camera.link"):
        table, name = key.split(".")
        if name in v[table]:
            raise ctx.fail(key, "names a link of a robot file: only with urdf or mjcf")
    if "package_dirs" in v:
        raise ctx.fail("package_dirs", "where a URDF's meshes resolve: only with urdf")
    b = v["base"]
    base = BaseDescription(mass=b["mass"], inertia=np.array(b["inertia"]), size=np.array(b["size"]))
    return base, _arm(ctx, v["arm"]), np.eye(4)


def _robot_vehicle(ctx: config.Context, v: dict[str, Any], doc: dict[str, Any],
                   kind: str) -> tuple[BaseDescription, ArmDescription, Array]:
    """Base, arm and camera link of a vehicle whose arm (and maybe base) comes from a URDF or MJCF file."""
    t, b = v["arm"], v["base"]
    if kind == "mjcf" and "package_dirs" in v:
        raise ctx.fail("package_dirs", "only with urdf (an MJCF file resolves its meshes through its own meshdir)")
    for key in _DH_KEYS:
        if key in t:
            raise ctx.fail(f"arm.{key}", f"not used with {kind}: the {kind.upper()} file gives the arm")
    if "tip_link" not in t:
        raise ctx.fail("arm.tip_link", f"missing required field (the end effector's link in the {kind.upper()} file)")
    alone = "link" not in b
    mount_given = [k for k in ("mount_translation", "mount_rpy_deg") if k in doc.get("arm", {})]
    if mount_given and not alone:
        raise ctx.fail(f"arm.{mount_given[0]}", f"only for an arm alone (no base.link): the {kind.upper()} file "
                       f"places the arm on base {b['link']!r}")
    for key in ("mass", "inertia"):
        if alone and key not in b:
            raise ctx.fail(f"base.{key}", f"missing required field (without base.link the {kind.upper()} file is "
                           f"the arm alone and does not describe the base)")
    here = Path(ctx.source).parent if ctx.source != "<memory>" else Path.cwd()
    path = here / v[kind]
    package_dirs = [here / d for d in v.get("package_dirs", ["."])]
    # imported here: the readers import this module, and bring Pinocchio, which DH vehicles do not need
    if kind == "urdf":
        from uamtool.model.urdf import read_urdf_chain as read
    else:
        from uamtool.model.mjcf import read_mjcf_chain as read
    chain = read(path, ctx, base_link=b.get("link"), tip_link=t["tip_link"], camera_link=v["camera"].get("link"),
                 package_dirs=package_dirs, T_body_root=_transform(t, "mount_"), max_joint_rate=t["max_joint_rate"])
    links = chain.links
    nu = len(links)
    _check_dof(ctx, "arm.tip_link", nu)
    q_low, q_high = np.array([ln.q_low for ln in links]), np.array([ln.q_high for ln in links])
    if "q_initial_deg" in t and len(t["q_initial_deg"]) != nu:
        raise ctx.fail("arm.q_initial_deg", f"must have {nu} entries, got {len(t['q_initial_deg'])} (one per joint "
                       f"of {', '.join(ln.joint for ln in links)})")
    q_initial = np.radians(t["q_initial_deg"]) if "q_initial_deg" in t else 0.5 * (q_low + q_high)
    for i, ln in enumerate(links):
        if not ln.q_low <= q_initial[i] <= ln.q_high:
            raise ctx.fail(f"arm.q_initial_deg[{i}]", f"{math.degrees(q_initial[i]):g} is outside the limits of joint "
                           f"{ln.joint!r} [{math.degrees(ln.q_low):g}, {math.degrees(ln.q_high):g}]")
    arm = ArmDescription(links=links, T_flange_ee=chain.T_last_tip @ _transform(t, "tool_"), q_initial=q_initial,
                         max_joint_rate=min([ln.max_rate for ln in links], default=t["max_joint_rate"]))
    mass = b["mass"] if "mass" in b else chain.base_mass
    offset = float(np.linalg.norm(chain.base_com))
    if not alone and "mass" not in b and offset > BASE_COG_TOLERANCE:
        log.warning("%s: the base's centre of mass in %s is %.1f cm from link %r; uamtool takes the body frame B at "
                    "the base's CoG (move the link's origin there, or give base.mass and base.inertia)", ctx.source,
                    path.name, 100 * offset, b["link"])
    if not mass > 0.0:
        raise ctx.fail("base.link", f"link {b['link']!r} of {path.name} (with everything fixed to it) has zero mass; "
                       f"give base.mass and base.inertia")
    inertia = np.array(b["inertia"]) if "inertia" in b else np.diag(chain.base_inertia).copy()
    if "inertia" not in b and not (inertia > 0.0).all():
        raise ctx.fail("base.link", f"link {b['link']!r} of {path.name} has a degenerate inertia {inertia.tolist()}; "
                       f"give base.inertia")
    size = np.array(b["size"]) if "size" in b else _box_of_inertia(mass, inertia)
    return BaseDescription(mass=mass, inertia=inertia, size=size), arm, (
        np.eye(4) if chain.T_body_camera is None else chain.T_body_camera)


def _check_dof(ctx: config.Context, key: str, nu: int) -> None:
    """Refuse an arm too short for the main task, the full gripper pose (4 + nu >= 6)."""
    if nu < MIN_ARM_JOINTS:
        raise ctx.fail(key, f"the full gripper pose needs at least {MIN_ARM_JOINTS} arm joints (4 + nu >= 6); this "
                       f"arm has {nu}")


def _box_of_inertia(mass: float, inertia: Array) -> Array:
    """Sides (m) of the uniform box of this mass and principal inertia (0.05 m where it has none)."""
    total = inertia.sum()
    sq = np.array([6.0 * (total - 2.0 * inertia[k]) / mass for k in range(3)])
    return np.sqrt(np.where(sq > 0.05**2, sq, 0.05**2))


def parse_objects(doc: dict[str, Any], source: str = "<memory>") -> dict[str, ObjectDescription]:
    """Objects with markers from a ``name = {dictionary, markers, ...}`` table (topic maps use this too)."""
    ctx = config.Context(source)
    tables = config.validate(config.Table(extra=OBJECT_TABLE), doc, ctx, "objects")
    return {k: _object(ctx, k, t) for k, t in tables.items()}


def _arm(ctx: config.Context, t: dict[str, Any]) -> ArmDescription:
    lengths = t["lengths"]
    nu = len(t["dh"])
    _check_dof(ctx, "arm.dh", nu)
    dh = np.array([[math.radians(row["theta_offset_deg"]), _length(ctx, row["d"], f"arm.dh[{i}].d", lengths),
                    _length(ctx, row["a"], f"arm.dh[{i}].a", lengths), math.radians(row["alpha_deg"])]
                   for i, row in enumerate(t["dh"])])
    for key in ("masses", "coms", "q_low_deg", "q_high_deg", "q_initial_deg"):
        if key in t and len(t[key]) != nu:
            raise ctx.fail(f"arm.{key}", f"must have {nu} entries, got {len(t[key])} (one per arm.dh row)")
    q_low, q_high = np.radians(t["q_low_deg"]), np.radians(t["q_high_deg"])
    for i in range(nu):
        if not q_low[i] < q_high[i]:
            raise ctx.fail(f"arm.q_low_deg[{i}]", f"joint {i + 1} limit low {t['q_low_deg'][i]:g} must be below high "
                           f"{t['q_high_deg'][i]:g} (arm.q_high_deg[{i}])")
    q_initial = np.radians(t["q_initial_deg"]) if "q_initial_deg" in t else 0.5 * (q_low + q_high)
    for i in range(nu):
        if not q_low[i] <= q_initial[i] <= q_high[i]:
            raise ctx.fail(f"arm.q_initial_deg[{i}]", f"{math.degrees(q_initial[i]):g} is outside the joint limits")
    return dh_arm(dh, np.array(t["masses"]), np.array(t["coms"]), q_low, q_high, q_initial, t["max_joint_rate"],
                  _transform(t, "mount_"), _transform(t, "tool_"), lengths)


def dh_arm(dh: Array, masses: Array, coms: Array, q_low: Array, q_high: Array, q_initial: Array,
           max_joint_rate: float, T_body_arm: Array, T_flange_ee: Array,
           lengths: dict[str, float] | None = None) -> ArmDescription:
    """The arm chain of a modified (Craig) DH table, the one conversion of a DH arm into links.

    Link i is ``joint{i}``/``link{i}`` about z of DH frame {i}; the first joint frame is
    ``T_body_arm @ dh_transform(row 1)``; ``coms[i]`` is in frame {i+1}; each link's inertia is a
    solid sphere of radius :data:`link_inertia_radius` about its CoG.
    """
    links = []
    for i, (offset, d, a, alpha) in enumerate(dh):
        M = dh_transform(offset, d, a, alpha)
        if i == 0:
            M = T_body_arm @ M
        m = float(masses[i])
        links.append(LinkDescription(
            joint=f"joint{i + 1}", body=f"link{i + 1}", T_parent_joint=M, axis=np.array([0.0, 0.0, 1.0]),
            q_low=float(q_low[i]), q_high=float(q_high[i]), max_rate=float(max_joint_rate), mass=m,
            com=np.array(coms[i], dtype=float), inertia=0.4 * m * link_inertia_radius**2 * np.eye(3)))
    return ArmDescription(links=tuple(links), T_flange_ee=T_flange_ee, q_initial=np.asarray(q_initial, dtype=float),
                          max_joint_rate=float(max_joint_rate), dh=np.asarray(dh, dtype=float), lengths=lengths,
                          T_body_arm=T_body_arm)


def _length(ctx: config.Context, value: float | str, key: str, lengths: dict[str, float]) -> float:
    if not isinstance(value, str):
        return float(value)
    m = _LENGTH_REF.match(value)
    if m is None or m.group(2) not in lengths:
        raise ctx.fail(key, f"{value!r} is not a number or a name from arm.lengths ({', '.join(lengths)})")
    return -lengths[m.group(2)] if m.group(1) == "-" else lengths[m.group(2)]


def _camera(t: dict[str, Any], T_body_link: Array) -> CameraDescription:
    """The camera: ``mount_*`` is the optical frame in B, or in ``camera.link`` (``T_body_link``)."""
    K = np.array([[t["fx"], 0.0, t["cx"]], [0.0, t["fy"], t["cy"]], [0.0, 0.0, 1.0]])
    return CameraDescription(T_body_cam=T_body_link @ _transform(t, "mount_"), width=t["width"], height=t["height"],
                             K=K,
                             distortion=np.array(t["distortion"]), rate_hz=t["rate_hz"])


def _object(ctx: config.Context, name: str, t: dict[str, Any]) -> ObjectDescription:
    markers = tuple(MarkerDescription(id=m["id"], size=m["size"], T_obj_marker=_transform(m, "")) for m in t["markers"])
    ids = [m.id for m in markers]
    if len(set(ids)) != len(ids):
        raise ctx.fail(f"objects.{name}.markers", f"marker ids must be unique, got {ids}")
    return ObjectDescription(name=name, dictionary=t["dictionary"], size=np.array(t["size"]), markers=markers,
                             T_obj_grasp=_transform(t, "grasp_"))
