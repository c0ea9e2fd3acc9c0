"""McapRecorder: files that rosbags' AnyReader and the mcap library both read back, value for value."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from synth import T0_NS, K, T_world_body, Written, joints, omega_body, write_synthetic

from uamtool.geometry import quat_to_matrix
from uamtool.io.logs import McapRecorder, topics


def test_anyreader_reads_every_message_with_the_written_counts_and_stamps(recording: tuple[Path, Written]) -> None:
    path, w = recording
    with AnyReader([path]) as r:
        counts = Counter(c.topic for c, _, _ in r.messages())
        assert {c.topic: c.msgtype for c in r.connections}[topics.IMAGE] == "sensor_msgs/msg/Image"
        for topic, times in w.times.items():
            assert counts[topic] == len(times), topic
        got = []
        conns = [c for c in r.connections if c.topic == topics.IMU]
        for c, t, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            got.append((t, m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                        [m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]))
    assert [(a, b) for a, b, _ in got] == w.times[topics.IMU]
    for _, stamp, om in got:
        np.testing.assert_array_equal(om, omega_body(stamp / 1e9))


def test_anyreader_decodes_images_poses_joints_commands_and_json_exactly(recording: tuple[Path, Written]) -> None:
    path, w = recording
    seen: Counter[str] = Counter()
    with AnyReader([path]) as r:
        for c, _, raw in r.messages():
            m = r.deserialize(raw, c.msgtype)
            if c.topic == topics.IMAGE:
                img = m.data.reshape(m.height, m.width)
                np.testing.assert_array_equal(img, w.frames[seen[c.topic]])
                assert m.encoding == "mono8" and m.step == 160 and m.header.frame_id == topics.FRAME_CAMERA
            elif c.topic == topics.CAMERA_INFO:
                np.testing.assert_array_equal(m.k.reshape(3, 3), K)
                assert (m.width, m.height, m.distortion_model) == (160, 120, "plumb_bob")
            elif c.topic == topics.MOCAP_BASE:
                t = (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) / 1e9
                T = T_world_body(t)
                np.testing.assert_allclose([m.pose.position.x, m.pose.position.y, m.pose.position.z], T[:3, 3],
                                           rtol=0, atol=0)
                q = m.pose.orientation
                np.testing.assert_allclose(quat_to_matrix([q.w, q.x, q.y, q.z]), T[:3, :3], atol=1e-15)
            elif c.topic == topics.JOINT_STATES:
                t = (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) / 1e9
                np.testing.assert_array_equal(m.position, joints(t))
                assert list(m.name) == [f"joint{i}" for i in range(1, 7)]
            elif c.topic == topics.CMD:
                k = seen[c.topic]
                assert m.layout.dim[0].label == "vx,vy,vz,wz,dq1,dq2,dq3,dq4,dq5,dq6"
                np.testing.assert_array_equal(m.data[:4], [0.01 * k, -0.01 * k, 0.001 * k, 0.1])
            elif c.topic == topics.CONTROL_STATE:
                assert json.loads(m.data)["k"] == seen[c.topic]
            seen[c.topic] += 1
    assert seen[topics.IMAGE] == 50 and seen[topics.CMD] == 50


def test_mcap_library_reads_the_same_messages_and_values(recording: tuple[Path, Written]) -> None:
    path, w = recording
    counts: Counter[str] = Counter()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        stats = reader.get_summary().statistics
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            if channel.topic == topics.IMAGE:
                img = np.frombuffer(decoded.data, np.uint8).reshape(decoded.height, decoded.width)
                np.testing.assert_array_equal(img, w.frames[counts[channel.topic]])
                assert message.log_time == w.times[topics.IMAGE][counts[channel.topic]][0]
            if channel.topic == topics.IMU:
                stamp = decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
                np.testing.assert_array_equal([decoded.angular_velocity.x, decoded.angular_velocity.y,
                                               decoded.angular_velocity.z], omega_body(stamp / 1e9))
            counts[channel.topic] += 1
    assert sum(stats.channel_message_counts.values()) == sum(counts.values())
    for topic, times in w.times.items():
        assert counts[topic] == len(times)


def test_recording_exists_only_after_close_and_an_exception_leaves_no_file(tmp_path: Path) -> None:
    target = tmp_path / "recording.mcap"
    rec = McapRecorder(target)
    rec.imu(T0_NS, [0.0, 0.0, 0.0])
    assert not target.exists()
    rec.close()
    assert target.is_file()
    other = tmp_path / "b.mcap"
    with pytest.raises(RuntimeError), McapRecorder(other) as rec2:
        rec2.imu(T0_NS, [0.0, 0.0, 0.0])
        raise RuntimeError("simulated crash")
    assert not other.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["recording.mcap"]


def test_times_must_be_integer_nanoseconds(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / "r.mcap") as rec:
        with pytest.raises(TypeError, match="nanoseconds"):
            rec.imu(1.5, [0.0, 0.0, 0.0])
        rec.imu(np.int64(5), [0.0, 0.0, 0.0])


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_other_chunk_compressions_read_back(tmp_path: Path, compression: str) -> None:
    p = tmp_path / "r.mcap"
    w = write_synthetic(p, 0.4, width=32, height=24, compression=compression)
    with AnyReader([p]) as r:
        assert sum(1 for _ in r.messages()) == sum(len(v) for v in w.times.values()) + _extra(w)


def _extra(w: Written) -> int:
    # camera_info, groundtruth (2 per mocap), cmd_vel (1 per frame), control state (1 per frame), tf_static (1)
    n_cam = len(w.times[topics.IMAGE])
    return n_cam + 2 * len(w.times[topics.MOCAP_BASE]) + 2 * n_cam + 1


def _joint_state_names(path: Path) -> list[list[str]]:
    with AnyReader([path]) as r:
        conns = [c for c in r.connections if c.topic == topics.JOINT_STATES]
        return [list(r.deserialize(raw, c.msgtype).name) for c, _, raw in r.messages(connections=conns)]


def test_joint_states_carry_the_models_joint_names(tmp_path: Path) -> None:
    """A recorder given the model's joint names writes them in every JointState (the URDF's names of an arm
    built from one); explicit names win; without either the names are joint1..N."""
    from uamtool.model import UamModel

    model_names = list(UamModel.default().joint_names)
    urdf_like = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2"]
    with McapRecorder(tmp_path / "a.mcap", joint_names=urdf_like) as rec:
        rec.joint_state(T0_NS, np.arange(5.0), np.zeros(5))
        rec.joint_state(T0_NS + 1, np.arange(5.0), names=list(reversed(urdf_like)))
    assert _joint_state_names(tmp_path / "a.mcap") == [urdf_like, list(reversed(urdf_like))]
    with McapRecorder(tmp_path / "b.mcap", joint_names=UamModel.default().joint_names) as rec:
        rec.joint_state(T0_NS, np.zeros(6))
    with McapRecorder(tmp_path / "c.mcap") as rec:
        rec.joint_state(T0_NS, np.zeros(3))
    assert _joint_state_names(tmp_path / "b.mcap") == [model_names]
    assert _joint_state_names(tmp_path / "c.mcap") == [["joint1", "joint2", "joint3"]]


def test_joint_names_that_do_not_fit_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unique"):
        McapRecorder(tmp_path / "d.mcap", joint_names=["a", "a"])
    with McapRecorder(tmp_path / "e.mcap", joint_names=["a", "b"]) as rec, pytest.raises(ValueError, match="2 joint names for 3"):
        rec.joint_state(T0_NS, np.zeros(3))
