"""Scenarios: the shipped TOML files (``grasp``, ``plug``) or a user's, validated.

A scenario names the vehicle and the object, the start (as the gripper's offset from the
pre-grasp pose and the initial orientation error, as in docs/math.md S.6.2), the mission thresholds,
the controller settings, the sensors and the task stacks. :meth:`Scenario.initial_conditions`
turns that into the world pose of the object and the vehicle's initial state.

Every table is read strictly (:mod:`uamtool.config`): ``[controller]`` and ``[mission]`` take
the fields of :class:`~uamtool.control.config.ControllerConfig` (read from the dataclass),
``[sensors]`` those of :class:`~uamtool.sim.sensors.SensorConfig` that the simulator reads,
``[faults]`` the keys of :data:`FAULT_KEYS`; an unknown key is refused with the nearest valid one.

``[faults]`` (all optional; :class:`CalibrationFaults` is what the simulator reads of the last four):

* ``occlude = [[t0, t1], ...]``: the markers are hidden in these windows (s);
* ``weak_motors = [[t0, t1, fraction], ...]``: every rotor's thrust is capped at ``fraction`` of
  the hover thrust in these windows;
* ``camera_extrinsics_error = { translation = [dx, dy, dz], rpy_deg = [r, p, y] }``: the camera is
  mounted at ``T_body_cam_true = T_body_cam @ T_error``, ``T_error = (R(rpy), translation)`` in the
  camera's optical frame (m, deg; ``R = Rz(y) Ry(p) Rx(r)``), while the estimator and the controller
  use the description's ``T_body_cam``;
* ``joint_offsets_deg = [...]``, one per arm joint: the encoders read ``q_true + offset``;
* ``intrinsics_error = { fx = 1.01, fy = 0.99, cx = 0.0, cy = 0.0 }``: the true camera has
  ``fx * K_fx``, ``fy * K_fy`` (factors > 0) and ``K_cx + cx``, ``K_cy + cy`` (px), while the
  estimator uses the description's calibration ``K``;
* ``camera_time_offset = d`` (s): the camera's header stamps (Image and CameraInfo of the recording)
  are the capture time plus ``d``; see :class:`CalibrationFaults`.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from uamtool import config
from uamtool.control.config import STACK_PRESETS, ControllerConfig
from uamtool.errors import ConfigError
from uamtool.geometry import Array, make_transform, rotz, rpy_to_matrix
from uamtool.model import UamModel, UamState
from uamtool.model.description import VehicleDescription
from uamtool.sim.sensors import SensorConfig

__all__ = ["BUILTIN_SCENARIOS", "FAULT_KEYS", "CalibrationFaults", "InitialConditions", "Scenario", "load_scenario"]

BUILTIN_SCENARIOS = ("grasp", "plug")
STACK_TASKS = ("main", "fov", "cog", "joint_limits")
#: The keys of ``[faults]`` (module docstring).
FAULT_KEYS = ("occlude", "weak_motors", "camera_extrinsics_error", "joint_offsets_deg", "intrinsics_error",
              "camera_time_offset")


@dataclass(frozen=True)
class InitialConditions:
    """Where everything starts: object pose, vehicle state, the grasp and pre-grasp poses (world)."""

    T_world_obj: Array
    T_world_grasp: Array
    p_world_pre: Array
    state: UamState


@dataclass(frozen=True)
class CalibrationFaults:
    """What differs between the simulated vehicle and the calibration its estimator and controller use.

    The simulator builds its world, its renderer and its ideal-vision projection from
    :meth:`true_description` (the camera where it really is, with its true intrinsics) and offsets
    the joint encoders; the pipeline keeps the scenario's vehicle description.

    Attributes:
        T_error: (4, 4) the camera mounting error: ``T_body_cam_true = T_body_cam @ T_error``.
        joint_offsets: (dof,) rad, added to every joint measurement (encoders and the recording).
        fx, fy: factors of the true focal lengths over the calibrated ones.
        cx, cy: px, the true principal point minus the calibrated one.
        camera_time_offset: s; the camera's header stamps are the capture time plus this. The
            simulator's pipeline, like a replay of the recording with its ``topics.toml``
            (``source = "log"``), works in the time the frame reached it (the log time, the capture
            time: no camera latency is simulated), so the closed loop does not change; a replay
            that takes the header stamps (``--time-source header``) associates the motion capture,
            IMU and joints at the wrong time unless its ``--t-offset`` is ``-camera_time_offset``.
    """

    T_error: Array = field(default_factory=lambda: np.eye(4))
    joint_offsets: Array | None = None
    fx: float = 1.0
    fy: float = 1.0
    cx: float = 0.0
    cy: float = 0.0
    camera_time_offset: float = 0.0

    @classmethod
    def from_faults(cls, faults: Mapping[str, Any], dof: int) -> CalibrationFaults:
        """From a validated ``[faults]`` table (absent keys: no fault)."""
        ext = faults.get("camera_extrinsics_error") or {}
        T_error = make_transform(rpy_to_matrix(np.radians(ext.get("rpy_deg", [0.0, 0.0, 0.0]))),
                                 ext.get("translation", [0.0, 0.0, 0.0]))
        offsets = faults.get("joint_offsets_deg")
        intr = faults.get("intrinsics_error") or {}
        return cls(T_error, np.radians(offsets) if offsets else np.zeros(dof),
                   *(float(intr.get(k, d)) for k, d in (("fx", 1.0), ("fy", 1.0), ("cx", 0.0), ("cy", 0.0))),
                   camera_time_offset=float(faults.get("camera_time_offset", 0.0)))

    @property
    def camera_moved(self) -> bool:
        """Whether the camera is mounted off (``T_error`` is not the identity)."""
        return not np.array_equal(self.T_error, np.eye(4))

    @property
    def intrinsics_changed(self) -> bool:
        return (self.fx, self.fy, self.cx, self.cy) != (1.0, 1.0, 0.0, 0.0)

    def true_K(self, K: ArrayLike) -> Array:
        """The true camera matrix of a calibrated ``K``."""
        K_true = np.array(K, dtype=float)
        K_true[0, 0] *= self.fx
        K_true[1, 1] *= self.fy
        K_true[0, 2] += self.cx
        K_true[1, 2] += self.cy
        return K_true

    def true_description(self, desc: VehicleDescription) -> VehicleDescription:
        """The vehicle as it really is: ``desc`` with the camera mounted at ``T_body_cam @ T_error`` and
        the true intrinsics (the same object when there is no camera fault)."""
        if not (self.camera_moved or self.intrinsics_changed):
            return desc
        cam = dataclasses.replace(desc.camera, T_body_cam=desc.camera.T_body_cam @ self.T_error,
                                  K=self.true_K(desc.camera.K))
        return dataclasses.replace(desc, camera=cam)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; ``source`` is the file it came from."""

    name: str
    description: str
    vehicle: str
    object: str
    carried: str | None
    duration: float
    physics_dt: float
    floor_height: float
    gripper_offset: Array
    base_yaw: float
    orientation_error_rotvec: Array
    mission: dict[str, Any]
    controller: dict[str, Any]
    sensors: SensorConfig
    stacks: dict[str, tuple[str, ...]]
    faults: dict[str, Any] = field(default_factory=dict)
    source: str = "<memory>"
    raw: dict[str, Any] = field(default_factory=dict)
    origins: dict[str, str] = field(default_factory=dict)  # dotted key -> the override that set it

    def model(self) -> UamModel:
        return UamModel.from_file(self.vehicle)

    def calibration_faults(self, dof: int) -> CalibrationFaults:
        """The ``[faults]`` that make the simulated vehicle differ from its calibration."""
        return CalibrationFaults.from_faults(self.faults, dof)

    def initial_conditions(self, model: UamModel) -> InitialConditions:
        """Object at the world origin, oriented so the grasp orientation is ``exp(S(w)) R_e(0)``."""
        obj = model.description.objects[self.object]
        R_body0 = rotz(self.base_yaw)
        T_body_ee0 = model.arm(model.q_initial).T_body_ee
        R_world_grasp = Rotation.from_rotvec(self.orientation_error_rotvec).as_matrix() @ R_body0 @ T_body_ee0[:3, :3]
        R_world_obj = R_world_grasp @ obj.T_obj_grasp[:3, :3].T
        T_world_obj = make_transform(R_world_obj, np.zeros(3))
        T_world_grasp = T_world_obj @ obj.T_obj_grasp
        p_pre = T_world_grasp[:3, 3] + np.array([0.0, 0.0, float(self.mission.get("pre_grasp_offset", 0.1))])
        p_ee0 = p_pre + self.gripper_offset
        p_base0 = p_ee0 - R_body0 @ T_body_ee0[:3, 3]
        return InitialConditions(T_world_obj, T_world_grasp, p_pre,
                                 UamState(p_base0, [0.0, 0.0, self.base_yaw], model.q_initial))

    def controller_config(self, stack: str) -> ControllerConfig:
        """The ``uamtool.control.ControllerConfig`` of one stack: ``[controller]`` and ``[mission]`` fields."""
        return _controller_config(self.controller, self.mission, self.stacks, stack, self.object,
                                  config.Context(self.source, self.origins))

    def with_overrides(self, overrides: Mapping[str, Any], origins: Mapping[str, str] | None = None) -> Scenario:
        """A copy with dotted-key overrides applied to the raw document (``controller.gain_position = 2``).

        ``origins`` names what set each key (``{"duration": "--duration"}``; default ``<file>:
        override <key>``): a bad value, or a key the scenario does not have, is reported as that,
        not as the scenario file's.
        """
        labels = {**self.origins, **{k: f"{self.source}: override {k}" for k in overrides}, **(origins or {})}
        ctx = config.Context(self.source, labels)
        doc = _deep_copy(self.raw)
        for key, value in overrides.items():
            parts = key.split(".")
            node = doc
            for n, p in enumerate(parts[:-1]):
                node = node.setdefault(p, {})
                if not isinstance(node, dict):
                    raise ctx.fail(key, f"{'.'.join(parts[:n + 1])} is not a table")
            node[parts[-1]] = value
        return parse_scenario(doc, self.source, labels)


def _deep_copy(doc: Any) -> Any:
    if isinstance(doc, dict):
        return {k: _deep_copy(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_deep_copy(v) for v in doc]
    return doc


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name (``grasp``, ``plug``) or a scenario TOML file."""
    if str(name_or_path) in BUILTIN_SCENARIOS:
        path = Path(str(resources.files("uamtool.sim") / "scenarios" / f"{name_or_path}.toml"))
    else:
        path = Path(name_or_path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read scenario ({exc.strerror}); built-in scenarios: "
                          f"{', '.join(BUILTIN_SCENARIOS)}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from exc
    return parse_scenario(doc, str(path))


#: The ``[controller]`` and ``[mission]`` tables: fields of ControllerConfig, less those the
#: scenario sets itself (the stack from ``[stacks]``, the object from ``object``).
_CONTROLLER_SET_BY_SCENARIO = ("stack", "order", "object_name")


def _schema() -> config.Table:
    number, vec = config.Number, config.vector
    controller = config.controller_table(exclude=_CONTROLLER_SET_BY_SCENARIO)
    start = config.Table({"gripper_offset": config.required(vec(3)), "base_yaw_deg": config.optional(number(), 0.0),
                          "orientation_error_rotvec": config.optional(vec(3), [0.0, 0.0, 0.0])})
    faults = config.Table({
        "occlude": config.optional(config.Array(vec(2, ge=0.0)), []),
        "weak_motors": config.optional(config.Array(vec(3, ge=0.0)), []),
        "camera_extrinsics_error": config.optional(config.Table({
            "translation": config.optional(vec(3), [0.0, 0.0, 0.0]),
            "rpy_deg": config.optional(vec(3, ge=-180.0, le=180.0), [0.0, 0.0, 0.0])})),
        "joint_offsets_deg": config.optional(config.Array(number(ge=-180.0, le=180.0))),
        "intrinsics_error": config.optional(config.Table({
            "fx": config.optional(number(gt=0.0), 1.0), "fy": config.optional(number(gt=0.0), 1.0),
            "cx": config.optional(number(), 0.0), "cy": config.optional(number(), 0.0)})),
        "camera_time_offset": config.optional(number(), 0.0),
    })
    assert tuple(faults.fields) == FAULT_KEYS
    return config.Table({
        "name": config.required(config.String()),
        "description": config.optional(config.String(empty=True), ""),
        "vehicle": config.required(config.String()),
        "object": config.required(config.String()),
        "carried": config.optional(config.String()),
        "duration": config.required(number(gt=0.0)),
        "physics_dt": config.optional(number(gt=0.0), 0.001),
        "floor_height": config.optional(number(), -1.0),
        "start": config.required(start),
        "mission": config.optional(controller, {}),
        "controller": config.optional(controller, {}),
        "sensors": config.optional(SensorConfig.schema(), {}),
        "faults": config.optional(faults, {}),
        "stacks": config.optional(config.Table(extra=config.Array(config.String(), min_length=1)), {"1": ["main"]}),
    })


def parse_scenario(doc: dict[str, Any], source: str = "<memory>", origins: Mapping[str, str] | None = None
                   ) -> Scenario:
    """Validate a parsed scenario document (see ``scenarios/*.toml``); ``origins`` as in
    :meth:`Scenario.with_overrides`.

    Raises:
        ConfigError: ``<file>: <dotted.key>: <problem>`` (or ``<override>: <problem>``).
    """
    ctx = config.Context(source, dict(origins or {}))
    v = config.validate(_schema(), doc, ctx)
    for key in v["mission"].keys() & v["controller"].keys():
        raise ctx.fail(f"mission.{key}", "is also set in [controller]; set it in one of the two tables")
    for label, tasks in v["stacks"].items():
        if any(t not in STACK_TASKS for t in tasks):
            raise ctx.fail(f"stacks.{label}", f"must be a list of task names from {', '.join(STACK_TASKS)}, "
                           f"got {config.describe(tasks)}")
    for name in ("occlude", "weak_motors"):
        for i, window in enumerate(v["faults"][name]):
            if not window[0] < window[1]:
                raise ctx.fail(f"faults.{name}[{i}]", f"the window must end after it starts, got {window[:2]}")
    scenario = Scenario(
        name=v["name"],
        description=v["description"],
        vehicle=v["vehicle"],
        object=v["object"],
        carried=v.get("carried"),
        duration=v["duration"],
        physics_dt=v["physics_dt"],
        floor_height=v["floor_height"],
        gripper_offset=np.array(v["start"]["gripper_offset"]),
        base_yaw=np.radians(v["start"]["base_yaw_deg"]),
        orientation_error_rotvec=np.array(v["start"]["orientation_error_rotvec"]),
        mission=v["mission"],
        controller=v["controller"],
        sensors=SensorConfig.from_dict(v["sensors"]),
        stacks={str(k): tuple(t) for k, t in v["stacks"].items()},
        faults=v["faults"],
        source=source,
        raw=doc,
        origins=dict(ctx.origins),
    )
    try:
        model = scenario.model()
    except ConfigError as exc:
        raise ctx.fail("vehicle", str(exc)) from exc
    for label in scenario.stacks:
        scenario.controller_config(label)  # ControllerConfig's own checks between fields
    for key in ("object", "carried"):
        name = v.get(key)
        if name is not None and name not in model.description.objects:
            raise ctx.fail(key, f"{name!r} is not an object of vehicle {model.description.name!r} "
                           f"({', '.join(model.description.objects)})")
    if scenario.carried is not None and scenario.carried != scenario.object:
        objects = model.description.objects
        shared = sorted({m.id for m in objects[scenario.object].markers} & {m.id for m in objects[scenario.carried].markers})
        if shared:
            raise ctx.fail("carried", f"objects {scenario.object!r} and {scenario.carried!r} of vehicle "
                           f"{model.description.name!r} share marker id(s) {shared}; give each object its own ids")
    first_frame = 1.0 / model.description.camera.rate_hz
    offset = float(v["faults"].get("camera_time_offset", 0.0))
    if offset < -first_frame:
        raise ctx.fail("faults.camera_time_offset", f"{offset:g} s would stamp the first camera frame (at "
                       f"{first_frame:g} s) before time 0; use an offset of at least {-first_frame:g} s")
    offsets = v["faults"].get("joint_offsets_deg")
    if offsets is not None and len(offsets) != model.dof:
        raise ctx.fail("faults.joint_offsets_deg", f"must have one offset per arm joint ({model.dof} for vehicle "
                       f"{model.description.name!r}), got {len(offsets)}")
    return scenario


def _controller_config(controller: Mapping[str, Any], mission: Mapping[str, Any], stacks: Mapping[str, tuple[str, ...]],
                       stack: str, object_name: str, ctx: config.Context) -> ControllerConfig:
    tasks = stacks[stack]
    preset = next((k for k, v in STACK_PRESETS.items() if v == tasks), None)
    chosen: dict[str, Any] = {"stack": preset} if preset is not None else {"order": tasks}
    keys = {**{k: f"controller.{k}" for k in controller}, **{k: f"mission.{k}" for k in mission},
            "stack": f"stacks.{stack}", "order": f"stacks.{stack}", "object_name": "object"}
    return config.controller_config({**controller, **mission, **chosen, "object_name": object_name}, ctx, keys)
