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

from uamtool import config
from uamtool.errors import ConfigError
from uamtool.geometry import make_transform, quat_to_matrix, rpy_to_matrix
from uamtool.io.logs import messages as M
from uamtool.io.logs import topics as default_topics
from uamtool.model.description import OBJECT_TABLE, parse_objects

__all__ = ["ASSOCIATION", "REPLAY_OPTIONS", "CameraSpec", "PoseStream", "Proposal", "TopicMap", "check_replay_options",
           "load_topic_map", "propose_topic_map",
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
        ConfigError: unreadable file, TOML syntax error, an unknown key (with the nearest valid
            one), a value of the wrong type or out of range (:mod:`uamtool.config`).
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


ASSOCIATION_MODES = ("interpolate", "latest")
ASSOCIATION_STREAMS = ("base_pose", "joints", "imu", "groundtruth")
#: ``association``: one mode for every stream, or a table of modes per stream.
ASSOCIATION = config.Either((config.String(choices=ASSOCIATION_MODES), config.Table(
    {k: config.optional(config.String(choices=ASSOCIATION_MODES)) for k in ASSOCIATION_STREAMS})))
#: The options of a replay over its topic map's ``[time]`` (``uamtool replay --t-max-diff ...``,
#: a batch file's ``[[replay]]`` block): times in s, ``start``/``end`` from the log start.
REPLAY_OPTIONS: dict[str, config.Spec] = {
    "time_source": config.String(choices=TIME_SOURCES), "association": ASSOCIATION, "t_offset": config.Number(),
    "t_max_diff": config.Number(gt=0.0), "start": config.Number(ge=0.0), "end": config.Number(gt=0.0),
}


def check_replay_options(options: Mapping[str, Any], ctx: config.Context, key: str = "") -> dict[str, Any]:
    """Replay options (:data:`REPLAY_OPTIONS`; ``None`` = not given) checked, ``end`` after ``start``.

    Raises:
        ConfigError: ``<origin>: <problem>`` (``--start: must be finite, got nan``).
    """
    given = {k: v for k, v in options.items() if v is not None}
    table = config.Table({k: config.optional(s) for k, s in REPLAY_OPTIONS.items()})
    out = config.validate(table, given, ctx, key)
    if "start" in out and "end" in out and not out["start"] < out["end"]:
        raise ctx.fail(config.join(key, "end"), f"must be after start ({out['start']:g}), got {out['end']:g}")
    return out


def _schema() -> config.Table:
    """The topic map's tables (see the module docstring), for :func:`uamtool.config.validate`."""
    s, opt, req = config.String(), config.optional, config.required
    pose = config.Table({"topic": req(s), "parent": opt(s), "child": opt(s)})
    return config.Table({
        "camera": req(config.Table({
            "image": req(s), "info": opt(s), "K": opt(config.matrix(3, 3)), "D": opt(config.Array(config.Number())),
            "width": opt(config.Integer(gt=0)), "height": opt(config.Integer(gt=0)), "distortion_model": opt(s),
            "frame_id": opt(config.String(empty=True)), "T_body_cam": opt(config.matrix(4, 4)),
            "position": opt(config.vector(3)), "rpy_deg": opt(config.vector(3)), "quat_wxyz": opt(config.vector(4)),
        })),
        "imu": opt(config.Table({"topic": opt(s), "rpy_deg_body_imu": opt(config.vector(3))})),
        "base_pose": opt(pose),
        "joints": opt(config.Table({"topic": opt(s), "names": opt(config.Array(s))})),
        "command": opt(config.Table({"twist": opt(s), "array": opt(s)})),
        "control_state": opt(config.Table({"topic": opt(s)})),
        "groundtruth": opt(config.Table(extra=config.Either((s, pose))), {}),
        "time": opt(config.Table({
            "source": opt(config.String(choices=TIME_SOURCES), "header"),
            "t_max_diff": opt(config.Number(gt=0.0), 0.02),
            "t_offset": opt(config.Number(), 0.0),
            "association": opt(ASSOCIATION, "interpolate"),
        }), {}),
        "objects": opt(config.Table(extra=OBJECT_TABLE), {}),
        "control": opt(config.Table({"vehicle": opt(s), "object": opt(s), "carried": opt(s),
                                     "stack": opt(config.Either((s, config.Integer()))),
                                     "config": opt(config.controller_table())}), {}),
    })


def _pose_stream(v: str | dict[str, Any]) -> PoseStream:
    return PoseStream(v) if isinstance(v, str) else PoseStream(v["topic"], v.get("parent"), v.get("child"))


def topic_map_from_dict(doc: Mapping[str, Any], *, source: str = "<dict>") -> TopicMap:
    """Validate a parsed topic map (see the module docstring). Raises :class:`ConfigError`."""
    ctx = config.Context(source)
    v = config.validate(_schema(), doc, ctx)
    cam = v["camera"]
    calib = None
    if "K" in cam:
        for key in ("width", "height"):
            if key not in cam:
                raise ctx.fail(f"camera.{key}", "missing required field (camera.K is given)")
        calib = M.CameraInfo(K=np.array(cam["K"]), D=np.array(cam.get("D", [0.0] * 5)), width=cam["width"],
                             height=cam["height"], distortion_model=cam.get("distortion_model", "plumb_bob"),
                             frame_id=cam.get("frame_id", ""))
    T_body_cam = None
    if "T_body_cam" in cam:
        T_body_cam = np.array(cam["T_body_cam"])
    elif "position" in cam:
        if "quat_wxyz" in cam:
            if not np.linalg.norm(cam["quat_wxyz"]) > 0.0:
                raise ctx.fail("camera.quat_wxyz", "must not be all zeros")
            R = quat_to_matrix(np.array(cam["quat_wxyz"]))
        else:
            R = rpy_to_matrix(np.radians(cam.get("rpy_deg", [0.0, 0.0, 0.0])))
        T_body_cam = make_transform(R, np.array(cam["position"]))
    camera = CameraSpec(image=cam["image"], info=cam.get("info"), calibration=calib, T_body_cam=T_body_cam)
    imu_sec, j, c, t = v.get("imu", {}), v.get("joints", {}), v.get("command", {}), v["time"]
    parse_objects(v["objects"], source)  # marker ids unique within each object
    R_body_imu = rpy_to_matrix(np.radians(imu_sec["rpy_deg_body_imu"])) if "rpy_deg_body_imu" in imu_sec else np.eye(3)
    control = v["control"]
    if "config" in control:  # ControllerConfig's own checks between fields, named in this file
        config.controller_config({"object_name": control.get("object", "target"), **control["config"]}, ctx,
                                 {k: f"control.config.{k}" for k in control["config"]})
    return TopicMap(
        camera=camera, imu=imu_sec.get("topic"), R_body_imu=R_body_imu,
        base_pose=_pose_stream(v["base_pose"]) if "base_pose" in v else None,
        joints=j.get("topic"), joint_names=tuple(j["names"]) if j.get("names") else None,
        command_twist=c.get("twist"), command_array=c.get("array"),
        control_state=v.get("control_state", {}).get("topic"),
        groundtruth={k: _pose_stream(g) for k, g in v["groundtruth"].items()}, time_source=t["source"],
        t_max_diff=t["t_max_diff"], t_offset=t["t_offset"], association=t["association"],
        objects=v["objects"], control=control, source=source)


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
