"""The simulator's sink: every stream into ``recording.mcap`` and the run directory's tables.

Streams are standard ROS 2 messages (``uamtool.record.topics``) stamped so that a replay of the
file rebuilds the pipeline's inputs exactly: the log time of each sensor message is the time it
reached the pipeline (sample time + latency), the header stamp the time it was sampled.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uamtool.record import topics as T
from uamtool.record.mcap_recorder import McapRecorder, seconds_to_ns
from uamtool.record.run_writer import RunWriter
from uamtool.sim.simulation import FrameRecord, Simulation

__all__ = ["RunSink"]


class RunSink:
    """Writes a :class:`Simulation`'s streams to a :class:`RunWriter` (and its MCAP recorder)."""

    def __init__(self, sim: Simulation, run: RunWriter, recorder: McapRecorder | None, scene: Any = None) -> None:
        self.sim, self.run, self.rec, self.scene = sim, run, recorder, scene
        s = sim.scenario.sensors
        self.latency = {"imu": s.imu.latency, "mocap": s.mocap.latency, "groundtruth_base": 0.0, "joints": s.joints.latency}
        cam = sim.model.description.camera
        self.K, self.D, self.size = cam.K, cam.distortion, (cam.width, cam.height)
        self.object = sim.scenario.object
        self.min_jl = np.inf
        self.saturated_frames = 0
        self.lost_frames = 0
        if recorder is not None:
            recorder.transform(0, sim.model.T_body_cam, T.FRAME_BODY, T.FRAME_CAMERA, static=True)

    def sensor(self, kind: str, t: float, value: Any) -> None:
        if self.rec is None:
            return
        stamp = seconds_to_ns(t)
        t_ns = seconds_to_ns(t + self.latency[kind])
        if kind == "imu":
            gyro, accel = value
            self.rec.imu(t_ns, gyro, accel, stamp_ns=stamp)
        elif kind == "mocap":
            self.rec.pose(t_ns, value, topic=T.MOCAP_BASE, stamp_ns=stamp)
        elif kind == "groundtruth_base":
            self.rec.pose(t_ns, value, topic=T.GROUNDTRUTH_BASE, stamp_ns=stamp)
        elif kind == "joints":
            q, q_dot = value
            self.rec.joint_state(t_ns, q, q_dot, stamp_ns=stamp)

    def frame(self, rec: FrameRecord) -> None:
        r = rec.result
        t_ns = seconds_to_ns(r.t)
        row = r.row(self.sim.stack)
        row["thrust_saturated"] = rec.thrust_saturated
        row["occluded"] = rec.occluded
        row["true_base_x"], row["true_base_y"], row["true_base_z"] = rec.truth.position
        row["gripper_closed"] = self.sim.plant.gripper_closed
        self.run.add_row(row)
        self.run.add_timing({"t": r.t, **{f"{k}": v for k, v in r.durations.items()},
                             "render": max(0.0, rec.wall_s - sum(r.durations.values()))})
        if r.T_world_obj is not None:
            self.run.add_estimate(r.t, r.T_world_obj)
        self.run.add_groundtruth(r.t, rec.T_world_obj_true)
        self.saturated_frames += int(rec.thrust_saturated)
        self.lost_frames += int(not r.vision_ok)
        self.min_jl = min(self.min_jl, float(row["joint_limit_distance"]))
        if self.rec is not None:
            if rec.image is not None:
                self.rec.image(t_ns, rec.image)
            self.rec.camera_info(t_ns, self.K, self.D, width=self.size[0], height=self.size[1])
            self.rec.pose(t_ns, rec.T_world_obj_true, topic=T.groundtruth_object(self.object))
            self.rec.command(t_ns, r.command)
            state = {k: v for k, v in row.items() if isinstance(v, (bool, int, float, str, np.floating, np.integer))}
            if r.T_world_obj is not None:
                state["T_world_obj"] = r.T_world_obj.reshape(-1)
            self.rec.json(t_ns, state)
        if self.scene is not None:
            self.scene.log_frame(rec)

