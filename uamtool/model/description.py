"""The vehicle description: one TOML file, the single source of truth for Pinocchio and MuJoCo.

:func:`parse_description` validates a parsed TOML document and returns a frozen
:class:`VehicleDescription`; every error is a :class:`~uamtool.errors.ConfigError` that names
the file and the offending field (``arm.masses[2]: must be > 0, got -0.1``).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from uamtool.errors import ConfigError
from uamtool.geometry import Array, make_transform, rpy_to_matrix

__all__ = [
    "BUILTIN_VEHICLES",
    "ArmDescription",
    "BaseDescription",
    "CameraDescription",
    "MarkerDescription",
    "ObjectDescription",
    "RotorDescription",
    "VehicleDescription",
    "builtin_path",
    "load_description",
    "parse_description",
    "parse_objects",
]

BUILTIN_VEHICLES = {"section6-quadrotor": "section6_quadrotor.toml", "arcas-octorotor": "arcas_octorotor.toml"}
ROTOR_LAYOUTS = {"quad-x": 4, "octo-coaxial-x": 8}
_LENGTH_REF = re.compile(r"^\s*([+-]?)\s*([A-Za-z_][A-Za-z0-9_]*)\s*$")


@dataclass(frozen=True)
class BaseDescription:
    """Rigid multirotor base: mass (kg), principal inertia about its CoG (kg m^2), box size (m)."""

    mass: float
    inertia: Array
    size: Array


@dataclass(frozen=True)
class RotorDescription:
    """Rotor layout for the simulator: count from ``layout``, thrust limit per rotor (N)."""

    layout: str
    arm_length: float
    max_thrust: float
    torque_coefficient: float
    time_constant: float

    @property
    def count(self) -> int:
        return ROTOR_LAYOUTS[self.layout]


@dataclass(frozen=True)
class ArmDescription:
    """6-DoF arm, modified DH (Craig) as Table I: rows ``(theta_offset, d, a_{i-1}, alpha_{i-1})``.

    Angles in rad, lengths in m; ``coms[i]`` is link i's CoG in frame {i+1}.
    """

    T_body_arm: Array
    lengths: dict[str, float]
    dh: Array  # (nu, 4): theta_offset, d, a, alpha
    masses: Array
    coms: Array
    q_low: Array
    q_high: Array
    q_initial: Array
    max_joint_rate: float
    T_flange_ee: Array

    @property
    def dof(self) -> int:
        return int(self.dh.shape[0])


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


class _Reader:
    """Field access with errors that name the file and the field path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, what: str) -> ConfigError:
        return ConfigError(f"{self.source}: {where}: {what}")

    def table(self, doc: dict[str, Any], key: str, where: str) -> dict[str, Any]:
        value = self.get(doc, key, where)
        if not isinstance(value, dict):
            raise self.fail(_join(where, key), f"must be a table, got {type(value).__name__}")
        return value

    def get(self, doc: dict[str, Any], key: str, where: str, default: Any = ...) -> Any:
        if key not in doc:
            if default is ...:
                raise self.fail(_join(where, key), "missing required field")
            return default
        return doc[key]

    def number(self, doc: dict[str, Any], key: str, where: str, *, positive: bool = False,
               nonneg: bool = False, default: Any = ...) -> float:
        value = self.get(doc, key, where, default)
        return self.check_number(value, _join(where, key), positive=positive, nonneg=nonneg)

    def check_number(self, value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(where, f"must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(where, f"must be finite, got {value!r}")
        if positive and value <= 0.0:
            raise self.fail(where, f"must be > 0, got {value!r}")
        if nonneg and value < 0.0:
            raise self.fail(where, f"must be >= 0, got {value!r}")
        return value

    def vector(self, doc: dict[str, Any], key: str, where: str, length: int | None, *,
               positive: bool = False, default: Any = ...) -> Array:
        value = self.get(doc, key, where, default)
        path = _join(where, key)
        if not isinstance(value, list):
            raise self.fail(path, f"must be a list of numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise self.fail(path, f"must have {length} entries, got {len(value)}")
        return np.array([self.check_number(v, f"{path}[{i}]", positive=positive) for i, v in enumerate(value)])

    def pose(self, doc: dict[str, Any], prefix: str, where: str) -> Array:
        t = self.vector(doc, f"{prefix}translation", where, 3, default=[0.0, 0.0, 0.0])
        rpy = np.radians(self.vector(doc, f"{prefix}rpy_deg", where, 3, default=[0.0, 0.0, 0.0]))
        return make_transform(rpy_to_matrix(rpy), t)


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def parse_description(doc: dict[str, Any], source: str = "<memory>") -> VehicleDescription:
    """Validate a parsed vehicle description document (see ``vehicles/*.toml``)."""
    r = _Reader(source)
    name = r.get(doc, "name", "")
    if not isinstance(name, str) or not name:
        raise r.fail("name", f"must be a non-empty string, got {name!r}")
    return VehicleDescription(
        name=name,
        description=str(doc.get("description", "")),
        base=_parse_base(r, r.table(doc, "base", "")),
        rotors=_parse_rotors(r, r.table(doc, "rotors", "")),
        arm=_parse_arm(r, r.table(doc, "arm", "")),
        camera=_parse_camera(r, r.table(doc, "camera", "")),
        objects={k: _parse_object(r, k, v) for k, v in r.get(doc, "objects", "", {}).items()},
        source=source,
    )


def parse_objects(doc: dict[str, Any], source: str = "<memory>") -> dict[str, ObjectDescription]:
    """Objects with markers from a ``name = {dictionary, markers, ...}`` table (topic maps use this too)."""
    r = _Reader(source)
    return {k: _parse_object(r, k, v) for k, v in doc.items()}


def _parse_base(r: _Reader, t: dict[str, Any]) -> BaseDescription:
    return BaseDescription(
        mass=r.number(t, "mass", "base", positive=True),
        inertia=r.vector(t, "inertia", "base", 3, positive=True),
        size=r.vector(t, "size", "base", 3, positive=True),
    )


def _parse_rotors(r: _Reader, t: dict[str, Any]) -> RotorDescription:
    layout = r.get(t, "layout", "rotors")
    if layout not in ROTOR_LAYOUTS:
        raise r.fail("rotors.layout", f"must be one of {', '.join(ROTOR_LAYOUTS)}, got {layout!r}")
    return RotorDescription(
        layout=layout,
        arm_length=r.number(t, "arm_length", "rotors", positive=True),
        max_thrust=r.number(t, "max_thrust", "rotors", positive=True),
        torque_coefficient=r.number(t, "torque_coefficient", "rotors", positive=True),
        time_constant=r.number(t, "time_constant", "rotors", nonneg=True, default=0.0),
    )


def _parse_arm(r: _Reader, t: dict[str, Any]) -> ArmDescription:
    lengths_doc = r.table(t, "lengths", "arm")
    lengths = {k: r.check_number(v, f"arm.lengths.{k}", nonneg=True) for k, v in lengths_doc.items()}
    rows = r.get(t, "dh", "arm")
    if not isinstance(rows, list) or not rows:
        raise r.fail("arm.dh", "must be a non-empty list of tables")
    dh = np.zeros((len(rows), 4))
    for i, row in enumerate(rows):
        where = f"arm.dh[{i}]"
        if not isinstance(row, dict):
            raise r.fail(where, "must be a table with theta_offset_deg, d, a, alpha_deg")
        dh[i, 0] = math.radians(r.number(row, "theta_offset_deg", where))
        dh[i, 1] = _length(r, row, "d", where, lengths)
        dh[i, 2] = _length(r, row, "a", where, lengths)
        dh[i, 3] = math.radians(r.number(row, "alpha_deg", where))
    nu = len(rows)
    masses = r.vector(t, "masses", "arm", nu, positive=True)
    coms_doc = r.get(t, "coms", "arm")
    if not isinstance(coms_doc, list) or len(coms_doc) != nu:
        raise r.fail("arm.coms", f"must be a list of {nu} [x, y, z] entries")
    coms = np.array([r.vector({"c": c}, "c", f"arm.coms[{i}]", 3) for i, c in enumerate(coms_doc)])
    q_low = np.radians(r.vector(t, "q_low_deg", "arm", nu))
    q_high = np.radians(r.vector(t, "q_high_deg", "arm", nu))
    for i in range(nu):
        if not q_low[i] < q_high[i]:
            raise r.fail(f"arm.q_low_deg[{i}]",
                         f"joint {i + 1} limit low {math.degrees(q_low[i]):g} must be below high "
                         f"{math.degrees(q_high[i]):g} (arm.q_high_deg[{i}])")
    q_initial = np.radians(r.vector(t, "q_initial_deg", "arm", nu, default=list(np.degrees(0.5 * (q_low + q_high)))))
    for i in range(nu):
        if not q_low[i] <= q_initial[i] <= q_high[i]:
            raise r.fail(f"arm.q_initial_deg[{i}]", f"{math.degrees(q_initial[i]):g} is outside the joint limits")
    return ArmDescription(
        T_body_arm=r.pose(t, "mount_", "arm"),
        lengths=lengths,
        dh=dh,
        masses=masses,
        coms=coms,
        q_low=q_low,
        q_high=q_high,
        q_initial=q_initial,
        max_joint_rate=r.number(t, "max_joint_rate", "arm", positive=True, default=2.0),
        T_flange_ee=r.pose(t, "tool_", "arm"),
    )


def _length(r: _Reader, row: dict[str, Any], key: str, where: str, lengths: dict[str, float]) -> float:
    value = r.get(row, key, where)
    if isinstance(value, str):
        m = _LENGTH_REF.match(value)
        if m is None or m.group(2) not in lengths:
            raise r.fail(_join(where, key),
                         f"{value!r} is not a number or a name from arm.lengths ({', '.join(lengths)})")
        return -lengths[m.group(2)] if m.group(1) == "-" else lengths[m.group(2)]
    return r.check_number(value, _join(where, key))


def _parse_camera(r: _Reader, t: dict[str, Any]) -> CameraDescription:
    width = int(r.number(t, "width", "camera", positive=True))
    height = int(r.number(t, "height", "camera", positive=True))
    K = np.array([
        [r.number(t, "fx", "camera", positive=True), 0.0, r.number(t, "cx", "camera")],
        [0.0, r.number(t, "fy", "camera", positive=True), r.number(t, "cy", "camera")],
        [0.0, 0.0, 1.0],
    ])
    return CameraDescription(
        T_body_cam=r.pose(t, "mount_", "camera"),
        width=width,
        height=height,
        K=K,
        distortion=r.vector(t, "distortion", "camera", 5, default=[0.0] * 5),
        rate_hz=r.number(t, "rate_hz", "camera", positive=True),
    )


def _parse_object(r: _Reader, name: str, t: Any) -> ObjectDescription:
    where = f"objects.{name}"
    if not isinstance(t, dict):
        raise r.fail(where, "must be a table")
    markers_doc = r.get(t, "markers", where)
    if not isinstance(markers_doc, list) or not markers_doc:
        raise r.fail(f"{where}.markers", "must be a non-empty list of markers")
    markers = []
    for i, m in enumerate(markers_doc):
        mw = f"{where}.markers[{i}]"
        if not isinstance(m, dict):
            raise r.fail(mw, "must be a table with id, size, translation, rpy_deg")
        marker_id = r.get(m, "id", mw)
        if isinstance(marker_id, bool) or not isinstance(marker_id, int) or marker_id < 0:
            raise r.fail(f"{mw}.id", f"must be a non-negative integer, got {marker_id!r}")
        markers.append(MarkerDescription(id=marker_id, size=r.number(m, "size", mw, positive=True),
                                         T_obj_marker=r.pose(m, "", mw)))
    ids = [m.id for m in markers]
    if len(set(ids)) != len(ids):
        raise r.fail(f"{where}.markers", f"marker ids must be unique, got {ids}")
    dictionary = r.get(t, "dictionary", where, "DICT_4X4_50")
    if not isinstance(dictionary, str):
        raise r.fail(f"{where}.dictionary", f"must be a dictionary name, got {dictionary!r}")
    return ObjectDescription(
        name=name,
        dictionary=dictionary,
        size=r.vector(t, "size", where, 3, positive=True, default=[0.1, 0.1, 0.1]),
        markers=tuple(markers),
        T_obj_grasp=r.pose(t, "grasp_", where),
    )
