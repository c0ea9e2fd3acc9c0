"""The topic map: which topic of a log is which stream, plus frames, extrinsics and what to replay with.

A topic map is a TOML file (read with :mod:`tomllib`, never evaluated)::

    [camera]
    image = "/uam/camera/image_raw"        # sensor_msgs/Image or CompressedImage
    info = "/uam/camera/camera_info"       # sensor_msgs/CameraInfo; or K/D/width/height below
    # K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    # D = [k1, k2, p1, p2, k3]
    # width = 640
    # height = 480
    # T_body_cam = [[...4x4...]]            # or position = [x, y, z] with rpy_deg = [r, p, y]

    [imu]
    topic = "/uam/imu"                     # sensor_msgs/Imu
    # rpy_deg_body_imu = [0, 0, 0]          # IMU mounting in B (default: aligned with B)

    [base_pose]                            # T_world_body; PoseStamped, PoseWithCovarianceStamped,
    topic = "/mocap/uam/pose"              # TransformStamped, Odometry, or a TFMessage with
    # parent = "world"                     # parent and child named
    # child = "uam/base_link"

    [joints]
    topic = "/uam/joint_states"            # sensor_msgs/JointState
    # names = ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6"]

    [command]                              # recorded commands (optional)
    twist = "/uam/cmd_vel"                 # TwistStamped
    array = "/uam/cmd"                     # Float64MultiArray

    [control_state]
    topic = "/uam/control/state"           # std_msgs/String, JSON per step (optional)

    [groundtruth]                          # optional, name = topic or {topic, parent, child}
    base = "/groundtruth/uam/pose"
    target = "/groundtruth/target/pose"

    [time]
    source = "header"                      # or "log"
    t_max_diff = 0.02                      # s
    t_offset = 0.0                         # s, added to camera stamps
    # association = "interpolate"          # or "latest", or per stream:
    # association = { base_pose = "latest", joints = "latest", imu = "interpolate" }

    [objects]                              # passed to the pipeline as is (marker layout...)
    [control]                              # passed to the pipeline as is (stack, gains...)

Only ``[camera] image`` is required. :func:`propose_topic_map` builds one from a log's message
types and topic names; :meth:`TopicMap.to_toml` writes it.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uamtool.errors import ConfigError
from uamtool.geometry import make_transform, quat_to_matrix, rpy_to_matrix
from uamtool.io.logs import messages as M
from uamtool.io.logs import topics as default_topics

__all__ = ["CameraSpec", "PoseStream", "Proposal", "TopicMap", "load_topic_map", "propose_topic_map",
           "toml_key", "toml_value", "topic_map_from_dict"]

TIME_SOURCES = ("header", "log")


@dataclass(frozen=True)
class PoseStream:
    """A pose stream: a topic, and for TF topics the parent/child frame pair to pick."""

    topic: str
    parent: str | None = None
    child: str | None = None

    def to_toml_value(self) -> str:
        if self.parent is None and self.child is None:
            return toml_value(self.topic)
        parts = [f"topic = {toml_value(self.topic)}"]
        if self.parent is not None:
            parts.append(f"parent = {toml_value(self.parent)}")
        if self.child is not None:
            parts.append(f"child = {toml_value(self.child)}")
        return "{ " + ", ".join(parts) + " }"


@dataclass(frozen=True)
class CameraSpec:
    """The camera stream, its intrinsics source and its extrinsics ``T_body_cam`` (4x4, optional)."""

    image: str
    info: str | None = None
    calibration: M.CameraInfo | None = None
    T_body_cam: np.ndarray | None = None


@dataclass(frozen=True)
class TopicMap:
    """Which topic is which stream (see the module docstring for the TOML form)."""

    camera: CameraSpec
    imu: str | None = None
    R_body_imu: np.ndarray = field(default_factory=lambda: np.eye(3))
    base_pose: PoseStream | None = None
    joints: str | None = None
    joint_names: tuple[str, ...] | None = None
    command_twist: str | None = None
    command_array: str | None = None
    control_state: str | None = None
    groundtruth: dict[str, PoseStream] = field(default_factory=dict)
    time_source: str = "header"
    t_max_diff: float = 0.02
    t_offset: float = 0.0
    association: str | dict[str, str] = "interpolate"
    objects: dict[str, Any] = field(default_factory=dict)
    control: dict[str, Any] = field(default_factory=dict)
    source: str = "<dict>"

    def topics(self) -> dict[str, str]:
        """Role → topic of every stream the map names (e.g. ``{"camera.image": "/cam", ...}``)."""
        out = {"camera.image": self.camera.image}
        if self.camera.info:
            out["camera.info"] = self.camera.info
        for role, topic in (("imu", self.imu), ("joints", self.joints), ("command.twist", self.command_twist),
                            ("command.array", self.command_array), ("control_state", self.control_state)):
            if topic:
                out[role] = topic
        if self.base_pose:
            out["base_pose"] = self.base_pose.topic
        for name, ps in self.groundtruth.items():
            out[f"groundtruth.{name}"] = ps.topic
        return out

    def to_toml(self) -> str:
        """The map as TOML text (the inverse of :func:`load_topic_map` for the stream part)."""
        lines = ["# uamtool topic map", "[camera]", f"image = {toml_value(self.camera.image)}"]
        if self.camera.info:
            lines.append(f"info = {toml_value(self.camera.info)}")
        if self.camera.calibration is not None:
            c = self.camera.calibration
            lines += [f"K = {toml_value(c.K.tolist())}", f"D = {toml_value(c.D.tolist())}", f"width = {c.width}",
                      f"height = {c.height}"]
        if self.camera.T_body_cam is not None:
            lines.append(f"T_body_cam = {toml_value(np.asarray(self.camera.T_body_cam).tolist())}")
        if self.imu:
            lines += ["", "[imu]", f"topic = {toml_value(self.imu)}"]
        if self.base_pose:
            lines += ["", "[base_pose]", f"topic = {toml_value(self.base_pose.topic)}"]
            if self.base_pose.parent is not None:
                lines.append(f"parent = {toml_value(self.base_pose.parent)}")
            if self.base_pose.child is not None:
                lines.append(f"child = {toml_value(self.base_pose.child)}")
        if self.joints:
            lines += ["", "[joints]", f"topic = {toml_value(self.joints)}"]
            if self.joint_names:
                lines.append(f"names = {toml_value(list(self.joint_names))}")
        if self.command_twist or self.command_array:
            lines += ["", "[command]"]
            if self.command_twist:
                lines.append(f"twist = {toml_value(self.command_twist)}")
            if self.command_array:
                lines.append(f"array = {toml_value(self.command_array)}")
        if self.control_state:
            lines += ["", "[control_state]", f"topic = {toml_value(self.control_state)}"]
        if self.groundtruth:
            lines += ["", "[groundtruth]"] + [f"{toml_key(k)} = {v.to_toml_value()}" for k, v in self.groundtruth.items()]
        lines += ["", "[time]", f"source = {toml_value(self.time_source)}", f"t_max_diff = {toml_value(self.t_max_diff)}",
                  f"t_offset = {toml_value(self.t_offset)}"]
        if self.association != "interpolate":
            a = self.association
            lines.append("association = " + (toml_value(a) if isinstance(a, str) else
                                              "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in a.items()) + " }"))
        return "\n".join(lines) + "\n"


def toml_key(k: str) -> str:
    """A TOML key: bare when it can be, quoted otherwise."""
    return k if k.replace("_", "").replace("-", "").isalnum() else toml_value(k)


def toml_value(v: Any) -> str:
    """A TOML value (bool, int, float with nan/inf, string, array) as text.

    Raises:
        TypeError: another type (tables are written by the callers).
    """
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v)) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


# --------------------------------------------------------------------------------------------
# Loading and validation


def load_topic_map(path: str | Path) -> TopicMap:
    """Read and validate a topic map TOML file.

    Raises:
        ConfigError: unreadable file, TOML syntax error, unknown section/key, wrong value type.
    """
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{p}: topic map not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read topic map: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None
    return topic_map_from_dict(doc, source=str(p))


_SECTIONS: dict[str, set[str]] = {
    "camera": {"image", "info", "K", "D", "width", "height", "distortion_model", "frame_id", "T_body_cam",
               "position", "rpy_deg", "quat_wxyz"},
    "imu": {"topic", "rpy_deg_body_imu"},
    "base_pose": {"topic", "parent", "child"},
    "joints": {"topic", "names"},
    "command": {"twist", "array"},
    "control_state": {"topic"},
    "groundtruth": set(),  # free names
    "time": {"source", "t_max_diff", "t_offset", "association"},
    "objects": set(),
    "control": set(),
}


def _get(sec: Mapping[str, Any], key: str, typ: type | tuple[type, ...], where: str, default: Any = None) -> Any:
    if key not in sec:
        return default
    v = sec[key]
    if typ is float and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    if not isinstance(v, typ) or isinstance(v, bool) and typ is not bool:
        tn = typ.__name__ if isinstance(typ, type) else "/".join(t.__name__ for t in typ)
        raise ConfigError(f"{where}: {key} must be a {tn}, got {v!r}")
    return v


def _matrix(v: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected numbers of shape {shape}, got {v!r}") from None
    if a.size != int(np.prod(shape)) or not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: expected {int(np.prod(shape))} finite numbers (shape {shape}), got {v!r}")
    return a.reshape(shape)


def _pose_stream(v: Any, where: str) -> PoseStream:
    if isinstance(v, str):
        return PoseStream(v)
    if isinstance(v, Mapping):
        unknown = set(v) - {"topic", "parent", "child"}
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))} (topic, parent, child)")
        topic = _get(v, "topic", str, where)
        if not topic:
            raise ConfigError(f"{where}: topic is required")
        return PoseStream(topic, _get(v, "parent", str, where), _get(v, "child", str, where))
    raise ConfigError(f"{where}: expected a topic name or a table {{topic, parent, child}}, got {v!r}")


def topic_map_from_dict(doc: Mapping[str, Any], *, source: str = "<dict>") -> TopicMap:
    """Validate a parsed topic map (see the module docstring). Raises :class:`ConfigError`."""
    unknown = set(doc) - set(_SECTIONS)
    if unknown:
        raise ConfigError(f"{source}: unknown section(s) {', '.join(sorted(unknown))} "
                          f"(known: {', '.join(_SECTIONS)})")
    for name, keys in _SECTIONS.items():
        sec = doc.get(name)
        if sec is None:
            continue
        if not isinstance(sec, Mapping):
            raise ConfigError(f"{source}: [{name}] must be a table")
        if keys and (bad := set(sec) - keys):
            raise ConfigError(f"{source}: [{name}] unknown key(s) {', '.join(sorted(bad))} "
                              f"(known: {', '.join(sorted(keys))})")
    cam = doc.get("camera")
    if not cam or not cam.get("image"):
        raise ConfigError(f"{source}: [camera] image = \"<topic>\" is required")
    w = f"{source}: [camera]"
    image = _get(cam, "image", str, w)
    info = _get(cam, "info", str, w)
    calib = None
    if "K" in cam:
        if "width" not in cam or "height" not in cam:
            raise ConfigError(f"{w}: K needs width and height")
        K = _matrix(cam["K"], (3, 3), f"{w} K")
        D = _matrix(cam.get("D", [0.0] * 5), (len(cam.get("D", [0.0] * 5)),), f"{w} D")
        calib = M.CameraInfo(K=K, D=D, width=_get(cam, "width", int, w), height=_get(cam, "height", int, w),
                             distortion_model=_get(cam, "distortion_model", str, w, "plumb_bob"),
                             frame_id=_get(cam, "frame_id", str, w, ""))
    T_body_cam = None
    if "T_body_cam" in cam:
        T_body_cam = _matrix(cam["T_body_cam"], (4, 4), f"{w} T_body_cam")
    elif "position" in cam:
        pos = _matrix(cam["position"], (3,), f"{w} position")
        if "quat_wxyz" in cam:
            R = quat_to_matrix(_matrix(cam["quat_wxyz"], (4,), f"{w} quat_wxyz"))
        else:
            R = rpy_to_matrix(np.radians(_matrix(cam.get("rpy_deg", [0, 0, 0]), (3,), f"{w} rpy_deg")))
        T_body_cam = make_transform(R, pos)
    camera = CameraSpec(image=image, info=info, calibration=calib, T_body_cam=T_body_cam)

    imu_sec = doc.get("imu", {})
    imu = _get(imu_sec, "topic", str, f"{source}: [imu]")
    R_body_imu = np.eye(3)
    if "rpy_deg_body_imu" in imu_sec:
        R_body_imu = rpy_to_matrix(np.radians(_matrix(imu_sec["rpy_deg_body_imu"], (3,), f"{source}: [imu] rpy_deg_body_imu")))
    base_pose = _pose_stream(dict(doc["base_pose"]), f"{source}: [base_pose]") if "base_pose" in doc else None
    j = doc.get("joints", {})
    names = _get(j, "names", list, f"{source}: [joints]")
    if names is not None and not all(isinstance(n, str) for n in names):
        raise ConfigError(f"{source}: [joints] names must be a list of strings")
    c = doc.get("command", {})
    t = doc.get("time", {})
    wt = f"{source}: [time]"
    time_source = _get(t, "source", str, wt, "header")
    if time_source not in TIME_SOURCES:
        raise ConfigError(f"{wt}: source must be one of {TIME_SOURCES}, got {time_source!r}")
    t_max_diff = _get(t, "t_max_diff", float, wt, 0.02)
    if not t_max_diff > 0:
        raise ConfigError(f"{wt}: t_max_diff must be > 0, got {t_max_diff}")
    gt = {str(k): _pose_stream(v, f"{source}: [groundtruth] {k}") for k, v in doc.get("groundtruth", {}).items()}
    association = t.get("association", "interpolate")
    modes = ("interpolate", "latest")
    streams = ("base_pose", "joints", "imu", "groundtruth")
    if isinstance(association, str):
        if association not in modes:
            raise ConfigError(f"{wt}: association must be one of {modes} or a table per stream, got {association!r}")
    elif isinstance(association, Mapping):
        association = dict(association)
        for k, v in association.items():
            if k not in streams or v not in modes:
                raise ConfigError(f"{wt}: association {k} = {v!r}: streams are {', '.join(streams)}, "
                                  f"modes {', '.join(modes)}")
    else:
        raise ConfigError(f"{wt}: association must be a string or a table, got {association!r}")
    return TopicMap(
        camera=camera, imu=imu, R_body_imu=R_body_imu, base_pose=base_pose,
        joints=_get(j, "topic", str, f"{source}: [joints]"), joint_names=tuple(names) if names else None,
        command_twist=_get(c, "twist", str, f"{source}: [command]"),
        command_array=_get(c, "array", str, f"{source}: [command]"),
        control_state=_get(doc.get("control_state", {}), "topic", str, f"{source}: [control_state]"),
        groundtruth=gt, time_source=time_source, t_max_diff=float(t_max_diff),
        t_offset=float(_get(t, "t_offset", float, wt, 0.0)), association=association, objects=dict(doc.get("objects", {})),
        control=dict(doc.get("control", {})), source=source)


# --------------------------------------------------------------------------------------------
# Proposal


@dataclass
class Proposal:
    """A proposed topic map, the candidates per role and why it may be ambiguous.

    Attributes:
        topic_map: The proposal (None when no camera topic was found).
        candidates: role → every topic that fits the role's message types.
        ambiguous: one line per role with several equally good candidates (the first is used).
    """

    topic_map: TopicMap | None
    candidates: dict[str, list[str]]
    ambiguous: list[str]

    @property
    def unambiguous(self) -> bool:
        """True when a map was found and no role had to choose between equal candidates."""
        return self.topic_map is not None and not self.ambiguous

    def to_toml(self) -> str:
        if self.topic_map is None:
            return "# no camera topic (sensor_msgs/Image or CompressedImage) found: no topic map proposed\n"
        head = "".join(f"# ambiguous: {a}\n" for a in self.ambiguous)
        return head + self.topic_map.to_toml()


_HINTS = {
    "camera.image": ("image_raw", "image_rect", "image", "camera", "cam"),
    "camera.info": ("camera_info",),
    "imu": ("imu",),
    "base_pose": ("mocap", "vicon", "vrpn", "optitrack", "pose", "odom"),
    "joints": ("joint_states", "joint"),
    "command.twist": ("cmd_vel", "cmd"),
    "command.array": ("cmd",),
    "control_state": ("control", "state"),
}


def _score(role: str, topic: str) -> int:
    t = topic.lower()
    defaults = {"camera.image": default_topics.IMAGE, "camera.info": default_topics.CAMERA_INFO,
                "imu": default_topics.IMU, "base_pose": default_topics.MOCAP_BASE,
                "joints": default_topics.JOINT_STATES, "command.twist": default_topics.CMD_VEL,
                "command.array": default_topics.CMD, "control_state": default_topics.CONTROL_STATE}
    if defaults.get(role) == topic:
        return 100
    hints = _HINTS.get(role, ())
    for i, h in enumerate(hints):
        if h in t:
            return 50 - i
    return 0


def _is_groundtruth(topic: str) -> bool:
    t = topic.lower()
    return "groundtruth" in t or "ground_truth" in t or t.startswith("/gt/")


def propose_topic_map(topic_types: Mapping[str, str], *, tf_pairs: Mapping[str, list[tuple[str, str]]] | None = None
                      ) -> Proposal:
    """Propose a topic map from ``{topic: msgtype}`` (and, for TF topics, the parent/child pairs seen).

    Rules: each role takes the topic whose type fits and whose name scores best (uamtool's
    default names first, then names containing hints such as ``image_raw``, ``mocap``,
    ``joint_states``); topics with ``groundtruth`` in their name become ground truth; a TF topic
    is used for the base pose only when it carries exactly one transform chain candidate.
    """
    roles_types = {
        "camera.image": M.IMAGE_TYPES, "camera.info": M.CAMERA_INFO_TYPES, "imu": M.IMU_TYPES,
        "base_pose": tuple(x for x in M.POSE_TYPES if x not in M.TF_TYPES), "joints": M.JOINT_TYPES,
        "command.twist": M.TWIST_TYPES, "command.array": M.ARRAY_TYPES, "control_state": M.STRING_TYPES,
    }
    candidates: dict[str, list[str]] = {}
    ambiguous: list[str] = []
    chosen: dict[str, str] = {}
    gt: dict[str, PoseStream] = {}
    for role, types in roles_types.items():
        cands = [t for t, ty in topic_types.items() if ty in types]
        if role == "base_pose":
            for t in cands:
                if _is_groundtruth(t):
                    parts = [p for p in t.strip("/").split("/") if p.lower() not in ("groundtruth", "ground_truth", "gt",
                                                                                      "pose")]
                    name = parts[0] if parts else "base"
                    gt["base" if name == "uam" else name] = PoseStream(t)
            cands = [t for t in cands if not _is_groundtruth(t)]
        if not cands:
            continue
        def total(t: str, types: tuple[str, ...] = types) -> int:
            # name first; then the order of the role's types (Image before CompressedImage, stamped first)
            return 10 * _score(role, t) + (len(types) - types.index(topic_types[t]))

        ranked = sorted(cands, key=lambda t: (-total(t), t))
        candidates[role] = ranked
        chosen[role] = ranked[0]
        if len(ranked) > 1 and total(ranked[0]) == total(ranked[1]):
            ambiguous.append(f"{role}: {', '.join(ranked)} (took {ranked[0]})")
    if "base_pose" not in chosen and tf_pairs:
        dynamic = {t: pairs for t, pairs in tf_pairs.items() if not t.endswith("_static") and pairs}
        all_pairs = [(t, p, c) for t, pairs in dynamic.items() for (p, c) in pairs]
        if all_pairs:
            candidates["base_pose"] = [f"{t} {p}->{c}" for t, p, c in all_pairs]
            ranked = sorted(all_pairs, key=lambda x: (-_score("base_pose", x[2]) - ("base" in x[2]) * 10, x))
            t, p, c = ranked[0]
            chosen_tf = PoseStream(t, p, c)
            if len(all_pairs) > 1:
                ambiguous.append(f"base_pose: {len(all_pairs)} TF pairs on {', '.join(dynamic)} (took {p}->{c})")
        else:
            chosen_tf = None
    else:
        chosen_tf = None
    if "camera.image" not in chosen:
        return Proposal(None, candidates, ambiguous)
    # Prefer the CameraInfo in the image's namespace.
    if "camera.info" in candidates and len(candidates["camera.info"]) > 1:
        ns = chosen["camera.image"].rsplit("/", 2)[0]
        same = [t for t in candidates["camera.info"] if t.startswith(ns + "/")]
        if len(same) == 1:
            chosen["camera.info"] = same[0]
            ambiguous = [a for a in ambiguous if not a.startswith("camera.info")]
    base = PoseStream(chosen["base_pose"]) if "base_pose" in chosen else chosen_tf
    tm = TopicMap(camera=CameraSpec(image=chosen["camera.image"], info=chosen.get("camera.info")),
                  imu=chosen.get("imu"), base_pose=base, joints=chosen.get("joints"),
                  command_twist=chosen.get("command.twist"), command_array=chosen.get("command.array"),
                  control_state=chosen.get("control_state"), groundtruth=gt, source="<proposed>")
    return Proposal(tm, candidates, ambiguous)
