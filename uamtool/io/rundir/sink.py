"""The frame sink both drivers feed: each frame's :class:`~uamtool.pipeline.StepResult` into a run folder.

:class:`RunSink` writes, per camera frame, the ``timeseries.parquet`` row (the result's columns plus
the driver's own), the ``timing.parquet`` row (the pipeline's stage durations, the driver's stages
and the sink's own ``write`` time), the object pose estimate and its ground truth (``poses/*.tum``)
and, with a recorder, the frame's messages of ``recording.mcap`` (image, CameraInfo, ground truth,
command, control state); with a scene logger (``uamtool.viz.SceneLogger``) the frame goes to Rerun
too. The simulator also sends its raw sensor samples (:meth:`RunSink.sensor`), stamped so that a
replay of the recording rebuilds the pipeline's inputs exactly: the log time of each message is
when it reached the pipeline (sample time + latency), the header stamp when it was sampled.

Example (what ``uamtool replay`` does)::

    with RunWriter(out, kind="replay", dof=model.dof) as run:
        sink = RunSink(run, stack="4")
        for frame in source.frames():
            result = pipeline.step(frame.inputs())
            sink.frame(result, image=frame.image, groundtruth=frame.groundtruth.get("target"),
                       row={"log_time": frame.log_ns * 1e-9})
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uamtool.geometry import Array
from uamtool.io.logs import topics as T
from uamtool.io.logs.messages import CameraInfo
from uamtool.io.logs.recorder import McapRecorder, seconds_to_ns
from uamtool.io.rundir.writer import RunWriter
from uamtool.pipeline import StepResult

__all__ = ["FrameSink", "RunSink", "SceneLog"]

#: Sensor kinds of :meth:`RunSink.sensor` and the topics they are recorded on.
SENSOR_TOPICS = {"imu": T.IMU, "mocap": T.MOCAP_BASE, "groundtruth_base": T.GROUNDTRUTH_BASE, "joints": T.JOINT_STATES}

_STATE_TYPES = (bool, int, float, str, np.floating, np.integer)


class SceneLog(Protocol):
    """What the sink needs of a scene logger (``uamtool.viz.SceneLogger``)."""

    def log_result(self, result: Any, *, image: ArrayLike | None = None, T_world_obj_gt: ArrayLike | None = None,
                   stack: str | None = None, log_time: float | None = None) -> None: ...


class FrameSink(Protocol):
    """Receives every camera frame a driver runs through the pipeline."""

    def frame(self, result: StepResult, *, image: NDArray[Any] | None = None, groundtruth: Array | None = None,
              row: Mapping[str, Any] | None = None, timing: Mapping[str, float] | None = None,
              log_time: float | None = None) -> None: ...


class RunSink:
    """The :class:`FrameSink` that writes a run folder (and optionally ``recording.mcap`` and a Rerun scene).

    Args:
        run: the run folder's writer.
        stack: the stack label written to every row.
        recorder: where the frame's messages go (None: no recording).
        camera: the camera model recorded as CameraInfo with each image (needed with a recorder).
        T_body_cam: the camera extrinsics, recorded once as a static transform.
        object_name: the observed object (its ground truth is ``/groundtruth/<name>/pose``).
        scene: a scene logger, or None.
        camera_stamp_offset: s, added to the ``header.stamp`` of the recorded Image and CameraInfo
            messages (not to their log time): a camera whose clock is off (the simulator's
            ``[faults] camera_time_offset``).
        carried_name: the object carried in the gripper whose markers the pipeline also sees: its
            estimate (``StepResult.T_world_carried``) and ground truth go to
            ``poses/estimate_<name>.tum`` and ``poses/groundtruth_<name>.tum``.

    Attributes:
        frames, frames_with_pose: frames written, and those with an object pose estimate.
        min_joint_limit_distance: the smallest ``joint_limit_distance`` of the rows.
    """

    def __init__(self, run: RunWriter, stack: str, *, recorder: McapRecorder | None = None,
                 camera: CameraInfo | None = None, T_body_cam: ArrayLike | None = None, object_name: str = "target",
                 scene: SceneLog | None = None, camera_stamp_offset: float = 0.0,
                 carried_name: str | None = None) -> None:
        if recorder is not None and camera is None:
            raise ValueError("a recording needs the camera model (camera=) for its CameraInfo messages")
        self.run, self.stack, self.recorder, self.camera, self.scene = run, stack, recorder, camera, scene
        self.object_name = object_name
        self.camera_stamp_offset = float(camera_stamp_offset)
        self.carried_name = carried_name
        self.frames = 0
        self.frames_with_pose = 0
        self.min_joint_limit_distance = np.inf
        if recorder is not None and T_body_cam is not None:
            recorder.transform(0, T_body_cam, T.FRAME_BODY, T.FRAME_CAMERA, static=True)

    @property
    def frames_without_pose(self) -> int:
        return self.frames - self.frames_with_pose

    def sensor(self, kind: str, t: float, value: Any, *, latency: float = 0.0) -> None:
        """A sensor sample taken at ``t`` (s) and received ``latency`` s later, into the recording.

        ``kind`` is ``"imu"`` (value ``(gyro, accel)``), ``"mocap"`` or ``"groundtruth_base"`` (a 4x4
        ``T_world_body``) or ``"joints"`` (``(q, q_dot)``); see :data:`SENSOR_TOPICS`.
        """
        rec = self.recorder
        if rec is None:
            return
        stamp = seconds_to_ns(t)
        t_ns = seconds_to_ns(t + latency)
        if kind == "imu":
            gyro, accel = value
            rec.imu(t_ns, gyro, accel, stamp_ns=stamp)
        elif kind in ("mocap", "groundtruth_base"):
            rec.pose(t_ns, value, topic=SENSOR_TOPICS[kind], stamp_ns=stamp)
        elif kind == "joints":
            q, q_dot = value
            rec.joint_state(t_ns, q, q_dot, stamp_ns=stamp)
        else:
            raise ValueError(f"unknown sensor kind {kind!r} (kinds: {', '.join(SENSOR_TOPICS)})")

    def frame(self, result: StepResult, *, image: NDArray[Any] | None = None, groundtruth: Array | None = None,
              row: Mapping[str, Any] | None = None, timing: Mapping[str, float] | None = None,
              log_time: float | None = None, carried_groundtruth: Array | None = None) -> None:
        """Write one frame.

        Args:
            result: the pipeline's result.
            image: the camera image (recorded and logged to the scene when given).
            groundtruth: the true object pose ``T_world_obj``, when known.
            carried_groundtruth: the carried object's true pose, when known (with ``carried_name``).
            row: the driver's extra ``timeseries.parquet`` columns (after the result's own).
            timing: the driver's extra ``timing.parquet`` stages in s (``decode``, ``render``...).
            log_time: the frame's log time (s), for the scene's ``log_time`` timeline.
        """
        w0 = time.perf_counter()
        values = result.row(self.stack)
        if row:
            values.update(row)
        self.run.add_row(values)
        estimate = result.T_world_obj
        if estimate is None and result.vision_ok and result.pose is not None:
            estimate = result.pose.T_cam_obj  # a camera-only log: the estimate is T_cam_obj
        if estimate is not None:
            self.run.add_estimate(result.t, estimate)
            self.frames_with_pose += 1
        if groundtruth is not None:
            self.run.add_groundtruth(result.t, groundtruth)
        if self.carried_name is not None:
            if result.T_world_carried is not None:
                self.run.add_estimate(result.t, result.T_world_carried, obj=self.carried_name)
            if carried_groundtruth is not None:
                self.run.add_groundtruth(result.t, carried_groundtruth, obj=self.carried_name)
        self.frames += 1
        jl = float(values["joint_limit_distance"])
        self.min_joint_limit_distance = min(self.min_joint_limit_distance, jl)
        if self.recorder is not None:
            self._record(result, values, image, groundtruth)
        if self.scene is not None:
            self.scene.log_result(result, image=image, T_world_obj_gt=groundtruth, log_time=log_time)
        self.run.add_timing({"t": result.t, **(timing or {}), **result.durations, "write": time.perf_counter() - w0})

    def _record(self, result: StepResult, values: Mapping[str, Any], image: NDArray[Any] | None,
                groundtruth: Array | None) -> None:
        rec, cam = self.recorder, self.camera
        assert rec is not None and cam is not None
        t_ns = seconds_to_ns(result.t)
        stamp = seconds_to_ns(result.t + self.camera_stamp_offset) if self.camera_stamp_offset else None
        if image is not None:
            rec.image(t_ns, image, stamp_ns=stamp)
        rec.camera_info(t_ns, cam.K, cam.D, width=cam.width, height=cam.height, stamp_ns=stamp)
        if groundtruth is not None:
            rec.pose(t_ns, groundtruth, topic=T.groundtruth_object(self.object_name))
        if result.output is not None:
            rec.command(t_ns, result.command)
        state = {k: v for k, v in values.items() if isinstance(v, _STATE_TYPES)}
        if result.T_world_obj is not None:
            state["T_world_obj"] = result.T_world_obj.reshape(-1)
        rec.json(t_ns, state)
