"""``uamtool replay``: the same pipeline on a recording gives the simulator's numbers (issue 6)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from uamtool.errors import LogError
from uamtool.io.logs.convert import convert_log
from uamtool.replay.run import replay
from uamtool.sim.run import simulate
from uamtool.sim.scenario import load_scenario

COMPARED = ["cmd_vx", "cmd_vy", "cmd_vz", "cmd_wz"] + [f"cmd_dq{i}" for i in range(1, 7)] + [
    "e_p_norm", "e_o_deg", "e_s_norm", "e_g_norm", "joint_limit_distance", "varpi_x", "varpi_y", "base_x", "q1"]


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory) -> Path:
    sc = load_scenario("grasp").with_overrides({"duration": 2.5})
    [(run_dir, _)] = simulate(sc, ["4"], tmp_path_factory.mktemp("sim") / "run", vision="rendered", seed=11)
    return run_dir


def read(run_dir: Path) -> pd.DataFrame:
    return pd.read_parquet(run_dir / "timeseries.parquet")


def test_round_trip_replay_of_a_simulate_recording_reproduces_its_commands_and_estimates(sim_run, tmp_path):
    """Same code, same inputs: the replayed pose estimates and commands equal the simulator's (<= 1e-9)."""
    result = replay(sim_run / "recording.mcap", tmp_path / "replay")
    sim, rep = read(sim_run), read(result.run_dir)
    assert len(rep) == len(sim) > 50
    np.testing.assert_allclose(rep[COMPARED].to_numpy(), sim[COMPARED].to_numpy(), atol=1e-9, rtol=0)
    assert (rep.active_tasks == sim.active_tasks).all() and (rep.phase == sim.phase).all()
    assert rep.cmd_diff_norm.max() < 1e-9  # the recorded command equals the recomputed one
    est_sim = np.loadtxt(sim_run / "poses" / "estimate.tum")
    est_rep = np.loadtxt(result.run_dir / "poses" / "estimate.tum")
    np.testing.assert_allclose(est_rep, est_sim, atol=1e-9)
    gt = np.loadtxt(result.run_dir / "poses" / "groundtruth.tum")
    assert len(gt) == len(rep)
    manifest = json.loads((result.run_dir / "manifest.json").read_text())
    assert manifest["status"] == "complete" and manifest["kind"] == "replay"


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3"])
def test_the_recording_converted_to_ros1_and_sqlite3_replays_to_the_same_numbers(sim_run, tmp_path, fmt):
    dst = tmp_path / ("rec.bag" if fmt == "ros1" else "rec_sqlite")
    convert_log(sim_run / "recording.mcap", dst, fmt)
    result = replay(dst, tmp_path / "replay", topic_map=sim_run / "topics.toml")
    np.testing.assert_allclose(read(result.run_dir)[COMPARED].to_numpy(), read(sim_run)[COMPARED].to_numpy(),
                               atol=1e-9, rtol=0)


def test_camera_only_raspberry_pi_bag_replays_its_one_frame_and_finds_marker_1(external, tmp_path):
    topics = tmp_path / "topics.toml"
    topics.write_text('[camera]\nimage = "/raspicam_node/image/compressed"\ninfo = "/raspicam_node/camera_info"\n'
                      '[control]\nobject = "marker"\n[objects.marker]\ndictionary = "DICT_5X5_1000"\n'
                      'markers = [{ id = 1, size = 0.145 }]\n')
    result = replay(external / "fiducials" / "aruco_marker.bag", tmp_path / "run", topic_map=topics)
    ts = read(result.run_dir)
    assert len(ts) == 1 and ts.marker_ids.iloc[0] == "1" and ts.n_markers.iloc[0] == 1
    assert ts.phase.iloc[0] == "vision-only" and np.isnan(ts.cmd_vx.iloc[0])


def test_a_truncated_recording_is_replayed_up_to_the_damage_and_marked_incomplete(sim_run, tmp_path):
    full = read(replay(sim_run / "recording.mcap", tmp_path / "full").run_dir)
    data = (sim_run / "recording.mcap").read_bytes()
    bad = tmp_path / "truncated.mcap"
    bad.write_bytes(data[: len(data) // 2])
    (tmp_path / "truncated.topics.toml").write_bytes((sim_run / "topics.toml").read_bytes())
    result = replay(bad, tmp_path / "run")
    assert result.incomplete is not None and result.incomplete.startswith(f"{bad}: truncated at byte ")
    res = subprocess.run([sys.executable, "-m", "uamtool", "-q", "replay", str(bad), "--out", str(tmp_path / "cli")],
                         capture_output=True, text=True)
    assert res.returncode == 3, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "truncated.mcap: truncated at byte" in lines[0] and "Traceback" not in res.stderr
    for run in (tmp_path / "run", tmp_path / "cli"):
        manifest = json.loads((run / "manifest.json").read_text())
        assert manifest["status"] == "incomplete" and manifest["reason"] == result.incomplete
        ts = read(run)
        assert 0 < len(ts) < len(full)
        # the frames before the damage are those of the whole log, to the bit
        np.testing.assert_array_equal(ts.cmd_vx.to_numpy(), full.cmd_vx.to_numpy()[: len(ts)])
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_missing_log_is_one_line_and_no_run_directory(tmp_path):
    res = subprocess.run([sys.executable, "-m", "uamtool", "-q", "replay", str(tmp_path / "nope.mcap"),
                          "--out", str(tmp_path / "run")], capture_output=True, text=True)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip() == f"uamtool: error: {tmp_path / 'nope.mcap'}: log not found (an .mcap, .bag or .db3 " \
        "file, a ROS 2 bag folder or a run folder)"
    assert not (tmp_path / "run").exists()


def test_a_topic_map_naming_a_missing_topic_is_a_clear_error(sim_run, tmp_path):
    topics = tmp_path / "topics.toml"
    topics.write_text((sim_run / "topics.toml").read_text().replace("/uam/imu", "/uam/imu_missing"))
    with pytest.raises(LogError, match=r"/uam/imu_missing"):
        replay(sim_run / "recording.mcap", tmp_path / "run", topic_map=topics)
