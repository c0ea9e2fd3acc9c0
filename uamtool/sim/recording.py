"""The simulator's side of the frame sink: a :class:`Simulation`'s streams into :class:`uamtool.io.rundir.RunSink`.

The run folder and ``recording.mcap`` are written by the sink both drivers use; this adapter
adds what only the simulator knows: each sensor's latency (so that the log time of a message is
when it reached the pipeline), the rendering time, the camera's stamp offset (``[faults]
camera_time_offset``), and the true state and true error columns of each row.
"""

from __future__ import annotations

from typing import Any

from uamtool.io.logs.messages import CameraInfo
from uamtool.io.logs.recorder import McapRecorder
from uamtool.io.rundir.sink import RunSink, SceneLog
from uamtool.io.rundir.writer import RunWriter
from uamtool.sim.simulation import FrameRecord, Simulation

__all__ = ["SimulationSink"]


class SimulationSink:
    """A :class:`~uamtool.sim.simulation.SimSink` writing to a run folder (and its MCAP recorder).

    Attributes:
        sink: the :class:`RunSink` (frame counts, the smallest joint-limit distance).
        saturated_frames: frames at which a rotor's thrust was saturated.
    """

    def __init__(self, sim: Simulation, run: RunWriter, recorder: McapRecorder | None,
                 scene: SceneLog | None = None) -> None:
        self.sim = sim
        cam = sim.model.description.camera
        self.sink = RunSink(run, sim.stack, recorder=recorder,
                            camera=CameraInfo(cam.K, cam.distortion, cam.width, cam.height),
                            T_body_cam=sim.model.T_body_cam, object_name=sim.scenario.object, scene=scene,
                            camera_stamp_offset=sim.faults.camera_time_offset,
                            carried_name=sim.scenario.carried)
        s = sim.scenario.sensors
        self.latency = {"imu": s.imu.latency, "mocap": s.mocap.latency, "groundtruth_base": 0.0,
                        "joints": s.joints.latency}
        self.saturated_frames = 0

    def sensor(self, kind: str, t: float, value: Any) -> None:
        self.sink.sensor(kind, t, value, latency=self.latency[kind])

    def frame(self, rec: FrameRecord) -> None:
        r = rec.result
        x, y, z = rec.truth.position
        row = {"thrust_saturated": rec.thrust_saturated, "occluded": rec.occluded, "true_base_x": x,
               "true_base_y": y, "true_base_z": z, "gripper_closed": self.sim.plant.gripper_closed,
               "true_e_p_norm": rec.true_errors.e_p_norm, "true_e_o_deg": rec.true_errors.e_o_deg}
        self.sink.frame(r, image=rec.image, groundtruth=rec.T_world_obj_true, row=row,
                        carried_groundtruth=rec.T_world_carried_true,
                        timing={"render": max(0.0, rec.wall_s - sum(r.durations.values()))})
        self.saturated_frames += int(rec.thrust_saturated)
