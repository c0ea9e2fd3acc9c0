"""``uamtool replay`` as a library call: a log through the same Pipeline as the simulator.

Every camera frame of the log goes through detection → multi-marker PnP → task stack →
command, by the same :class:`uamtool.pipeline.Pipeline` the simulator uses, and the run
directory of DESIGN.md is written: ``timeseries.parquet`` (task errors, active stack, the
computed command, the recorded command when present and their difference), the object pose
estimate and ground truth (``poses/*.tum``, evo-compatible) and ``timing.parquet``.

What to replay with comes from the topic map's ``[control]`` table::

    [control]
    vehicle = "section6-quadrotor"   # a built-in vehicle or a description TOML
    object = "target"                # the object of the description the markers belong to
    stack = "4"                      # label written to the time series
    [control.config]                 # uamtool.control.ControllerConfig fields (stack, gains, ...)

    [objects.marker]                 # marker layouts, as in a vehicle description (optional)
    dictionary = "DICT_5X5_1000"
    markers = [{ id = 1, size = 0.145 }]

A log without base pose, joints or IMU (a camera-only log) is replayed through detection and
pose estimation only: the time series has the vision columns, NaN for the control ones, and
``poses/estimate.tum`` holds ``T_cam_obj``.

``uamtool simulate`` writes such a map as ``topics.toml`` next to ``recording.mcap``; replay
finds it there when no map is given.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from uamtool.errors import ConfigError, InputError, LogError
from uamtool.geometry import Array

__all__ = ["ReplayResult", "find_topic_map", "replay"]

Progress = Callable[[int, int | None], None]  # frames done, frames expected (or None)


class ReplayResult:
    """What a replay produced: the run folder, the source's summary and frame counts."""

    def __init__(self, run_dir: Path, summary: Any, frames: int, with_pose: int, wall_s: float) -> None:
        self.run_dir, self.summary, self.frames, self.with_pose, self.wall_s = run_dir, summary, frames, with_pose, wall_s

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else float("nan")


def find_topic_map(log: Path) -> Path | None:
    """``topics.toml`` next to the log (a simulate run folder) or inside a bag folder."""
    for cand in ((log / "topics.toml") if log.is_dir() else None, log.parent / "topics.toml",
                 log.with_suffix(".topics.toml")):
        if cand is not None and cand.is_file():
            return cand
    return None


def _controller(model: Any, control: dict[str, Any], source: str) -> Any:
    from uamtool.control import Controller, ControllerConfig

    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in dict(control.get("config", {})).items()}
    fields.setdefault("object_name", control.get("object", "target"))
    try:
        return Controller(model, ControllerConfig(**fields))
    except TypeError as exc:
        raise ConfigError(f"{source}: [control.config]: {exc} (fields of uamtool.control.ControllerConfig)") from exc


def replay(log: str | Path, out: str | Path, *, topic_map: str | Path | None = None, time_source: str | None = None,
           association: str | dict[str, str] | None = None, t_offset: float | None = None, t_max_diff: float | None = None,
           start: float | None = None, end: float | None = None, rerun: bool = False,
           progress: Progress | None = None) -> ReplayResult:
    """Replay ``log`` into the run directory ``out``; see the module docstring."""
    from uamtool.model import UamModel
    from uamtool.pipeline import Pipeline
    from uamtool.record.run_writer import RunWriter
    from uamtool.replay.sources import open_log
    from uamtool.replay.topicmap import load_topic_map
    from uamtool.vision import ObjectModel, ObjectPoseEstimator, PinholeCamera

    log = Path(log)
    if not log.exists():
        raise LogError(f"{log}: log not found (an .mcap, .bag or .db3 file, a ROS 2 bag folder or a run folder)")
    if Path(out).exists() and not Path(out).is_dir():
        raise InputError(f"{out}: exists and is not a folder; choose another --out")
    tm_path = Path(topic_map) if topic_map is not None else find_topic_map(log)
    tm = load_topic_map(tm_path) if tm_path is not None else None
    control = dict(tm.control) if tm is not None else {}
    vehicle = control.get("vehicle", "section6-quadrotor")
    model = UamModel.from_file(vehicle)
    obj_name = control.get("object", "target")
    objects = dict(model.description.objects)
    if tm is not None and tm.objects:  # marker layouts given in the topic map take precedence
        from uamtool.model.description import parse_objects

        objects.update(parse_objects(tm.objects, str(tm_path)))
    if obj_name not in objects:
        raise ConfigError(f"{tm_path or log}: [control] object {obj_name!r} is not an object of vehicle "
                          f"{model.description.name!r} nor of the topic map's [objects] ({', '.join(objects)})")
    obj = ObjectModel.from_description(objects[obj_name])
    controller = _controller(model, control, str(tm_path))
    options: dict[str, Any] = {}  # defaults from the topic map's [time]
    for key, value in (("time_source", time_source), ("association", association), ("t_offset", t_offset),
                       ("t_max_diff", t_max_diff), ("start", start), ("end", end)):
        if value is not None:
            options[key] = value
    stack = str(control.get("stack", controller.config.stack_label))
    inputs = [log] + ([tm_path] if tm_path is not None else [])
    config = {"log": str(log), "topic_map": str(tm_path) if tm_path else None, "control": control,
              "options": options}
    t0 = time.perf_counter()
    frames = with_pose = 0
    with RunWriter(out, kind="replay", config=config, inputs=inputs, dof=model.dof) as run, \
            open_log(log, tm, **options) as src:
        pipeline: Pipeline | None = None
        camera_key: bytes | None = None
        scene = None
        if rerun:
            from uamtool.viz import SceneLogger

            scene = SceneLogger(Path(out) / "scene.rrd", model, stack=stack)
        frames_iter = src.frames()
        while True:
            d0 = time.perf_counter()
            frame = next(frames_iter, None)
            t_decode = time.perf_counter() - d0  # read + decode + associate
            if frame is None:
                break
            key = np.asarray(frame.camera.K).tobytes() + np.asarray(frame.camera.D).tobytes()
            if pipeline is None or key != camera_key:  # intrinsics from the log's CameraInfo
                cam = PinholeCamera(K=np.asarray(frame.camera.K), distortion=np.asarray(frame.camera.D),
                                    width=int(frame.camera.width), height=int(frame.camera.height))
                pipeline = Pipeline(model, ObjectPoseEstimator(cam, obj), controller, T_body_cam=frame.T_body_cam)
                camera_key = key
            w0 = time.perf_counter()
            if frame.T_world_body is None or frame.q is None or frame.omega_body is None:
                result = pipeline.observe(frame.t, frame.image, model.dof)  # a camera-only log
            else:
                result = pipeline.step(frame.inputs())
            row = result.row(stack)
            row["t_rel"] = frame.t_rel
            row["header_time"] = frame.stamp_ns * 1e-9
            row["log_time"] = frame.log_ns * 1e-9
            if result.output is not None:
                _recorded(row, frame.recorded_command, result.command)
            run.add_row(row)
            run.add_timing({"t": frame.t, "decode": t_decode, **result.durations,
                            "write": time.perf_counter() - w0 - sum(result.durations.values()),
                            "latency": (frame.log_ns - frame.stamp_ns) * 1e-9})
            if result.T_world_obj is not None:
                run.add_estimate(frame.t, result.T_world_obj)
                with_pose += 1
            elif result.vision_ok:  # camera-only log: the estimate is T_cam_obj
                run.add_estimate(frame.t, result.pose.T_cam_obj)
                with_pose += 1
            gt = frame.groundtruth.get(obj_name)
            if gt is not None:
                run.add_groundtruth(frame.t, gt)
            if scene is not None:
                scene.log_result(result, image=frame.image, T_world_obj_gt=gt, log_time=frame.log_ns * 1e-9)
            frames += 1
            if progress is not None:
                progress(frames, None)
        if frames == 0:
            raise LogError(f"{log}: no camera frame could be replayed ({src.summary.text()})")
        if scene is not None:
            scene.close()
        run.close(extra={"summary": src.summary.as_dict(), "frames_with_pose": with_pose})
        summary = src.summary
    return ReplayResult(Path(out), summary, frames, with_pose, time.perf_counter() - t0)


def _recorded(row: dict[str, Any], recorded: Array | None, computed: Array) -> None:
    """Recorded command columns ``rec_*`` and the difference ``cmd_diff_norm`` when the log has one."""
    if recorded is None:
        row["cmd_diff_norm"] = np.nan
        return
    names = ["vx", "vy", "vz", "wz"] + [f"dq{i + 1}" for i in range(len(computed) - 4)]
    rec = np.asarray(recorded, dtype=float)
    for name, value in zip(names, rec):
        row[f"rec_{name}"] = float(value)
    n = min(len(rec), len(computed))
    row["cmd_diff_norm"] = float(np.linalg.norm(rec[:n] - np.asarray(computed)[:n]))
