"""``recording.mcap`` of a simulate run: readable by rosbags' AnyReader and by the mcap library,
message counts per topic equal to the sensor rates times the duration (issue 5)."""

from __future__ import annotations

import json
from collections import Counter

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from uamtool.io.logs import topics as T
from uamtool.sim.run import simulate
from uamtool.sim.scenario import load_scenario

pytestmark = pytest.mark.slow  # a closed-loop rendered run with recording (about 2 s)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    sc = load_scenario("grasp").with_overrides({"duration": 2.0})
    [(run_dir, _)] = simulate(sc, ["2"], tmp_path_factory.mktemp("rec") / "run", vision="rendered", seed=0)
    return run_dir


EXPECTED = {  # topic: rate (Hz) over 2 s
    T.IMAGE: 25, T.CAMERA_INFO: 25, T.IMU: 250, T.MOCAP_BASE: 100, T.GROUNDTRUTH_BASE: 100,
    T.JOINT_STATES: 50, T.CMD_VEL: 25, T.CMD: 25, T.CONTROL_STATE: 25, T.groundtruth_object("target"): 25,
}


def test_recording_opens_with_anyreader_and_counts_match_rates(run_dir):
    with AnyReader([run_dir / "recording.mcap"]) as reader:
        counts = Counter(c.topic for c, _, _ in reader.messages())
        types = {c.topic: c.msgtype for c in reader.connections}
    for topic, rate in EXPECTED.items():
        assert abs(counts[topic] - 2.0 * rate) <= 1, (topic, counts[topic])
    assert types[T.IMAGE] == "sensor_msgs/msg/Image"
    assert types[T.IMU] == "sensor_msgs/msg/Imu"
    assert types[T.MOCAP_BASE] == "geometry_msgs/msg/PoseStamped"
    assert types[T.JOINT_STATES] == "sensor_msgs/msg/JointState"
    assert types[T.CMD_VEL] == "geometry_msgs/msg/TwistStamped"
    assert counts[T.TF_STATIC] == 1


def test_recording_opens_with_the_mcap_library_and_holds_the_per_step_state(run_dir):
    with open(run_dir / "recording.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 1000
        states = [json.loads(bytes(m.data[8:]).decode("utf-8", "replace").rstrip("\x00"))
                  for _, ch, m in reader.iter_messages(topics=[T.CONTROL_STATE])]
    assert abs(len(states) - 50) <= 1
    assert {"e_p_norm", "active_tasks", "stack", "phase"} <= set(states[0])
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["status"] == "complete" and "recording.mcap" in manifest["outputs"]
