"""APE/RPE equal evo 1.38.1 on third-party trajectories (TUM RGB-D fr1/xyz, EuRoC V1), to 1e-6.

The trajectories are in the optional third-party data folder (``UAMTOOL_EXTERNAL_DATA``; the tests
skip without it). The reference values are evo's printed statistics (6 decimals), so the tolerance
is the rounding: |ours − evo| ≤ 1e-6 in the unit shown (m or deg). The same files run through the
installed evo package (its own readers, association, alignment and metrics) agree to 1e-9.
"""

from __future__ import annotations

import pytest
from evo.tools import file_interface

from uamtool.io.trajectory import read_euroc, read_tum
from uamtool.metrics import evaluate

from .evo_oracle import STATS, evo_pipeline

TOL = 1e-6
EVO_READER = {read_tum: file_interface.read_tum_trajectory_file, read_euroc: file_interface.read_euroc_csv_trajectory}

# (ground truth, reader, estimate, metric, alignment, relation, delta (m) or None, evo's stats)
CASES = {
    "fr1_xyz_rgbdslam_ape_se3": (
        "freiburg1_xyz-groundtruth.txt", read_tum, "freiburg1_xyz-rgbdslam.txt", "ape", "se3", "trans", None,
        {"rmse": 0.013470, "mean": 0.012024, "median": 0.011183, "max": 0.034760, "min": 0.000955,
         "std": 0.006071, "sse": 0.142433}),
    "fr1_xyz_orb_mono_ape_sim3": (
        "freiburg1_xyz-groundtruth.txt", read_tum, "freiburg1_xyz-ORB_kf_mono.txt", "ape", "sim3", "trans", None,
        {"rmse": 0.009755, "mean": 0.008219, "max": 0.027924}),
    "euroc_v102_ape_se3": (
        "V102_groundtruth.csv", read_euroc, "V102.txt", "ape", "se3", "trans", None,
        {"rmse": 0.091727, "mean": 0.081522, "median": 0.077912, "max": 0.255817, "min": 0.002620,
         "std": 0.042049}),
    "euroc_v101_openvins_ape_se3": (
        "V101_gt.txt", read_tum, "V101_openvins.txt", "ape", "se3", "trans", None,
        {"rmse": 0.052102, "mean": 0.047083, "median": 0.042658, "max": 0.124886, "min": 0.014037,
         "std": 0.022312, "sse": 7.492336}),
    "euroc_v101_openvins_ape_se3_angle_deg": (
        "V101_gt.txt", read_tum, "V101_openvins.txt", "ape", "se3", "angle_deg", None, {"rmse": 0.980506}),
    "euroc_v101_openvins_rpe_1m": (
        "V101_gt.txt", read_tum, "V101_openvins.txt", "rpe", "none", "trans", 1.0,
        {"rmse": 0.018089, "mean": 0.016023}),
    "euroc_v101_openvins_rpe_1m_se3": (  # evo_rpe ... -a: a rigid alignment leaves relative errors unchanged
        "V101_gt.txt", read_tum, "V101_openvins.txt", "rpe", "se3", "trans", 1.0,
        {"rmse": 0.018089, "mean": 0.016023}),
    "euroc_v101_openvins_rpe_1m_angle_deg": (
        "V101_gt.txt", read_tum, "V101_openvins.txt", "rpe", "none", "angle_deg", 1.0, {"rmse": 0.292628}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_statistics_equal_evo_published_values(external, case):
    """APE (eq. E_i = P_i^-1 Q_i) and RPE over 1 m path pairs match evo_ape / evo_rpe to the printed digits."""
    gt_name, reader, est_name, metric, alignment, relation, delta, expected = CASES[case]
    folder = external / "evo"
    gt = reader(folder / gt_name)
    est = read_tum(folder / est_name)
    kwargs = {"delta": delta, "delta_unit": "m"} if delta else {}
    result, _ = evaluate(gt, est, metric=metric, relation=relation, alignment=alignment, **kwargs)
    for stat, value in expected.items():
        assert abs(result.stats[stat] - value) <= TOL, (case, stat, result.stats[stat], value)


@pytest.mark.parametrize("case", sorted(CASES))
def test_statistics_equal_the_installed_evo_on_the_same_files(external, case):
    """Every statistic, not only the printed ones, to 1e-9 of what evo computes from the same files."""
    gt_name, reader, est_name, metric, alignment, relation, delta, _ = CASES[case]
    folder = external / "evo"
    kwargs = {"delta": delta, "delta_unit": "m"} if delta else {}
    ours, _ = evaluate(reader(folder / gt_name), read_tum(folder / est_name), metric=metric, relation=relation,
                       alignment=alignment, **kwargs)
    theirs = evo_pipeline(EVO_READER[reader](str(folder / gt_name)),
                          file_interface.read_tum_trajectory_file(str(folder / est_name)), metric=metric,
                          relation=relation, alignment=alignment, **kwargs).get_all_statistics()
    for stat in STATS:
        assert abs(ours.stats[stat] - theirs[stat]) <= 1e-12 + 1e-9 * abs(theirs[stat]), (case, stat)


def test_sim3_alignment_recovers_monocular_scale(external):
    """ORB-SLAM mono has arbitrary scale: SE(3) alignment leaves a large error that Sim(3) removes."""
    folder = external / "evo"
    gt = read_tum(folder / "freiburg1_xyz-groundtruth.txt")
    est = read_tum(folder / "freiburg1_xyz-ORB_kf_mono.txt")
    se3, _ = evaluate(gt, est, alignment="se3")
    sim3, al = evaluate(gt, est, alignment="sim3")
    assert sim3.stats["rmse"] < 0.5 * se3.stats["rmse"]
    assert al.scale != pytest.approx(1.0, abs=0.05)


def test_rpe_is_invariant_to_a_rigid_alignment_of_the_estimate(external):
    """RPE compares relative motions, so aligning the estimate by SE(3) must not change it."""
    folder = external / "evo"
    gt = read_tum(folder / "V101_gt.txt")
    est = read_tum(folder / "V101_openvins.txt")
    a, _ = evaluate(gt, est, metric="rpe", alignment="none", delta=10, delta_unit="f")
    b, _ = evaluate(gt, est, metric="rpe", alignment="se3", delta=10, delta_unit="f")
    assert a.stats["rmse"] == pytest.approx(b.stats["rmse"], abs=1e-9)
