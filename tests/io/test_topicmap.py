"""Topic map TOML: validation with one-line errors naming the file and key, round trip, proposals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uamtool.errors import ConfigError, LogError
from uamtool.geometry import rpy_to_matrix
from uamtool.io.logs import McapRecorder, load_topic_map, open_log, propose_topic_map, topic_map_from_dict

FULL = """
[camera]
image = "/cam/image_raw"
info = "/cam/camera_info"
position = [0.1, 0.0, -0.05]
rpy_deg = [180, 0, 90]

[imu]
topic = "/imu"
rpy_deg_body_imu = [0, 0, 180]

[base_pose]
topic = "/tf"
parent = "world"
child = "uam"

[joints]
topic = "/arm/joint_states"
names = ["j1", "j2"]

[command]
twist = "/cmd_vel"

[groundtruth]
target = { topic = "/tf", parent = "world", child = "bar" }

[time]
source = "log"
t_max_diff = 0.01
t_offset = -0.002
association = { base_pose = "latest", imu = "interpolate" }

[control]
stack = "4"
"""


def test_full_topic_map_loads_with_frames_and_extrinsics(tmp_path: Path) -> None:
    p = tmp_path / "map.toml"
    p.write_text(FULL)
    tm = load_topic_map(p)
    assert tm.base_pose.topic == "/tf" and (tm.base_pose.parent, tm.base_pose.child) == ("world", "uam")
    assert tm.groundtruth["target"].child == "bar" and tm.joint_names == ("j1", "j2")
    np.testing.assert_allclose(tm.camera.T_body_cam[:3, :3], rpy_to_matrix(np.radians([180, 0, 90])))
    np.testing.assert_allclose(tm.camera.T_body_cam[:3, 3], [0.1, 0.0, -0.05])
    np.testing.assert_allclose(tm.R_body_imu, rpy_to_matrix([0, 0, np.pi]), atol=1e-15)
    assert (tm.time_source, tm.t_max_diff, tm.t_offset, tm.control) == ("log", 0.01, -0.002, {"stack": "4"})
    assert tm.association == {"base_pose": "latest", "imu": "interpolate"}
    again = topic_map_from_dict(__import__("tomllib").loads(tm.to_toml()))
    assert again.topics() == tm.topics() and again.time_source == "log" and again.association == tm.association
    np.testing.assert_allclose(again.camera.T_body_cam, tm.camera.T_body_cam)


@pytest.mark.parametrize(("text", "message"), [
    ("[camera]\nimage = 3\n", "camera.image: must be a string, got 3"),
    ("[camera]\ninfo = '/x'\n", "camera.image: missing required field"),
    ("[camera]\nimage = '/x'\n[cameras]\n", "cameras: unknown key (did you mean 'camera'?)"),
    ("[camera]\nimage = '/x'\nfocal = 3\n", "camera.focal: unknown key (valid keys: image, info, K, D"),
    ("[camera]\nimage = '/x'\nK = [1, 2]\nwidth = 2\nheight = 2\n", "camera.K: must have 3 entries, got 2"),
    ("[camera]\nimage = '/x'\n[time]\nsource = 'wall'\n", "time.source: must be one of 'header', 'log', got 'wall'"),
    ("[camera]\nimage = '/x'\n[time]\nt_max_diff = -1\n", "time.t_max_diff: must be > 0, got -1"),
    ("[camera]\nimage = '/x'\n[base_pose]\nparent = 'w'\n", "base_pose.topic: missing required field"),
    ("[camera\nimage = '/x'\n", "invalid TOML"),
    ("[camera]\nimage = '/x'\n[time]\nassociation = 'nearest'\n", "time.association: must be one of 'interpolate', 'latest', got 'nearest'"),
    ("[camera]\nimage = '/x'\n[time]\nassociation = { camera = 'latest' }\n", "time.association.camera: unknown key (valid keys: base_pose, joints, imu, groundtruth)"),
])
def test_invalid_topic_maps_are_config_errors_naming_file_and_key(tmp_path: Path, text: str, message: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_topic_map(p)
    assert message in str(err.value) and "bad.toml" in str(err.value) and "\n" not in str(err.value)


def test_missing_topic_map_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="topic map not found"):
        load_topic_map(tmp_path / "none.toml")


def test_tf_topic_without_frames_is_rejected_when_opening(tmp_path: Path) -> None:
    p = tmp_path / "tf.mcap"
    with McapRecorder(p) as rec:
        rec.camera_info(1, np.eye(3), width=2, height=2)
        rec.image(1, np.zeros((2, 2), np.uint8))
        rec.transform(1, np.eye(4), "world", "uam")
    tm = topic_map_from_dict({"camera": {"image": "/uam/camera/image_raw", "info": "/uam/camera/camera_info"},
                              "base_pose": {"topic": "/tf"}})
    with pytest.raises(LogError, match="TF topic; the topic map must name its parent and child"):
        open_log(p, tm)
    tm = topic_map_from_dict({"camera": {"image": "/uam/camera/image_raw", "info": "/uam/camera/camera_info"},
                              "base_pose": {"topic": "/tf", "parent": "world", "child": "uam"}})
    with open_log(p, tm, t_max_diff=1.0) as src:
        (f,) = list(src.frames())
    np.testing.assert_array_equal(f.T_world_body, np.eye(4))


def test_proposal_prefers_names_and_types_and_reports_ties() -> None:
    types = {"/drone/camera/image_raw": "sensor_msgs/msg/Image",
             "/drone/camera/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
             "/drone/camera/camera_info": "sensor_msgs/msg/CameraInfo",
             "/other/camera_info": "sensor_msgs/msg/CameraInfo",
             "/vicon/drone/pose": "geometry_msgs/msg/PoseStamped",
             "/odom": "nav_msgs/msg/Odometry",
             "/groundtruth/bar/pose": "geometry_msgs/msg/PoseStamped",
             "/imu/data": "sensor_msgs/msg/Imu"}
    prop = propose_topic_map(types)
    tm = prop.topic_map
    assert tm.camera.image == "/drone/camera/image_raw"
    assert tm.camera.info == "/drone/camera/camera_info"  # same namespace as the image
    assert tm.base_pose.topic == "/vicon/drone/pose" and tm.imu == "/imu/data"
    assert set(tm.groundtruth) == {"bar"}
    assert prop.unambiguous, prop.ambiguous
    prop2 = propose_topic_map({"/a/pose": "geometry_msgs/msg/PoseStamped", "/b/pose": "geometry_msgs/msg/PoseStamped",
                               "/cam": "sensor_msgs/msg/Image"})
    assert not prop2.unambiguous and prop2.ambiguous[0].startswith("base_pose: /a/pose, /b/pose")
    assert propose_topic_map({"/odom": "nav_msgs/msg/Odometry"}).topic_map is None


def test_proposal_uses_tf_pairs_for_the_base_pose() -> None:
    prop = propose_topic_map({"/cam/image": "sensor_msgs/msg/Image", "/tf": "tf2_msgs/msg/TFMessage"},
                             tf_pairs={"/tf": [("odom", "base_link")]})
    assert prop.topic_map.base_pose == type(prop.topic_map.base_pose)("/tf", "odom", "base_link")
    assert prop.unambiguous


def test_joint_names_round_trip_and_pick_the_joints_by_name(tmp_path: Path) -> None:
    """The map's [joints] names survive to_toml/load, and a log's JointState is read in the map's order by
    name, whatever order and extra joints the log has."""
    import tomllib

    from uamtool.io.logs import topics as T

    tm = topic_map_from_dict({"camera": {"image": T.IMAGE, "info": T.CAMERA_INFO},
                              "joints": {"topic": T.JOINT_STATES, "names": ["wrist", "shoulder"]}})
    again = load_topic_map(_write(tmp_path / "map.toml", tm.to_toml()))
    assert again.joint_names == ("wrist", "shoulder") == topic_map_from_dict(tomllib.loads(tm.to_toml())).joint_names
    log = tmp_path / "log.mcap"
    with McapRecorder(log, joint_names=["shoulder", "elbow", "wrist"]) as rec:
        for k in range(3):
            t = 1_000_000_000 + k * 40_000_000
            rec.joint_state(t, [1.0 + k, 2.0, 3.0 + k], [0.1, 0.2, 0.3])
            rec.camera_info(t, np.eye(3), width=8, height=6)
            rec.image(t, np.zeros((6, 8), np.uint8))
    with open_log(log, again, time_source="log", association="latest") as src:
        frames = list(src.frames())
    assert [f.joint_names for f in frames] == [("wrist", "shoulder")] * 3
    np.testing.assert_array_equal([f.q for f in frames], [[3.0 + k, 1.0 + k] for k in range(3)])
    np.testing.assert_array_equal(frames[0].dq, [0.3, 0.1])
    missing = topic_map_from_dict({"camera": {"image": T.IMAGE, "info": T.CAMERA_INFO},
                                   "joints": {"topic": T.JOINT_STATES, "names": ["wrist", "gripper"]}})
    with open_log(log, missing, time_source="log", association="latest") as src:
        assert list(src.frames()) == []
        assert any("lacks joints wrist, gripper" in why for why in src.summary.dropped)


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path
