"""``uamtool replay`` as a library call: a log through the same Pipeline as the simulator.

Every camera frame of the log goes through detection → multi-marker PnP → task stack →
command, by the same :class:`uamtool.pipeline.Pipeline` the simulator uses, and the run
directory of docs/design.md is written: ``timeseries.parquet`` (task errors, active stack, the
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

import contextlib
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from uamtool.control import ControllerConfig
from uamtool.errors import ConfigError, LogError
from uamtool.geometry import Array
from uamtool.io.inputs import MAX_PIXELS
from uamtool.io.logs import LogFrame, ReplaySummary, TopicMap, load_topic_map, open_log, open_reader
from uamtool.io.logs import messages as M
from uamtool.io.rundir import OutputFolder, RunSink, RunWriter, output_folder
from uamtool.io.stop import check_stop, frame_loop
from uamtool.model import UamModel
from uamtool.model.description import ObjectDescription, parse_objects
from uamtool.pipeline import CarriedObject, Pipeline, build_pipeline
from uamtool.replay.parallel import CameraTrack, FramePool, LogSpec, auto_workers
from uamtool.vision import ObjectModel, PinholeCamera
from uamtool.viz import SceneLogger

__all__ = ["ReplayResult", "default_out", "find_topic_map", "observed_object", "replay"]

Progress = Callable[[int, int | None], None]  # frames done, frames expected (or None)


class ReplayResult:
    """What a replay produced: the run folder, the source's summary and frame counts."""

    def __init__(self, run_dir: Path, summary: ReplaySummary, frames: int, with_pose: int, wall_s: float,
                 incomplete: str | None = None, frames_in_workers: int = 0) -> None:
        self.run_dir, self.summary, self.frames, self.with_pose = run_dir, summary, frames, with_pose
        self.wall_s = wall_s
        #: Frames measured by worker processes (``workers`` > 1; the main process measures the others).
        self.frames_in_workers = frames_in_workers
        #: Where a damaged log stopped being readable (one sentence), None when it was read whole.
        self.incomplete = incomplete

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


def _controller_config(control: Mapping[str, Any], source: str) -> ControllerConfig:
    """The ``[control.config]`` table as a :class:`ControllerConfig` (lists become tuples)."""
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in dict(control.get("config", {})).items()}
    fields.setdefault("object_name", control.get("object", "target"))
    try:
        return ControllerConfig(**fields)
    except TypeError as exc:
        raise ConfigError(f"{source}: [control.config]: {exc} (fields of uamtool.control.ControllerConfig)") from exc


def _objects(model: UamModel, tm: TopicMap | None, source: str, names: dict[str, str | None]
             ) -> dict[str, ObjectDescription]:
    """The objects ``[control]`` names (``object``, ``carried``): the topic map's ``[objects]`` first, then the
    vehicle's; a name that is neither is a :class:`ConfigError`."""
    objects = dict(model.description.objects)
    if tm is not None and tm.objects:
        objects.update(parse_objects(tm.objects, source))
    for key, name in names.items():
        if name is not None and name not in objects:
            raise ConfigError(f"{source}: [control] {key} {name!r} is not an object of vehicle "
                              f"{model.description.name!r} nor of the topic map's [objects] ({', '.join(objects)})")
    return objects


def observed_object(model: UamModel, tm: TopicMap | None, name: str, source: str) -> ObjectModel:
    """The marker layout of the object ``[control] object`` names (the topic map's ``[objects]`` first)."""
    return ObjectModel.from_description(_objects(model, tm, source, {"object": name})[name])


def default_out(log: str | Path, now: str | None = None) -> Path:
    """The default run folder of a replay: ``runs/replay-<name>-<time>``.

    ``<name>`` is the log's stem, or its folder's name for a ``recording.mcap``/``recording.bag``
    (``datasets/grasp-stack4`` → ``runs/replay-grasp-stack4-<time>``).
    """
    p = Path(log)
    if p.is_dir():
        name = p.resolve().name
    else:
        name = p.resolve().parent.name if p.stem == "recording" else p.stem
    return Path("runs") / f"replay-{name}-{now or time.strftime('%Y%m%d-%H%M%S')}"


def _check_images(log: Path) -> None:
    """Refuse, in one line, a log that holds no camera image at all (e.g. an ideal-vision simulate run)."""
    reader = open_reader(log)
    try:
        images = [t for t, info in reader.topics.items() if info.msgtype in M.IMAGE_TYPES and info.msgcount > 0]
    finally:
        reader.close()
    if not images:
        raise LogError(f"{log}: holds no camera images (no sensor_msgs/Image or CompressedImage message), so there "
                       "is nothing to replay; an ideal-vision run records none: record with "
                       "`uamtool simulate --vision rendered`")


def replay(log: str | Path, out: str | Path | OutputFolder, *, topic_map: str | Path | None = None,
           time_source: str | None = None, association: str | dict[str, str] | None = None,
           t_offset: float | None = None, t_max_diff: float | None = None, start: float | None = None,
           end: float | None = None, rerun: bool = False, progress: Progress | None = None,
           overwrite: bool = False, max_pixels: int | None = None, workers: int | None = 1,
           wait_for_workers: bool = False, chunk_frames: float | None = None) -> ReplayResult:
    """Replay ``log`` into the run directory ``out``; see the module docstring.

    ``out`` is written as a transaction (:func:`uamtool.io.rundir.output_folder`): refused when it
    holds a run unless ``overwrite``; on an exception or a signal the replay stops at the next frame,
    keeps every frame up to there and says why in the manifest. A damaged log (truncated, a corrupt
    chunk) is replayed up to the damage: the manifest then says ``"status": "incomplete"`` with
    where it stopped, and :attr:`ReplayResult.incomplete` holds that sentence. Images larger than
    ``max_pixels`` (default :data:`uamtool.io.inputs.MAX_PIXELS`) are refused.

    ``workers`` > 1 reads, decodes and measures the log in that many processes, a range of it each
    (:mod:`uamtool.replay.parallel`); the tables are the same as with one, except the timing columns.
    ``workers=None`` chooses (:func:`uamtool.replay.parallel.auto_workers`: the usable cores, one
    per 500 camera frames of the log at most). A log that needs salvage (no index: read front to
    back) is replayed in one process.
    The main process reads and measures the first range itself while the workers start, unless
    ``wait_for_workers`` (then every frame is measured in a worker: for tests and benchmarks).
    ``chunk_frames``: camera frames per range (default
    :data:`uamtool.replay.parallel.FRAMES_PER_CHUNK`; for tests).
    """
    log = Path(log)
    if not log.exists():
        raise LogError(f"{log}: log not found (an .mcap, .bag or .db3 file, a ROS 2 bag folder or a run folder)")
    _check_images(log)
    tm_path = Path(topic_map) if topic_map is not None else find_topic_map(log)
    tm = load_topic_map(tm_path) if tm_path is not None else None
    control = dict(tm.control) if tm is not None else {}
    model = UamModel.from_file(control.get("vehicle", "section6-quadrotor"))
    obj_name = control.get("object", "target")
    carried_name = control.get("carried")
    objects = _objects(model, tm, str(tm_path or log), {"object": obj_name, "carried": carried_name})
    obj = ObjectModel.from_description(objects[obj_name])
    carried = CarriedObject.from_description(objects, carried_name) if carried_name else None
    config = _controller_config(control, str(tm_path))
    options: dict[str, Any] = {}  # defaults from the topic map's [time]
    for key, value in (("time_source", time_source), ("association", association), ("t_offset", t_offset),
                       ("t_max_diff", t_max_diff), ("start", start), ("end", end)):
        if value is not None:
            options[key] = value
    stack = str(control.get("stack", config.stack_label))
    inputs = [log] + ([tm_path] if tm_path is not None else [])
    manifest_config = {"log": str(log), "topic_map": str(tm_path) if tm_path else None, "control": control,
                       "options": options}
    limit = MAX_PIXELS if max_pixels is None else int(max_pixels)
    if workers is not None and workers < 1:
        raise ConfigError(f"workers must be at least 1, got {workers}")
    run_args = (log, tm, options, model, obj, obj_name, carried, carried_name, config, stack, inputs, manifest_config,
                rerun, progress, limit, workers, wait_for_workers, chunk_frames)
    if isinstance(out, OutputFolder):
        return _replay_into(out, *run_args)
    with output_folder(out, kind="replay", overwrite=overwrite) as work:
        return _replay_into(work, *run_args)


def _replay_into(work: OutputFolder, log: Path, tm: TopicMap | None, options: dict[str, Any], model: UamModel,
                 obj: ObjectModel, obj_name: str, carried: CarriedObject | None, carried_name: str | None,
                 config: ControllerConfig, stack: str, inputs: list[Path],
                 manifest_config: dict[str, Any], rerun: bool, progress: Progress | None,
                 max_pixels: int, workers: int | None, wait_for_workers: bool,
                 chunk_frames: float | None) -> ReplayResult:
    t0 = time.perf_counter()
    with RunWriter(work.path, kind="replay", config=manifest_config, inputs=inputs, dof=model.dof,
                   name=work.name) as run, open_log(log, tm, max_pixels=max_pixels, **options) as src, \
            contextlib.ExitStack() as stack_ctx, frame_loop():
        scene = SceneLogger(work.path / "scene.rrd", model, stack=stack) if rerun else None
        sink = RunSink(run, stack, object_name=obj_name, scene=scene, carried_name=carried_name)
        pipeline: Pipeline | None = None
        pool: FramePool | None = None
        if workers is None:
            workers = auto_workers(src.topics[src.topic_map.camera.image][1])
        if workers > 1 and src.reader.damage is None:
            spec = LogSpec(log, src.topic_map, {**options, "max_pixels": max_pixels})
            pool = stack_ctx.enter_context(FramePool(
                obj, workers, spec=spec, keep_images=rerun, measure_while_starting=not wait_for_workers,
                estimator_kwargs={"carried": None if carried is None else carried.model}, chunk_frames=chunk_frames))
            stream = pool.measured(src)
        else:
            stream = _in_process(src.frames())
        for frame, new_camera, measured, t_decode in stream:
            if new_camera is not None:  # intrinsics from the log's CameraInfo; new ones: the same controller goes on
                pipeline = (build_pipeline(model, obj, config, new_camera, T_body_cam=frame.T_body_cam, carried=carried)
                            if pipeline is None else pipeline.with_camera(new_camera, T_body_cam=frame.T_body_cam))
            assert pipeline is not None
            m = None if measured is None else measured.measurement
            if frame.T_world_body is None or frame.q is None or frame.omega_body is None:
                result = pipeline.observe(frame.t, frame.image, model.dof, measurement=m)  # a camera-only log
            else:
                result = pipeline.step(frame.inputs(), measurement=m)
            image = frame.image
            if measured is not None:  # the worker's stage times, and its decoded image
                t_decode += measured.decode_s
                result.durations["pose"] = max(0.0, measured.measure_s - result.durations["detect"])
                image = measured.image
            row = {"t_rel": frame.t_rel, "header_time": frame.stamp_ns * 1e-9, "log_time": frame.log_ns * 1e-9}
            if result.output is not None:
                _recorded(row, frame.recorded_command, result.command)
            sink.frame(result, image=image, groundtruth=frame.groundtruth.get(obj_name), row=row,
                       timing={"decode": t_decode, "latency": (frame.log_ns - frame.stamp_ns) * 1e-9},
                       log_time=frame.log_ns * 1e-9)
            if progress is not None:
                progress(sink.frames, None)
            check_stop(f"at log time {frame.log_ns * 1e-9:.3f} s")
        damage = src.damage
        if sink.frames == 0:
            why = damage.what() if damage is not None else src.summary.text()
            raise LogError(f"{log}: no camera frame could be replayed ({why})")
        if scene is not None:
            scene.close()
        incomplete = None if damage is None else damage.text()
        run.close(extra={"summary": src.summary.as_dict(), "frames_with_pose": sink.frames_with_pose},
                  status="incomplete" if incomplete else "complete", reason=incomplete)
        summary = src.summary
    return ReplayResult(work.target, summary, sink.frames, sink.frames_with_pose, time.perf_counter() - t0,
                        incomplete=incomplete, frames_in_workers=0 if pool is None else pool.frames_measured)


def _in_process(frames: Iterator[LogFrame]) -> Iterator[tuple[LogFrame, PinholeCamera | None, None, float]]:
    """``(frame, new camera model or None, None, read + decode time in s)``: one process, the pipeline measures."""
    track = CameraTrack()
    while True:
        d0 = time.perf_counter()
        frame = next(frames, None)
        t_decode = time.perf_counter() - d0  # read + decode + associate
        if frame is None:
            return
        yield frame, track.update(frame), None, t_decode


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
