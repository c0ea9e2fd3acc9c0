"""``uamtool info``: topics, types, counts, spans and problems, checked against the third-party logs'
published contents (the provenance notes of the third-party data folder, UAMTOOL_EXTERNAL_DATA) and against synthetic logs."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from synth import T0_NS, Written
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.io.logs import McapRecorder, topic_map_from_dict, topics
from uamtool.io.logs.info import log_info


def _info(path: Path) -> tuple[int, dict]:
    res = CliRunner().invoke(app, ["info", str(path), "--json"])
    assert res.exit_code in (0, 3), res.output
    return res.exit_code, json.loads(res.output)


def _counts(doc: dict) -> dict[str, tuple[str, int]]:
    return {t["topic"]: (t["msgtype"], t["count"]) for t in doc["topics"]}


@pytest.mark.parametrize("rel", ["evo/tf_example.bag", "evo/tf_example"])
def test_evo_tf_example_ros1_and_ros2(external: Path, rel: str) -> None:
    code, doc = _info(external / rel)
    assert _counts(doc) == {"/tf": ("tf2_msgs/msg/TFMessage", 517), "/tf_static": ("tf2_msgs/msg/TFMessage", 1)}
    assert doc["duration"] == pytest.approx(51.7, abs=0.05)
    tf = next(t for t in doc["topics"] if t["topic"] == "/tf")
    assert tf["tf_pairs"] == {"odom->base_footprint": 517}
    assert tf["rate_mean"] == pytest.approx(10.0, abs=0.05)
    assert doc["storage"] == ("ROS 1 bag" if rel.endswith(".bag") else "ROS 2 bag folder (sqlite3)")
    assert code == 0 and doc["problems"] == []


def test_nav2_turtlebot_mcap(external: Path) -> None:
    code, doc = _info(external / "evo" / "nav2_turtlebot.mcap")
    assert _counts(doc) == {"/odom": ("nav_msgs/msg/Odometry", 2639), "/tf": ("tf2_msgs/msg/TFMessage", 5422),
                            "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
                            "/amcl_pose": ("geometry_msgs/msg/PoseWithCovarianceStamped", 135)}
    assert doc["duration"] == pytest.approx(97.4, abs=0.05)
    # simulated time in the headers (~928 s) against wall-clock log time: reported as skew, exit status 3
    assert code == 3
    assert any(p.startswith("skew: /odom:") for p in doc["problems"])


@pytest.mark.parametrize("name", ["example-lz4.bag", "example-bz2.bag"])
def test_rosbag_js_compressed_chunk_bags(external: Path, name: str) -> None:
    _, doc = _info(external / "rosbag_js" / name)
    assert doc["message_count"] == 8647
    assert doc["duration"] == pytest.approx(21.7, abs=0.05)
    assert _counts(doc) == {
        "/turtle1/pose": ("turtlesim/msg/Pose", 1344), "/turtle2/pose": ("turtlesim/msg/Pose", 1344),
        "/tf": ("tf/msg/tfMessage", 2688), "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
        "/turtle1/cmd_vel": ("geometry_msgs/msg/Twist", 357), "/turtle2/cmd_vel": ("geometry_msgs/msg/Twist", 208),
        "/turtle1/color_sensor": ("turtlesim/msg/Color", 1351), "/turtle2/color_sensor": ("turtlesim/msg/Color", 1344),
        "/rosout": ("rosgraph_msgs/msg/Log", 10)}


@pytest.mark.parametrize("bag", ["test_bag_mcap", "test_bag_sqlite3"])
def test_rosbags_rs_94_type_bags(external: Path, bag: str) -> None:
    _, doc = _info(external / "rosbags_rs" / bag)
    counts = _counts(doc)
    assert len(counts) == 94 and doc["message_count"] == 188
    assert all(n == 2 for _, n in counts.values())
    assert doc["duration"] == pytest.approx(18.7, abs=0.05)
    assert counts["/test/sensor_msgs/image"] == ("sensor_msgs/msg/Image", 2)
    assert counts["/test/tf2_msgs/tf_message"] == ("tf2_msgs/msg/TFMessage", 2)
    assert {t.split("/")[2] for t in counts} == {"geometry_msgs", "sensor_msgs", "std_msgs", "nav_msgs",
                                                 "stereo_msgs", "tf2_msgs"}
    tm = doc["proposed_topic_map"]
    assert 'image = "/test/sensor_msgs/image"' in tm and 'info = "/test/sensor_msgs/camera_info"' in tm


def test_aruco_marker_bag_proposes_its_camera(external: Path) -> None:
    code, doc = _info(external / "fiducials" / "aruco_marker.bag")
    assert _counts(doc) == {"/raspicam_node/image/compressed": ("sensor_msgs/msg/CompressedImage", 1),
                            "/raspicam_node/camera_info": ("sensor_msgs/msg/CameraInfo", 1)}
    assert 'image = "/raspicam_node/image/compressed"' in doc["proposed_topic_map"]
    assert code == 3 and all(p.startswith("skew:") for p in doc["problems"])  # header clock 3.7 h behind


def test_uamtool_recording_has_no_problems_and_its_default_topic_map(recording: tuple[Path, Written]) -> None:
    path, w = recording
    code, doc = _info(path)
    assert code == 0 and doc["problems"] == []
    counts = _counts(doc)
    for topic, times in w.times.items():
        assert counts[topic][1] == len(times)
    imu = next(t for t in doc["topics"] if t["topic"] == topics.IMU)
    assert imu["rate_mean"] == pytest.approx(200.0, rel=1e-6) and imu["latency_median"] == pytest.approx(0.002)

    tm = topic_map_from_dict(tomllib.loads(doc["proposed_topic_map"]))
    assert (tm.camera.image, tm.camera.info, tm.imu, tm.base_pose.topic, tm.joints) == (
        topics.IMAGE, topics.CAMERA_INFO, topics.IMU, topics.MOCAP_BASE, topics.JOINT_STATES)
    assert set(tm.groundtruth) == {"base", "target"}


def test_gaps_and_duplicate_stamps_are_problems(tmp_path: Path) -> None:
    p = tmp_path / "gappy.mcap"
    with McapRecorder(p) as rec:
        for i in range(200):
            if 100 <= i < 150:
                continue  # a 0.5 s gap in a 100 Hz stream
            rec.imu(T0_NS + i * 10_000_000, [0, 0, 0], stamp_ns=T0_NS + (i - (i == 7)) * 10_000_000)
    info = log_info(p)
    (s,) = info.topics
    assert s.n_gaps == 1 and s.gaps[0][1] == pytest.approx(0.51)
    assert s.duplicates == 1 and s.non_monotonic == 0
    assert len(info.problems) == 2 and info.problems[0].startswith("gap: /uam/imu: 1 interval(s)")
    res = CliRunner().invoke(app, ["info", str(p)])
    assert res.exit_code == 3 and "duplicate: /uam/imu: 1 message(s)" in res.output
    assert log_info(p, gap_factor=100).problems == [info.problems[1]]


def test_text_output_lists_each_topic_with_type_count_and_rate(recording: tuple[Path, Written]) -> None:
    path, _ = recording
    res = CliRunner().invoke(app, ["info", str(path)])
    assert res.exit_code == 0
    line = next(ln for ln in res.output.splitlines() if ln.startswith("/uam/imu "))
    assert "sensor_msgs/msg/Imu" in line and " 400 " in line and "200.0/200.0/200.0" in line
    assert "problems: none" in res.output and "[camera]" in res.output
