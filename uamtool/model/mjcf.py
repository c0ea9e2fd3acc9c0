"""MJCF vehicles: the arm chain (and the base) read from an MJCF file through Pinocchio.

:func:`read_mjcf_chain` builds the file with ``pinocchio.buildModelFromMJCF`` and hands the model to
the walker of URDF vehicles (:func:`uamtool.model.urdf.chain_of_model`). MJCF has no velocity
limits: every joint gets ``arm.max_joint_rate``. Meshes are neither opened nor carried (the
simulator draws primitive shapes); damping, armature and friction are not read.

Pinocchio 4.1's MJCF reader gets some MJCF differently from MuJoCo, mostly silently (a body in a
``<frame>`` is dropped with the arm below it). The file is scanned first and each such thing is
refused with a one-line error naming its line and what to do: the table of docs/vehicles.md
"Arm from an MJCF file". What is accepted is tested equal to MuJoCo's compile of the same file
(tests/model/test_mjcf.py).
"""

from __future__ import annotations

import math
import xml.parsers.expat
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pinocchio as pin

from uamtool import config
from uamtool.geometry import Array
from uamtool.model.urdf import Chain, chain_of_model

__all__ = ["read_mjcf_chain"]

#: Elements Pinocchio's MJCF reader ignores (with what they hold), and what to do instead.
_REFUSED = {
    "frame": "inline the frame's pos/quat into its children",
    "include": "inline the included file, or name the included robot file as mjcf",
    "replicate": "write the copies out as bodies",
    "attach": "copy the attached model's bodies in",
    "composite": "write its bodies out",
    "flexcomp": "remove it (a vehicle is rigid bodies and hinges)",
}
#: ``<compiler>`` attributes Pinocchio applies as MuJoCo does, or that change no kinematics or inertia.
_COMPILER = {"angle", "eulerseq", "autolimits", "inertiafromgeom", "meshdir", "texturedir", "assetdir", "strippath",
             "discardvisual", "usethread"}


@dataclass
class _Element:
    """One element of the file: tag, attributes, line, parent and children."""

    tag: str
    attrs: dict[str, str]
    line: int
    parent: _Element | None
    children: list[_Element] = field(default_factory=list)

    def iter(self) -> Iterator[_Element]:
        yield self
        for c in self.children:
            yield from c.iter()


def _parse(text: str) -> _Element:
    """The element tree of an XML document, each element with its line number."""
    parser = xml.parsers.expat.ParserCreate()
    top = _Element("", {}, 0, None)
    stack = [top]

    def start(tag: str, attrs: dict[str, str]) -> None:
        el = _Element(tag, attrs, parser.CurrentLineNumber, stack[-1])
        stack[-1].children.append(el)
        stack.append(el)

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda tag: stack.pop()
    parser.Parse(text, True)
    return top


def _numbers(text: str) -> list[float] | None:
    try:
        return [float(x) for x in text.split()]
    except ValueError:
        return None


def _in_default(el: _Element) -> bool:
    p = el.parent
    while p is not None and p.tag != "default":
        p = p.parent
    return p is not None


def _refusal(root: _Element) -> tuple[_Element, str] | None:
    """The first thing of the file Pinocchio's MJCF reader gets differently from MuJoCo, and why."""
    compilers = [el for el in root.iter() if el.tag == "compiler"]
    if len(compilers) > 1:
        return compilers[1], "a second <compiler>: Pinocchio applies only one; merge their attributes into one"
    worldbodies = [el for el in root.iter() if el.tag == "worldbody"]
    if len(worldbodies) > 1:
        return worldbodies[1], "a second <worldbody>: Pinocchio reads only the first; merge them"
    tops = [c for w in worldbodies for c in w.children if c.tag == "body"]
    if len(tops) > 1:
        return tops[1], (f"a second top-level body {tops[1].attrs.get('name', '')!r}: Pinocchio reads only the first "
                         f"body of <worldbody>; keep the vehicle alone in the file")
    for el in root.iter():
        a = el.attrs
        if el.tag in _REFUSED:
            return el, f"<{el.tag}> is not supported (Pinocchio ignores it and all it holds); {_REFUSED[el.tag]}"
        if el.tag == "compiler":
            extra = sorted(set(a) - _COMPILER)
            if extra:
                return el, (f"compiler attribute {extra[0]!r} is not supported (Pinocchio does not apply it as "
                            f"MuJoCo does); remove it")
            if a.get("angle", "degree") not in ("degree", "radian"):
                return el, f"angle={a['angle']!r}: must be 'degree' or 'radian'"
            if any(ch.isupper() for ch in a.get("eulerseq", "")):
                return el, (f"eulerseq={a['eulerseq']!r}: Pinocchio reads uppercase (extrinsic) axes as intrinsic; "
                            f"use the reversed lowercase sequence (XYZ -> zyx) and reverse each euler's angles")
            if a.get("autolimits") == "false":
                return el, "autolimits='false' is not supported; remove it (joints with a range are limited)"
            if a.get("inertiafromgeom") == "true":
                return el, ("inertiafromgeom='true' is not supported (Pinocchio infers inertia from geoms "
                            "differently); remove it and give each body an <inertial>")
        if el.tag == "joint":
            if a.get("limited") == "false":
                return el, "limited='false' is not supported (Pinocchio keeps the range); remove the range and limited"
            if _numbers(a.get("ref", "0")) != [0.0]:
                return el, "a joint ref is not supported (Pinocchio shifts the range by it); remove ref"
            if "pos" in a and _in_default(el):
                return el, "a joint pos in <default> is not supported (Pinocchio ignores it); give pos on the joint"
        if "axisangle" in a:
            v = _numbers(a["axisangle"])
            if v is None or len(v) != 4 or abs(math.hypot(*v[:3]) - 1.0) > 1e-9:
                return el, (f"axisangle {a['axisangle']!r}: the axis must be a unit vector (Pinocchio does not "
                            f"normalize it)")
        if el.tag == "body":
            tags = {c.tag for c in el.children}
            if "inertial" not in tags and "geom" in tags:
                return el, (f"body {a.get('name', '')!r} has geoms but no <inertial> (MuJoCo infers its mass from its "
                            f"geoms, Pinocchio differently); give it an <inertial>")
    return None


def read_mjcf_chain(path: Path, ctx: config.Context, *, base_link: str | None, tip_link: str,
                    camera_link: str | None, package_dirs: Sequence[Path], T_body_root: Array,
                    max_joint_rate: float) -> Chain:
    """The arm chain of an MJCF file from body ``base_link`` (None: the top body, an arm alone) to ``tip_link``.

    Parameters are those of :func:`uamtool.model.urdf.read_urdf_chain`; ``tip_link`` and
    ``camera_link`` may name a body or a site, ``package_dirs`` is unused.

    Raises
    ------
    ConfigError
        Unreadable file, what Pinocchio reads differently from MuJoCo (docs/vehicles.md), and
        the refusals of :func:`uamtool.model.urdf.chain_of_model`.
    """
    name = path.name
    try:
        root = _parse(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ctx.fail("mjcf", f"cannot read {path} ({exc.strerror})") from exc
    except xml.parsers.expat.ExpatError as exc:
        raise ctx.fail("mjcf", f"{name}: not valid XML ({exc})") from exc
    bad = _refusal(root)
    if bad is not None:
        raise ctx.fail("mjcf", f"{name} line {bad[0].line}: {bad[1]}")
    try:
        full = pin.buildModelFromMJCF(str(path))
    except (ValueError, RuntimeError, IndexError) as exc:
        first = str(exc).strip().splitlines()[0]
        raise ctx.fail("mjcf", f"{name}: not an MJCF file Pinocchio can read ({first})") from exc
    bodies = [el for el in root.iter() if el.tag == "body"]
    kept = sum(f.type == pin.FrameType.BODY for f in full.frames)
    if kept != len(bodies):  # a safety net: the refusals above should leave nothing to drop
        raise ctx.fail("mjcf", f"{name}: Pinocchio's MJCF reader keeps {kept} of its {len(bodies)} bodies; write the "
                       f"vehicle as plain nested <body> elements")
    for key, link in (("arm.tip_link", tip_link), ("camera.link", camera_link)):
        site = next((el for el in root.iter() if el.tag == "site" and el.attrs.get("name") == link), None)
        if site is None or full.existFrame(link, pin.FrameType.BODY):
            continue
        on = site.parent
        if on is None or on.tag != "body" or not {"joint", "freejoint"} & {c.tag for c in on.children}:
            where = "the world" if on is None or on.tag != "body" else f"body {on.attrs.get('name', '')!r}"
            raise ctx.fail(key, f"{name} line {site.line}: site {link!r} is on {where}, which has no joint: "
                           f"Pinocchio's MJCF reader drops or misplaces such sites; name the body instead (placing "
                           f"the frame with arm.tool_* or camera.mount_*), or move the site into a body with a joint")
    return chain_of_model(full, ctx, name, "body", base_link=base_link, tip_link=tip_link, camera_link=camera_link,
                          T_body_root=T_body_root, max_joint_rate=max_joint_rate, visuals={}, fallback={})
