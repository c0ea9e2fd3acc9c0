"""The frame sink both drivers write through: rows, timing, poses and the recording of one frame."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rosbags.highlevel import AnyReader

from uamtool.geometry import make_transform, rpy_to_matrix
from uamtool.io.logs import CameraInfo, McapRecorder, topics
from uamtool.io.rundir import RunSink, RunWriter
from uamtool.io.trajectory import read_tum
from uamtool.model import UamState
from uamtool.pipeline import StepResult

T_OBJ = make_transform(rpy_to_matrix([0.1, -0.2, 0.3]), [1.0, 2.0, 0.5])
CAMERA = CameraInfo(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), np.zeros(5), 640, 480)


def _result(t: float, T_world_obj: np.ndarray | None) -> StepResult:
    """A vision-only step (no control output) of a two-joint vehicle."""
    state = UamState(np.array([0.1, 0.2, 1.0]), np.zeros(3), np.array([0.3, -0.4]))
    return StepResult(t, state, np.zeros(2), None, None, T_world_obj, None,
                      {"detect": 1e-3, "pose": 2e-3, "control": 0.0})


def test_rows_timing_and_poses_of_each_frame(tmp_path: Path) -> None:
    with RunWriter(tmp_path / "run", kind="test", dof=2) as run:
        sink = RunSink(run, "4")
        sink.frame(_result(0.04, T_OBJ), groundtruth=T_OBJ, row={"extra": 1.5}, timing={"decode": 5e-3})
        sink.frame(_result(0.08, None))
    assert (sink.frames, sink.frames_with_pose, sink.frames_without_pose) == (2, 1, 1)
    ts = pd.read_parquet(tmp_path / "run" / "timeseries.parquet")
    assert ts["t"].tolist() == [0.04, 0.08] and ts["stack"].tolist() == ["4", "4"]
    assert ts["extra"].iloc[0] == 1.5 and np.isnan(ts["extra"].iloc[1])
    assert ts["vision_ok"].tolist() == [True, False]
    assert ts["q2"].tolist() == [-0.4, -0.4]
    timing = pd.read_parquet(tmp_path / "run" / "timing.parquet")
    assert {"t", "decode", "detect", "pose", "control", "write"} <= set(timing.columns)
    assert timing["detect"].tolist() == [1e-3, 1e-3] and (timing["write"] >= 0).all()
    est = read_tum(tmp_path / "run" / "poses" / "estimate.tum")
    gt = read_tum(tmp_path / "run" / "poses" / "groundtruth.tum")
    assert est.stamps.tolist() == gt.stamps.tolist() == [0.04]
    np.testing.assert_allclose(est.matrices[0], T_OBJ, atol=1e-8)  # 9 decimals in the file


def test_the_recording_gets_the_frames_messages_and_the_sensors_with_their_latency(tmp_path: Path) -> None:
    with RunWriter(tmp_path / "run", kind="test", dof=2) as run:
        rec = run.recorder()
        sink = RunSink(run, "4", recorder=rec, camera=CAMERA, T_body_cam=np.eye(4), object_name="box")
        sink.sensor("mocap", 0.03, np.eye(4), latency=0.005)
        sink.sensor("joints", 0.03, (np.zeros(2), np.zeros(2)), latency=0.002)
        sink.frame(_result(0.04, T_OBJ), image=np.zeros((480, 640), np.uint8), groundtruth=T_OBJ)
    counts: Counter[str] = Counter()
    with AnyReader([tmp_path / "run" / "recording.mcap"]) as r:
        for conn, log_ns, raw in r.messages():
            counts[conn.topic] += 1
            msg = r.deserialize(raw, conn.msgtype)
            if conn.topic == topics.MOCAP_BASE:
                assert (log_ns, msg.header.stamp.nanosec) == (35_000_000, 30_000_000)
            elif conn.topic == topics.CONTROL_STATE:
                state = json.loads(msg.data)
                assert state["stack"] == "4" and len(state["T_world_obj"]) == 16
    assert counts == {topics.TF_STATIC: 1, topics.MOCAP_BASE: 1, topics.JOINT_STATES: 1, topics.IMAGE: 1,
                      topics.CAMERA_INFO: 1, topics.groundtruth_object("box"): 1, topics.CONTROL_STATE: 1}


def test_a_recording_needs_the_camera_model(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / "r.mcap") as rec, RunWriter(tmp_path / "run", kind="test") as run:
        with pytest.raises(ValueError, match="camera model"):
            RunSink(run, "1", recorder=rec)
        with pytest.raises(ValueError, match="unknown sensor kind"):
            RunSink(run, "1", recorder=rec, camera=CAMERA).sensor("sonar", 0.0, 1.0)
