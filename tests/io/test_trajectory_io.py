"""Trajectory readers: TUM/KITTI/EuRoC round trips and poses from bags (rosbags AnyReader)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.io.trajectory import read_bag, read_euroc, read_kitti, read_tum, write_tum
from uamtool.metrics import Trajectory, evaluate


def _traj(n: int = 20) -> Trajectory:
    rng = np.random.default_rng(4)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=4).as_matrix()
    T[:, :3, 3] = rng.normal(size=(n, 3))
    return Trajectory.from_matrices(1e9 + np.arange(n) * 0.05, T, name="x")


def test_tum_round_trip_keeps_poses_and_xyzw_order(tmp_path):
    traj = _traj()
    write_tum(tmp_path / "x.tum", traj)
    back = read_tum(tmp_path / "x.tum")
    assert np.allclose(back.stamps, traj.stamps, atol=1e-6)
    assert np.allclose(back.matrices, traj.matrices, atol=1e-8)
    first = (tmp_path / "x.tum").read_text().splitlines()[1].split()
    assert float(first[7]) == pytest.approx(traj.quats_wxyz[0, 0], abs=1e-9)  # qw is the last column


def test_kitti_poses_have_no_stamps_and_compare_by_index(tmp_path):
    traj = _traj(10)
    rows = [" ".join(f"{v:.12f}" for v in T[:3, :4].reshape(-1)) for T in traj.matrices]
    (tmp_path / "k.txt").write_text("\n".join(rows) + "\n")
    k = read_kitti(tmp_path / "k.txt")
    assert not k.has_stamps and np.allclose(k.matrices, traj.matrices, atol=1e-9)
    res, _ = evaluate(k, k, alignment="se3")
    assert res.stats["max"] < 1e-9


def test_euroc_csv_stamps_are_nanoseconds_and_quaternions_wxyz(tmp_path):
    f = tmp_path / "data.csv"
    f.write_text("#timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z, v_x\n"
                 "1403715524907143168,0.5,2.0,0.9,0.0,1.0,0.0,0.0,0.1\n")
    t = read_euroc(f)
    assert t.stamps[0] == pytest.approx(1403715524.907143168)
    assert np.allclose(t.rotations[0], np.diag([1.0, -1.0, -1.0]))


def test_poses_from_ros2_bags_of_every_supported_type(external):
    """rosbags-rs test bags: PoseStamped, TransformStamped and TF at t=(1,2,3), q=(0,0,0,1)."""
    for folder in ("test_bag_mcap", "test_bag_sqlite3"):
        bag = external / "rosbags_rs" / folder
        for topic in ("/test/geometry_msgs/pose_stamped", "/test/geometry_msgs/transform_stamped",
                      "/test/tf2_msgs/tf_message"):
            t = read_bag(bag, topic)
            assert len(t) == 2
            assert np.allclose(t.positions, [1, 2, 3]) and np.allclose(t.quats_wxyz, [1, 0, 0, 0])


def test_metrics_cli_reads_odometry_from_an_mcap(external):
    """nav2 TurtleBot /odom against itself: zero APE over all 2639 poses."""
    bag = str(external / "evo" / "nav2_turtlebot.mcap")
    res = CliRunner().invoke(app, ["metrics", "ape", "--format", "bag", "--topic", "/odom", bag, bag, "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["info"]["n_matched"] == 2639 and doc["stats"]["max"] == 0.0


def test_bag_topic_errors_name_the_topics(external):
    bag = external / "evo" / "nav2_turtlebot.mcap"
    with pytest.raises(Exception, match=r"no topic '/nope'; topics: .*/odom \(nav_msgs/msg/Odometry\)"):
        read_bag(bag, "/nope")
    with pytest.raises(Exception, match="several frames"):
        read_bag(bag, "/tf")


def test_time_source_log_uses_receive_times_and_mixing_sources_is_caught(external):
    """Nav2 sim: header stamps are sim time (~928 s), log times wall clock; mixing them matches nothing."""
    bag = external / "evo" / "nav2_turtlebot.mcap"
    header = read_bag(bag, "/odom")
    log = read_bag(bag, "/odom", time_source="log")
    assert header.stamps[0] == pytest.approx(928.8) and log.stamps[0] > 1.7e9
    with pytest.raises(Exception, match="found no matching timestamps.*time source"):
        evaluate(header, log)
