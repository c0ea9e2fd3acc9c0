"""Scenarios: the shipped TOML files (``grasp``, ``plug``) or a user's, validated.

A scenario names the vehicle and the object, the start (as the gripper's offset from the
pre-grasp pose and the initial orientation error, as in MATH.md S.6.2), the mission thresholds,
the controller settings, the sensors and the task stacks. :meth:`Scenario.initial_conditions`
turns that into the world pose of the object and the vehicle's initial state.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from uamtool.errors import ConfigError
from uamtool.geometry import Array, make_transform, rotz
from uamtool.model import UamModel, UamState
from uamtool.sim.sensors import SensorConfig

__all__ = ["BUILTIN_SCENARIOS", "InitialConditions", "Scenario", "load_scenario"]

BUILTIN_SCENARIOS = ("grasp", "plug")
STACK_TASKS = ("main", "fov", "cog", "joint_limits")


@dataclass(frozen=True)
class InitialConditions:
    """Where everything starts: object pose, vehicle state, the grasp and pre-grasp poses (world)."""

    T_world_obj: Array
    T_world_grasp: Array
    p_world_pre: Array
    state: UamState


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

    def model(self) -> UamModel:
        return UamModel.from_file(self.vehicle)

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

    def controller_config(self, stack: str) -> Any:
        """The ``uamtool.control.ControllerConfig`` of one stack: ``[controller]`` and ``[mission]`` fields."""
        from uamtool.control.config import STACK_PRESETS, ControllerConfig

        tasks = self.stacks[stack]
        preset = next((k for k, v in STACK_PRESETS.items() if v == tasks), None)
        fields = {k: tuple(v) if isinstance(v, list) else v for k, v in {**self.controller, **self.mission}.items()}
        chosen = {"stack": preset} if preset is not None else {"order": tasks}
        try:
            return ControllerConfig(**fields, **chosen, object_name=self.object)
        except TypeError as exc:
            raise ConfigError(f"{self.source}: [controller]/[mission]: {exc} (fields of uamtool.control.ControllerConfig)") from exc
        except ConfigError as exc:
            raise ConfigError(f"{self.source}: {exc}") from exc

    def with_overrides(self, overrides: dict[str, Any]) -> Scenario:
        """A copy with dotted-key overrides applied to the raw document (``controller.gain = 2``)."""
        doc = _deep_copy(self.raw)
        for key, value in overrides.items():
            parts = key.split(".")
            node = doc
            for p in parts[:-1]:
                node = node.setdefault(p, {})
                if not isinstance(node, dict):
                    raise ConfigError(f"{self.source}: override {key!r}: {p!r} is not a table")
            node[parts[-1]] = value
        return parse_scenario(doc, self.source)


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


def parse_scenario(doc: dict[str, Any], source: str = "<memory>") -> Scenario:
    def fail(where: str, what: str) -> ConfigError:
        return ConfigError(f"{source}: {where}: {what}")

    def get(table: dict[str, Any], key: str, where: str, default: Any = ...) -> Any:
        if key not in table:
            if default is ...:
                raise fail(f"{where}{key}", "missing required field")
            return default
        return table[key]

    def num(table: dict[str, Any], key: str, where: str, default: Any = ..., positive: bool = False) -> float:
        v = get(table, key, where, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise fail(f"{where}{key}", f"must be a number, got {v!r}")
        if positive and v <= 0:
            raise fail(f"{where}{key}", f"must be > 0, got {v!r}")
        return float(v)

    def vec(table: dict[str, Any], key: str, where: str, n: int, default: Any = ...) -> Array:
        v = get(table, key, where, default)
        if not isinstance(v, list) or len(v) != n or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise fail(f"{where}{key}", f"must be a list of {n} numbers, got {v!r}")
        return np.array(v, dtype=float)

    start = get(doc, "start", "", {})
    stacks_doc = get(doc, "stacks", "", {"1": ["main"]})
    stacks: dict[str, tuple[str, ...]] = {}
    for label, tasks in stacks_doc.items():
        if not isinstance(tasks, list) or not tasks or any(t not in STACK_TASKS for t in tasks):
            raise fail(f"stacks.{label}", f"must be a list of task names from {', '.join(STACK_TASKS)}, got {tasks!r}")
        stacks[str(label)] = tuple(tasks)
    try:
        sensors = SensorConfig.from_dict(get(doc, "sensors", "", {}))
    except TypeError as exc:
        raise fail("sensors", f"unknown field ({exc})") from exc
    mission = dict(get(doc, "mission", "", {}))
    scenario = Scenario(
        name=str(get(doc, "name", "")),
        description=str(doc.get("description", "")),
        vehicle=str(get(doc, "vehicle", "")),
        object=str(get(doc, "object", "")),
        carried=doc.get("carried"),
        duration=num(doc, "duration", "", positive=True),
        physics_dt=num(doc, "physics_dt", "", 0.001, positive=True),
        floor_height=num(doc, "floor_height", "", -1.0),
        gripper_offset=vec(start, "gripper_offset", "start.", 3),
        base_yaw=np.radians(num(start, "base_yaw_deg", "start.", 0.0)),
        orientation_error_rotvec=vec(start, "orientation_error_rotvec", "start.", 3, [0.0, 0.0, 0.0]),
        mission=mission,
        controller=dict(get(doc, "controller", "", {})),
        sensors=sensors,
        stacks=stacks,
        faults=dict(doc.get("faults", {})),
        source=source,
        raw=doc,
    )
    try:
        model = scenario.model()
    except ConfigError as exc:
        raise fail("vehicle", str(exc)) from exc
    for label in scenario.stacks:
        scenario.controller_config(label)  # validates [controller] and [mission]
    if scenario.object not in model.description.objects:
        raise fail("object", f"{scenario.object!r} is not an object of vehicle {model.description.name!r} "
                   f"({', '.join(model.description.objects)})")
    return scenario
