"""Robot-file vehicles: the arm chain (and the base) read from a URDF through Pinocchio, and written back.

:func:`chain_of_model` is the one walker of URDF and MJCF (:mod:`uamtool.model.mjcf`) vehicles:
given the Pinocchio model of the file (fixed joints merged into their parent bodies), it locks
every movable joint off the chain from the base link to the tip link (rotors, fingers; their
bodies merge into the body they hang from), and converts the chain into
:class:`~uamtool.model.description.LinkDescription` records in the body frame B: joint
placements, axes, limits and Pinocchio's lumped inertias. :func:`read_urdf_chain` builds the
model with ``pinocchio.buildModelFromUrdf`` and takes visual meshes from the URDF's
``<visual>`` elements. :func:`write_urdf` writes a vehicle description as a URDF (base, arm
chain, camera and end-effector frames) that reads back into the same model.

Every problem is a one-line :class:`~uamtool.errors.ConfigError` naming the vehicle file, its key,
the robot file and the link or joint.
"""

from __future__ import annotations

import difflib
import logging
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from uamtool import config
from uamtool.geometry import Array, invert, make_transform, roty, rotz, rpy_to_matrix
from uamtool.model.description import LinkDescription, VehicleDescription, Visual

__all__ = ["MAX_PLAUSIBLE_RATE", "MESH_SUFFIXES", "Chain", "chain_of_model", "read_urdf_chain", "urdf_rpy",
           "write_urdf"]

log = logging.getLogger(__name__)

#: Mesh formats MuJoCo reads; other formats (Collada ``.dae``) fall back to primitive shapes.
MESH_SUFFIXES = (".stl", ".obj", ".msh")
#: A URDF velocity limit above this (rad/s), zero or missing is replaced by ``arm.max_joint_rate``.
MAX_PLAUSIBLE_RATE = 50.0

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class Chain:
    """What a robot file gives a vehicle description, everything in the body frame B.

    Attributes
    ----------
    links : tuple of LinkDescription
        The arm chain from the base link to the tip link.
    T_last_tip : (4, 4) array
        The tip link's frame in the last joint's frame.
    base_mass : float
        Mass of everything rigid with the base link (kg); 0 for an arm alone.
    base_com : (3,) array
        Its centre of mass in B (m).
    base_inertia : (3, 3) array
        Its inertia about that centre of mass, B axes (kg m^2).
    T_body_camera : (4, 4) array or None
        The camera link's frame in B (None when no camera link was asked for).
    """

    links: tuple[LinkDescription, ...]
    T_last_tip: Array
    base_mass: float
    base_com: Array
    base_inertia: Array
    T_body_camera: Array | None


def nearest(name: str, names: Sequence[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``names``, or an empty string."""
    close = difflib.get_close_matches(name, list(names), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _se3(T: Array) -> pin.SE3:
    return pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def _origin(el: ET.Element | None) -> Array:
    """The pose of a URDF ``<origin xyz rpy>`` element (identity when absent)."""
    if el is None:
        return np.eye(4)
    xyz = [float(x) for x in el.get("xyz", "0 0 0").split()]
    rpy = [float(x) for x in el.get("rpy", "0 0 0").split()]
    return make_transform(rpy_to_matrix(rpy), xyz)


def _resolve_mesh(filename: str, urdf_dir: Path, package_dirs: Sequence[Path]) -> Path | None:
    """The file of a URDF mesh reference (``package://pkg/...``, ``file://...``, relative), None if absent."""
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        candidates = [d / rest for d in package_dirs]
        pkg, _, inner = rest.partition("/")
        candidates += [d / inner for d in package_dirs if d.name == pkg]
    elif filename.startswith("file://"):
        candidates = [Path(filename[len("file://"):])]
    else:
        candidates = [urdf_dir / filename]
    return next((c.resolve() for c in candidates if c.is_file()), None)


def _visuals(robot: ET.Element, urdf_dir: Path,
             package_dirs: Sequence[Path]) -> tuple[dict[str, list[Visual]], dict[str, list[str]]]:
    """Mesh visuals per link name (pose in the link frame), and per link the meshes that fall back to primitives."""
    out: dict[str, list[Visual]] = {}
    fallback: dict[str, list[str]] = {}
    for link in robot.iter("link"):
        for vis in link.iter("visual"):
            mesh = vis.find("geometry/mesh")
            if mesh is None:
                continue
            filename = mesh.get("filename", "")
            path = _resolve_mesh(filename, urdf_dir, package_dirs)
            why = "not found" if path is None else (
                None if path.suffix.lower() in MESH_SUFFIXES else f"MuJoCo cannot read {path.suffix}")
            if why is not None:
                fallback.setdefault(link.get("name", ""), []).append(f"{filename} (link {link.get('name')!r}: {why})")
                path = None
            scale = np.array([float(x) for x in mesh.get("scale", "1 1 1").split()])
            visual = Visual(mesh=path, T_joint_visual=_origin(vis.find("origin")), scale=scale)
            out.setdefault(link.get("name", ""), []).append(visual)
    return out, fallback


def _kind(shortname: str) -> str | None:
    """Why a Pinocchio joint model cannot be an arm joint (None: a revolute joint; its limits are checked apart)."""
    if shortname in _AXES or shortname == "JointModelRevoluteUnaligned":
        return None
    if "RevoluteUnbounded" in shortname or shortname.startswith("JointModelRUB"):
        return "continuous"
    if shortname.startswith("JointModelPrismatic") or shortname in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return "prismatic"
    if shortname in ("JointModelFreeFlyer", "JointModelPlanar", "JointModelSpherical"):
        return f"floating ({shortname.removeprefix('JointModel')})"
    if shortname == "JointModelComposite":
        return "several joints in one body"
    return f"a {shortname.removeprefix('JointModel')} joint"


def _frame(m: pin.Model, name: str) -> pin.Frame:
    """The frame of a link/body (or an MJCF site) named ``name``; the universe when there is none."""
    for kind in (pin.FrameType.BODY, pin.FrameType.OP_FRAME):
        if m.existFrame(name, kind):
            return m.frames[m.getFrameId(name, kind)]
    return m.frames[0]


def read_urdf_chain(path: Path, ctx: config.Context, *, base_link: str | None, tip_link: str,
                    camera_link: str | None, package_dirs: Sequence[Path], T_body_root: Array,
                    max_joint_rate: float) -> Chain:
    """The arm chain of a URDF from ``base_link`` (None: the URDF's root, an arm alone) to ``tip_link``.

    Parameters
    ----------
    path : Path
        The URDF file.
    ctx : config.Context
        The vehicle file, for the error messages.
    base_link : str or None
        The link that is the body frame B; None when the URDF is the arm alone, mounted at
        ``T_body_root`` (its root link's pose in B).
    tip_link : str
        The end effector's link.
    camera_link : str or None
        A link fixed to the base whose frame :attr:`Chain.T_body_camera` reports.
    package_dirs : sequence of Path
        Directories holding the packages of ``package://`` mesh references.
    T_body_root : (4, 4) array
        The root link's pose in B when ``base_link`` is None (ignored otherwise).
    max_joint_rate : float
        The velocity limit of joints whose URDF limit is missing, zero or above
        :data:`MAX_PLAUSIBLE_RATE` (rad/s).

    Raises
    ------
    ConfigError
        Unreadable URDF, and the refusals of :func:`chain_of_model`.
    """
    name = path.name
    try:
        robot = ET.fromstring(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ctx.fail("urdf", f"cannot read {path} ({exc.strerror})") from exc
    except ET.ParseError as exc:
        raise ctx.fail("urdf", f"{name}: not valid XML ({exc})") from exc
    try:
        full = pin.buildModelFromUrdf(str(path))
    except (ValueError, RuntimeError) as exc:
        raise ctx.fail("urdf", f"{name}: not a URDF Pinocchio can read ({str(exc).strip().splitlines()[0]})") from exc
    visuals, fallback = _visuals(robot, path.parent, package_dirs)
    return chain_of_model(full, ctx, name, "link", base_link=base_link, tip_link=tip_link, camera_link=camera_link,
                          T_body_root=T_body_root, max_joint_rate=max_joint_rate, visuals=visuals, fallback=fallback)


def chain_of_model(full: pin.Model, ctx: config.Context, name: str, noun: str, *, base_link: str | None,
                   tip_link: str, camera_link: str | None, T_body_root: Array, max_joint_rate: float,
                   visuals: dict[str, list[Visual]], fallback: dict[str, list[str]]) -> Chain:
    """The arm chain of a Pinocchio model built from robot file ``name``, from ``base_link`` to ``tip_link``.

    The one walker of URDF and MJCF vehicles. Every movable joint off the chain is locked at 0
    (its bodies merge into the body they hang from); the chain's joints become
    :class:`~uamtool.model.description.LinkDescription` records in B. ``base_link`` None: the
    model's root body (the universe when that body moves itself) is the arm's mount, at
    ``T_body_root`` in B. ``tip_link`` and ``camera_link`` name a body (``noun``: "link" for
    URDF, "body" for MJCF) or an operational frame (an MJCF site). ``visuals`` are the meshes
    per body, ``fallback`` per body the meshes that fall back to primitives (warned about when
    the arm carries them). Other parameters are those of :func:`read_urdf_chain`.

    Raises
    ------
    ConfigError
        Unknown body or site, no chain or a branch between base and tip, a continuous, prismatic,
        floating or composite joint in the chain, a massless link, a camera that moves.
    """
    bodies = [f.name for f in full.frames if f.type == pin.FrameType.BODY]
    sites = [f.name for f in full.frames if f.type == pin.FrameType.OP_FRAME]
    moves = {f.parentJoint: f.name for f in reversed(full.frames) if f.type == pin.FrameType.BODY}  # joint -> body
    root = next((f.name for f in full.frames if f.type == pin.FrameType.BODY and f.parentJoint == 0), "universe")
    what = f"{noun} or site" if sites else noun
    for key, link, names, kind in (("base.link", base_link, bodies, noun), ("arm.tip_link", tip_link, bodies + sites,
                                   what), ("camera.link", camera_link, bodies + sites, what)):
        if link is not None and link not in names:
            raise ctx.fail(key, f"{link!r} is not a {kind} of {name}{nearest(link, names)}")
    base = root if base_link is None else base_link
    base_key = "arm.tip_link" if base_link is None else "base.link"
    jb, jt = _frame(full, base).parentJoint, _frame(full, tip_link).parentJoint
    above_tip = list(full.supports[jt])
    if jb not in above_tip:
        fork = max(set(full.supports[jb]) & set(above_tip))
        at = root if fork == 0 else moves[fork]
        raise ctx.fail("arm.tip_link", f"{name}: no chain from {base!r} down to {tip_link!r}: the tree branches at "
                       f"{noun} {at!r} above both (the tip must hang below {base_key} {base!r})")
    chain = above_tip[above_tip.index(jb) + 1:]
    for j in chain:
        jm = full.joints[j]
        why = _kind(jm.shortname())
        if why is None and not np.isfinite(full.lowerPositionLimit[jm.idx_q] - full.upperPositionLimit[jm.idx_q]):
            why = "continuous"  # an MJCF hinge without range
        if why is not None:
            raise ctx.fail("arm.tip_link", f"{name}: joint {full.names[j]!r} between {base!r} and {tip_link!r} is "
                           f"{why}; the arm's joints must be revolute with limits")
    for j in range(1, full.njoints):
        if j not in chain and full.parents[j] in chain[:-1]:
            raise ctx.fail("arm.tip_link", f"{name}: the arm branches between {base!r} and {tip_link!r}: joint "
                           f"{full.names[j]!r} moves {noun} {moves[j]!r} off the chain (make it fixed, or choose "
                           f"arm.tip_link beyond it)")
    locked = [j for j in range(1, full.njoints) if j not in chain]
    if locked:
        log.debug("%s: joints off the arm chain are locked at 0: %s", name, ", ".join(full.names[j] for j in locked))
    model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
    fb = _frame(model, base)
    T_body_univ = invert(fb.placement.homogeneous) if base_link is not None else T_body_root @ invert(
        fb.placement.homogeneous)
    drawn: list[str] = []  # the bodies whose meshes the arm carries
    out: list[LinkDescription] = []
    for i in range(1, model.njoints):
        jname = model.names[i]
        body = moves[full.getJointId(jname)]
        inertia = model.inertias[i]
        if not inertia.mass > 0.0:
            raise ctx.fail("arm.tip_link", f"{name}: {noun} {body!r} (moved by joint {jname!r}) has zero mass; every "
                           f"moving {noun} needs an <inertial> with a mass > 0")
        M = model.jointPlacements[i].homogeneous
        jm = model.joints[i]
        axis = np.array(_AXES.get(jm.shortname()) or jm.extract().axis, dtype=float)
        lo, hi = float(model.lowerPositionLimit[jm.idx_q]), float(model.upperPositionLimit[jm.idx_q])
        if not lo < hi:
            raise ctx.fail("arm.tip_link", f"{name}: joint {jname!r} has limits lower {lo:g} >= upper {hi:g}")
        rate = float(model.velocityLimit[jm.idx_v])
        on_link = [f for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint == i]
        drawn += [f.name for f in on_link]
        vis = tuple(Visual(mesh=v.mesh, T_joint_visual=f.placement.homogeneous @ v.T_joint_visual, scale=v.scale)
                    for f in on_link for v in visuals.get(f.name, ()))
        out.append(LinkDescription(
            joint=jname, body=body, T_parent_joint=T_body_univ @ M if i == 1 else M, axis=axis / np.linalg.norm(axis),
            q_low=lo, q_high=hi, max_rate=rate if 0.0 < rate <= MAX_PLAUSIBLE_RATE else float(max_joint_rate),
            mass=float(inertia.mass), com=inertia.lever.copy(), inertia=inertia.inertia.copy(), visuals=vis))
    lost = [m for link in drawn for m in fallback.get(link, ())]
    if lost:
        log.warning("%s: %d mesh(es) replaced by primitive shapes: %s", name, len(lost), "; ".join(lost))
    T_body_camera = None
    if camera_link is not None:
        fc = _frame(model, camera_link)
        if fc.parentJoint != 0:
            raise ctx.fail("camera.link", f"{name}: {camera_link!r} moves with joint {model.names[fc.parentJoint]!r}; "
                           f"the camera must be fixed to the base")
        T_body_camera = T_body_univ @ fc.placement.homogeneous
    base_inertia = model.inertias[0].se3Action(_se3(T_body_univ))
    return Chain(links=tuple(out), T_last_tip=_frame(model, tip_link).placement.homogeneous,
                 base_mass=float(base_inertia.mass), base_com=base_inertia.lever.copy(),
                 base_inertia=base_inertia.inertia.copy(), T_body_camera=T_body_camera)


def _num(x: float) -> str:
    return repr(float(x))


def urdf_rpy(R: Array) -> Array:
    """URDF ``rpy`` of a rotation (``R = Rz(yaw) Ry(pitch) Rx(roll)``), accurate near pitch = +-90 deg too.

    Pitch comes from ``atan2`` (not ``asin``), and roll from what is left after yaw and pitch, so
    the URDF reproduces ``R`` to rounding, near gimbal lock too (exactly in it, yaw = 0).
    """
    c = math.hypot(R[0, 0], R[1, 0])
    pitch = math.atan2(-R[2, 0], c)
    yaw = math.atan2(R[1, 0], R[0, 0]) if c > 0.0 else 0.0
    M = (rotz(yaw) @ roty(pitch)).T @ R
    return np.array([math.atan2(M[2, 1], M[1, 1]), pitch, yaw])


def _pose_attrs(T: Array) -> str:
    xyz = " ".join(_num(v) for v in T[:3, 3])
    rpy = " ".join(_num(v) for v in urdf_rpy(T[:3, :3]))
    return f'xyz="{xyz}" rpy="{rpy}"'


def _inertial(mass: float, com: Array, inertia: Array) -> str:
    I = inertia
    return (f'<inertial><origin xyz="{" ".join(_num(v) for v in com)}" rpy="0 0 0"/><mass value="{_num(mass)}"/>'
            f'<inertia ixx="{_num(I[0, 0])}" ixy="{_num(I[0, 1])}" ixz="{_num(I[0, 2])}" iyy="{_num(I[1, 1])}" '
            f'iyz="{_num(I[1, 2])}" izz="{_num(I[2, 2])}"/></inertial>')


def _unique(name: str, taken: set[str]) -> str:
    out, k = name, 1
    while out in taken:
        k += 1
        out = f"{name}_{k}"
    taken.add(out)
    return out


def write_urdf(desc: VehicleDescription) -> tuple[str, dict[str, str]]:
    """The vehicle as a URDF document, and the names it gives the base, camera and end-effector links.

    The base link is B (mass and principal inertia of ``[base]``, a box of its size), the arm's
    links follow with their joints, inertias and limits, then fixed joints place the camera's
    optical frame on the base and the end effector E on the last link. Reading it back with
    ``base.link``, ``arm.tip_link`` and ``camera.link`` set to the returned names gives the same
    model.

    Returns
    -------
    urdf : str
        The document.
    names : dict
        ``{"base": ..., "ee": ..., "camera": ...}`` link names.
    """
    arm = desc.arm
    taken = {ln.body for ln in arm.links} | {ln.joint for ln in arm.links}
    base, ee, cam = _unique("base_link", taken), _unique("ee_link", taken), _unique("camera_optical_frame", taken)
    ee_joint, cam_joint = _unique("ee_joint", taken), _unique("camera_joint", taken)
    b = desc.base
    size = " ".join(_num(v) for v in b.size)
    lines = [f'<?xml version="1.0"?>', f'<robot name="{desc.name}">',
             f'  <link name="{base}">{_inertial(b.mass, np.zeros(3), np.diag(b.inertia))}'
             f'<visual><geometry><box size="{size}"/></geometry></visual></link>']
    parent = base
    for ln in arm.links:
        lines.append(f'  <joint name="{ln.joint}" type="revolute"><parent link="{parent}"/><child link="{ln.body}"/>'
                     f'<origin {_pose_attrs(ln.T_parent_joint)}/><axis xyz="{" ".join(_num(v) for v in ln.axis)}"/>'
                     f'<limit lower="{_num(ln.q_low)}" upper="{_num(ln.q_high)}" velocity="{_num(ln.max_rate)}" '
                     f'effort="1000"/></joint>')
        visuals = "".join(
            f'<visual><origin {_pose_attrs(v.T_joint_visual)}/><geometry><mesh filename="{v.mesh}" '
            f'scale="{" ".join(_num(s) for s in v.scale)}"/></geometry></visual>' for v in ln.visuals if v.mesh)
        lines.append(f'  <link name="{ln.body}">{_inertial(ln.mass, ln.com, ln.inertia)}{visuals}</link>')
        parent = ln.body
    lines += [f'  <joint name="{ee_joint}" type="fixed"><parent link="{parent}"/><child link="{ee}"/>'
              f'<origin {_pose_attrs(arm.T_flange_ee)}/></joint>', f'  <link name="{ee}"/>',
              f'  <joint name="{cam_joint}" type="fixed"><parent link="{base}"/><child link="{cam}"/>'
              f'<origin {_pose_attrs(desc.camera.T_body_cam)}/></joint>', f'  <link name="{cam}"/>', '</robot>', '']
    return "\n".join(lines), {"base": base, "ee": ee, "camera": cam}
