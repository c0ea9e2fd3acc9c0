"""MJCF vehicles: the arm chain (and the base) read from an MJCF file (e.g. an arm of MuJoCo Menagerie).

:func:`read_mjcf_chain` compiles the file with ``mujoco.MjModel.from_xml_path``, puts every hinge
and slide joint at 0, and walks the body tree from the tip (a body or a site) up to the base
body: each body with one limited hinge joint is an arm link, bodies without joints merge into
the link (or base) above them, and movable subtrees hanging off the base or beyond the last joint
are locked at 0 and merge too. The result is the same :class:`~uamtool.model.urdf.Chain` a URDF
gives: joint frames at the hinge anchors with the body's axes, axes, ranges, lumped inertias. MJCF
has no velocity limits: every joint gets ``arm.max_joint_rate``. Visual meshes are not carried
(the simulator draws primitive shapes).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from uamtool import config
from uamtool.geometry import Array, invert, make_transform
from uamtool.model.description import LinkDescription
from uamtool.model.urdf import Chain, nearest

__all__ = ["read_mjcf_chain"]

_KINDS = {int(mujoco.mjtJoint.mjJNT_SLIDE): "prismatic (slide)", int(mujoco.mjtJoint.mjJNT_BALL): "a ball joint",
          int(mujoco.mjtJoint.mjJNT_FREE): "floating (free)"}


def _world_inertia(m: mujoco.MjModel, d: mujoco.MjData, b: int) -> pin.Inertia:
    """Body ``b``'s inertia in the world frame (origin and axes)."""
    R = d.ximat[b].reshape(3, 3)
    return pin.Inertia(float(m.body_mass[b]), d.xipos[b].copy(), R @ np.diag(m.body_inertia[b]) @ R.T)


def read_mjcf_chain(path: Path, ctx: config.Context, *, base_link: str | None, tip_link: str,
                    camera_link: str | None, package_dirs: Sequence[Path], T_body_root: Array,
                    max_joint_rate: float) -> Chain:
    """The arm chain of an MJCF file from body ``base_link`` (None: the tip's top body, an arm alone) to ``tip_link``.

    Parameters are those of :func:`uamtool.model.urdf.read_urdf_chain`; ``tip_link`` and
    ``camera_link`` may name a body or a site, ``package_dirs`` is unused (MJCF resolves its own
    ``meshdir``).

    Raises
    ------
    ConfigError
        Unreadable file, unknown body or site, no chain or a branch between base and tip, a
        joint that is not one limited hinge, a massless link, a camera that moves.
    """
    name = path.name
    try:
        m = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        first = str(exc).strip().splitlines()[0]
        raise ctx.fail("mjcf", f"{name}: not an MJCF file MuJoCo can read ({first})") from exc
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    for j in range(m.njnt):
        if m.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            d.qpos[m.jnt_qposadr[j]] = 0.0
    mujoco.mj_kinematics(m, d)
    bodies = [m.body(b).name for b in range(m.nbody)]
    sites = [m.site(s).name for s in range(m.nsite)]

    def find(key: str, what: str) -> tuple[int, Array]:
        """Body id and world pose (at q = 0) of a body or site name."""
        if what in bodies:
            b = bodies.index(what)
            return b, make_transform(d.xmat[b].reshape(3, 3), d.xpos[b])
        if what in sites:
            s = sites.index(what)
            return int(m.site_bodyid[s]), make_transform(d.site_xmat[s].reshape(3, 3), d.site_xpos[s])
        raise ctx.fail(key, f"{what!r} is not a body or site of {name}{nearest(what, bodies + sites)}")

    if base_link is not None and base_link not in bodies:
        raise ctx.fail("base.link", f"{base_link!r} is not a body of {name}{nearest(base_link, bodies)}")
    tip_body, T_world_tip = find("arm.tip_link", tip_link)
    ancestors = [tip_body]
    while ancestors[-1] != 0:
        ancestors.append(int(m.body_parentid[ancestors[-1]]))
    if base_link is None:  # the arm's top body, or the world when that body moves itself
        base = ancestors[-2] if len(ancestors) > 1 and m.body_jntnum[ancestors[-2]] == 0 else 0
    else:
        base = bodies.index(base_link)
        if base not in ancestors:
            raise ctx.fail("arm.tip_link", f"{name}: no chain from body {base_link!r} down to {tip_link!r} (the tip "
                           f"must hang below base.link)")
    path_bodies = ancestors[:ancestors.index(base)][::-1]  # below the base, down to the tip's body
    links = [b for b in path_bodies if m.body_jntnum[b] > 0]
    for b in links:
        first, n = int(m.body_jntadr[b]), int(m.body_jntnum[b])
        jname = m.joint(first).name
        if n > 1:
            raise ctx.fail("arm.tip_link", f"{name}: body {bodies[b]!r} between {bodies[base]!r} and {tip_link!r} has "
                           f"{n} joints; each arm link must have one hinge")
        kind = int(m.jnt_type[first])
        why = _KINDS.get(kind) or (None if m.jnt_limited[first] else "continuous (hinge without range)")
        if why is not None:
            raise ctx.fail("arm.tip_link", f"{name}: joint {jname!r} between {bodies[base]!r} and {tip_link!r} is "
                           f"{why}; the arm's joints must be hinges with a range")

    def owner(b: int) -> int | None:
        """The link (or the base) body ``b`` moves with; None for bodies outside the base's subtree."""
        while b not in links and b != base:
            if b == 0:
                return None
            b = int(m.body_parentid[b])
        return b

    lumped: dict[int, pin.Inertia] = {b: pin.Inertia.Zero() for b in [base, *links]}
    for b in range(1, m.nbody):
        o = owner(b)
        if o is None:
            continue
        if b != o and b not in path_bodies and m.body_jntnum[b] > 0 and o in links[:-1]:
            raise ctx.fail("arm.tip_link", f"{name}: the arm branches between {bodies[base]!r} and {tip_link!r}: "
                           f"joint {m.joint(int(m.body_jntadr[b])).name!r} moves body {bodies[b]!r} off the chain "
                           f"(remove the joint, or choose arm.tip_link beyond it)")
        lumped[o] = lumped[o] + _world_inertia(m, d, b)
    T_world_base = make_transform(d.xmat[base].reshape(3, 3), d.xpos[base])
    T_body_world = invert(T_world_base) if base_link is not None else T_body_root @ invert(T_world_base)
    out: list[LinkDescription] = []
    T_world_prev = invert(T_body_world)
    for b in links:
        j = int(m.body_jntadr[b])
        T_world_joint = make_transform(d.xmat[b].reshape(3, 3), d.xanchor[j])
        T_joint_world = invert(T_world_joint)
        inertia = lumped[b].se3Action(pin.SE3(T_joint_world[:3, :3].copy(), T_joint_world[:3, 3].copy()))
        if not inertia.mass > 0.0:
            raise ctx.fail("arm.tip_link", f"{name}: body {bodies[b]!r} (moved by joint {m.joint(j).name!r}) has zero "
                           f"mass; every moving link needs a mass > 0")
        out.append(LinkDescription(
            joint=m.joint(j).name, body=bodies[b], T_parent_joint=invert(T_world_prev) @ T_world_joint,
            axis=m.jnt_axis[j] / np.linalg.norm(m.jnt_axis[j]), q_low=float(m.jnt_range[j, 0]),
            q_high=float(m.jnt_range[j, 1]), max_rate=float(max_joint_rate), mass=float(inertia.mass),
            com=inertia.lever.copy(), inertia=inertia.inertia.copy()))
        T_world_prev = T_world_joint
    T_body_camera = None
    if camera_link is not None:
        cam_body, T_world_cam = find("camera.link", camera_link)
        o = owner(cam_body)
        if o != base:
            moved = ("is not on the base" if o is None else
                     f"moves with joint {m.joint(int(m.body_jntadr[o])).name!r}")
            raise ctx.fail("camera.link", f"{name}: {camera_link!r} {moved}; the camera must be fixed to the base")
        T_body_camera = T_body_world @ T_world_cam
    base_inertia = lumped[base].se3Action(pin.SE3(T_body_world[:3, :3].copy(), T_body_world[:3, 3].copy()))
    return Chain(links=tuple(out), T_last_tip=invert(T_world_prev) @ T_world_tip, base_mass=float(base_inertia.mass),
                 base_com=base_inertia.lever.copy(), base_inertia=base_inertia.inertia.copy(),
                 T_body_camera=T_body_camera)
