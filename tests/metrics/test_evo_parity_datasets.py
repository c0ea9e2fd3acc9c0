"""APE/RPE of the shipped sample recordings (``datasets/``) equal the installed evo's, each side reading the logs.

Both recordings carry the vehicle's ground-truth pose and the motion-capture measurement of it (with its
noise) as ``geometry_msgs/PoseStamped`` topics: the MCAP of ``grasp-stack4`` and the ROS 1 bag of
``plug-stack4``. uamtool reads them with :func:`uamtool.io.trajectory.read_bag`; evo with
``evo.tools.file_interface.read_bag_trajectory`` on a rosbags reader and then associates, aligns and
measures as ``evo_ape bag`` / ``evo_rpe bag`` do. The trajectories and every statistic must agree.
The rotation relations run evo's per-pose loops over thousands of poses: they are in the slow lane.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.tools import file_interface
from rosbags.rosbag1 import Reader as Rosbag1Reader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.io.trajectory import read_bag
from uamtool.metrics import Trajectory, evaluate

from .evo_oracle import DELTA_UNIT, RELATION, STATS, evo_pipeline, matrices

DATASETS = Path(__file__).resolve().parents[2] / "datasets"
GT, MOCAP = "/groundtruth/uam/pose", "/mocap/uam/pose"
LOGS = {"grasp-stack4": ("recording.mcap", Rosbag2Reader), "plug-stack4": ("recording.bag", Rosbag1Reader)}
SLOW = pytest.mark.slow


@pytest.fixture(scope="module", params=sorted(LOGS))
def log(request) -> dict[str, object]:
    """One recording read by uamtool and by evo: the ground truth and the mocap trajectory of each."""
    name, reader_cls = LOGS[request.param]
    path = DATASETS / request.param / name
    with reader_cls(path) as reader:
        evo_gt = file_interface.read_bag_trajectory(reader, GT)
        evo_est = file_interface.read_bag_trajectory(reader, MOCAP)
    return {"name": request.param, "path": path, "gt": read_bag(path, GT), "est": read_bag(path, MOCAP),
            "evo_gt": evo_gt, "evo_est": evo_est}


def _assert_stats(ours: dict[str, float], evo: dict[str, float]) -> None:
    for stat in STATS:
        assert abs(ours[stat] - evo[stat]) <= 1e-12 + 1e-9 * abs(evo[stat]), (stat, ours[stat], evo[stat])


def test_both_readers_give_the_same_trajectories(log):
    for ours, evo in ((log["gt"], log["evo_gt"]), (log["est"], log["evo_est"])):
        assert isinstance(ours, Trajectory) and len(ours) == evo.num_poses > 1000
        np.testing.assert_allclose(ours.matrices, matrices(evo), atol=1e-12)
        # evo adds sec + 1e-9 nanosec, uamtool divides the integer nanoseconds: the same to a rounding; a zero
        # header stamp (ROS: "not set") is the receive time for uamtool, 0 for evo
        unset = evo.timestamps == 0.0
        np.testing.assert_allclose(ours.stamps[~unset], evo.timestamps[~unset], rtol=0, atol=1e-9)
        assert unset.sum() <= 1 and np.all(ours.stamps[unset] < ours.stamps[~unset][0])


@pytest.mark.parametrize("alignment", ["none", "se3", "sim3", "scale", "origin"])
@pytest.mark.parametrize("relation", ["trans", pytest.param("angle_deg", marks=SLOW), pytest.param("full", marks=SLOW)])
def test_ape_of_the_mocap_against_the_ground_truth_equals_evo(log, alignment, relation):
    ours, _ = evaluate(log["gt"], log["est"], relation=relation, alignment=alignment)
    theirs = evo_pipeline(log["evo_gt"], log["evo_est"], relation=relation, alignment=alignment)
    assert ours.info["n_matched"] == len(theirs.error)
    _assert_stats(ours.stats, theirs.get_all_statistics())
    if relation == "trans":  # the mocap noise is sub-millimetre to millimetres: not the same data twice
        assert 1e-4 < ours.stats["rmse"] < 5e-3


@pytest.mark.parametrize("delta, unit", [(1, "f"), (25, "f"), (0.1, "m"), (0.25, "m")])
@pytest.mark.parametrize("relation", ["trans", "point_distance", pytest.param("angle_deg", marks=SLOW)])
def test_rpe_over_frames_and_metres_of_path_equals_evo(log, delta, unit, relation):
    ours, _ = evaluate(log["gt"], log["est"], metric="rpe", relation=relation, delta=delta, delta_unit=unit)
    m = evo_metrics.RPE(RELATION[relation], delta=delta, delta_unit=DELTA_UNIT[unit])
    m.process_data((log["evo_gt"], log["evo_est"]))
    assert ours.info["n_pairs"] == len(m.error) > 1
    np.testing.assert_allclose(ours.error, m.error, rtol=1e-9, atol=1e-12)
    _assert_stats(ours.stats, m.get_all_statistics())


def test_metrics_command_on_the_recording_equals_evo(log):
    """``uamtool metrics ape|rpe --format bag LOG LOG --gt-topic GT --topic MOCAP`` (what evo_ape bag does)."""
    path = str(log["path"])
    if log["name"] == "grasp-stack4":
        metric, extra = "ape", ["--align", "sim3"]
        theirs = evo_pipeline(log["evo_gt"], log["evo_est"], alignment="sim3")
    else:
        metric, extra = "rpe", ["--delta", "0.25", "--delta-unit", "m"]
        theirs = evo_pipeline(log["evo_gt"], log["evo_est"], metric="rpe", delta=0.25, delta_unit="m")
    res = CliRunner().invoke(app, ["metrics", metric, "--format", "bag", path, path, "--gt-topic", GT,
                                   "--topic", MOCAP, *extra, "--json"])
    assert res.exit_code == 0, res.output
    _assert_stats(json.loads(res.stdout)["stats"], theirs.get_all_statistics())
