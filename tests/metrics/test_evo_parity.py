"""APE, RPE, association, alignment and the trajectory files equal the installed evo on random SE(3) paths.

Hypothesis draws a smooth random path (random-walk velocity and angular velocity, irregular stamps), and
an estimate of it: a subset of its poses with stamp jitter and a time offset, position and rotation noise,
seen in another frame (a random SE(3) or Sim(3) transform). Every quantity is then computed twice, by
:mod:`uamtool.metrics` and by evo 1.38.1 (``evo.core.sync``, ``evo.core.trajectory``,
``evo.core.metrics``, ``evo.tools.file_interface``), and must agree to rounding.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from evo.core import filters as evo_filters
from evo.core import metrics as evo_metrics
from evo.core import sync as evo_sync
from evo.core.trajectory import PosePath3D
from evo.tools import file_interface
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from uamtool.io.trajectory import read_kitti, read_tum, write_tum
from uamtool.metrics import Trajectory, TrajectoryError, align, ape, associate, evaluate, rpe

from .evo_oracle import DELTA_UNIT, RELATION, STATS, SYNC, evo_align, evo_pipeline, matrices, to_evo

EXAMPLES = settings(max_examples=30, deadline=None)
MAX_DIFF = 0.01


def _close(a: float, b: float, rtol: float = 1e-9, atol: float = 1e-12) -> bool:
    return abs(a - b) <= atol + rtol * abs(b)


def _assert_stats(ours: dict[str, float], evo: dict[str, float], rtol: float = 1e-9, atol: float = 1e-12) -> None:
    for stat in STATS:
        assert _close(ours[stat], evo[stat], rtol, atol), (stat, ours[stat], evo[stat])


def random_path(rng: np.random.Generator, n: int, rate: float = 20.0) -> Trajectory:
    """A smooth random SE(3) path of ``n`` poses at irregular stamps around ``rate`` Hz."""
    dt = rng.uniform(0.6, 1.4, n) / rate
    stamps = 1000.0 + np.cumsum(dt)
    velocity = np.cumsum(rng.normal(scale=0.2, size=(n, 3)), axis=0) + rng.normal(size=3)
    positions = np.cumsum(velocity * dt[:, None], axis=0)
    steps = Rotation.from_rotvec(rng.normal(scale=0.08, size=(n, 3)))
    R = np.empty((n, 3, 3))
    current = Rotation.random(random_state=int(rng.integers(1 << 31)))
    for k in range(n):
        current = current * steps[k]
        R[k] = current.as_matrix()
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = positions
    return Trajectory.from_matrices(stamps, T, name="groundtruth")


def noisy_estimate(rng: np.random.Generator, ref: Trajectory, sigma_p: float, sigma_r: float, scale: float,
                   offset: float, keep: float = 0.7) -> Trajectory:
    """Some of ``ref``'s poses with stamp jitter (< MAX_DIFF / 3), shifted by ``-offset`` s, with noise, in a
    frame ``x -> scale R x + t`` (so ``offset`` re-associates them and a Sim(3) alignment undoes the frame)."""
    ids = np.flatnonzero(rng.random(len(ref)) < keep)
    if ids.size < 8:
        ids = np.arange(len(ref))
    T = ref.matrices[ids]
    noise = Rotation.from_rotvec(rng.normal(scale=sigma_r, size=(len(ids), 3))).as_matrix()
    T[:, :3, :3] = T[:, :3, :3] @ noise
    T[:, :3, 3] += rng.normal(scale=sigma_p, size=(len(ids), 3))
    R0 = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    t0 = rng.normal(scale=3.0, size=3)
    T[:, :3, 3] = scale * T[:, :3, 3] @ R0.T + t0
    T[:, :3, :3] = R0 @ T[:, :3, :3]
    stamps = ref.stamps[ids] + rng.uniform(-MAX_DIFF / 3, MAX_DIFF / 3, len(ids)) - offset
    return Trajectory.from_matrices(stamps, T, name="estimate")


def _case(seed: int, n: int, sim3: bool, sigma_p: float = 0.01, offset: float = 0.0):
    rng = np.random.default_rng(seed)
    ref = random_path(rng, n)
    scale = math.exp(rng.uniform(-1.0, 1.0)) if sim3 else 1.0
    return ref, noisy_estimate(rng, ref, sigma_p, 0.01, scale, offset)


seeds = st.integers(0, 2**31 - 1)
lengths = st.integers(20, 120)


# ------------------------------------------------------------------------------------------ association
@EXAMPLES
@given(seed=seeds, n=lengths, sync=st.sampled_from(sorted(SYNC)), offset=st.sampled_from([0.0, 0.25, -1.5]),
       swap=st.booleans())
def test_association_pairs_the_same_poses_as_evo(seed, n, sync, offset, swap):
    """Nearest stamps within max_diff (the sparser trajectory drives), or interpolation of the denser one."""
    ref, est = _case(seed, n, sim3=False, offset=offset)
    a, b = (est, ref) if swap else (ref, est)
    off = -offset if swap else offset
    ours = associate(a, b, max_diff=MAX_DIFF, offset_2=off, method=sync)
    theirs = evo_sync.associate_trajectories(to_evo(a), to_evo(b), sync_method=SYNC[sync], max_diff=MAX_DIFF,
                                             offset_2=off)
    for source, mine, evo in zip((a, b), ours, theirs):
        assert len(mine) == evo.num_poses >= 8
        np.testing.assert_allclose(mine.matrices, matrices(evo), rtol=0, atol=1e-9 if sync == "interpolate" else 1e-12)
        np.testing.assert_array_equal(mine.stamps, evo.timestamps)


def test_interpolated_association_keeps_the_matched_stamps_past_the_ends_as_evo():
    """A sparse stamp matched within max_diff but past the last dense stamp: evo holds the last pose at the
    sparse stamp, so both synchronised trajectories carry the same stamps."""
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, 0, 3] = np.arange(5.0)
    dense = Trajectory.from_matrices(np.arange(5) * 0.1, T, name="dense")
    sparse = Trajectory.from_matrices([0.1, 0.405], T[:2], name="sparse")
    ours = associate(dense, sparse, max_diff=MAX_DIFF, method="interpolate")
    theirs = evo_sync.associate_trajectories(to_evo(dense), to_evo(sparse), sync_method=SYNC["interpolate"],
                                             max_diff=MAX_DIFF)
    np.testing.assert_allclose(ours[0].matrices, matrices(theirs[0]), atol=1e-12)
    np.testing.assert_array_equal(theirs[0].timestamps, theirs[1].timestamps)
    np.testing.assert_array_equal(ours[0].stamps, theirs[0].timestamps)


@pytest.mark.parametrize("swap", [False, True])
def test_interpolated_association_with_a_time_offset_resamples_as_evo(swap):
    """An estimate running 0.3 s behind (its stamps + 0.3 s are the reference's): the pose interpolated at the
    matched time of each sparse pose, as evo does. The motion is x = t, so the answer is also known exactly."""
    T = np.tile(np.eye(4), (41, 1, 1))
    T[:, 0, 3] = np.arange(41) * 0.1
    dense = Trajectory.from_matrices(np.arange(41) * 0.1, T, name="estimate")  # x = t
    S = np.tile(np.eye(4), (3, 1, 1))
    sparse = Trajectory.from_matrices([1.05, 2.05, 3.05], S, name="groundtruth")
    a, b, off = (dense, sparse, -0.3) if swap else (sparse, dense, 0.3)
    ours = associate(a, b, max_diff=0.06, offset_2=off, method="interpolate")
    theirs = evo_sync.associate_trajectories(to_evo(a), to_evo(b), sync_method=SYNC["interpolate"], max_diff=0.06,
                                             offset_2=off)
    resampled = ours[0] if swap else ours[1]
    np.testing.assert_allclose(resampled.positions[:, 0], [0.75, 1.75, 2.75], atol=1e-12)
    for mine, evo in zip(ours, theirs):
        np.testing.assert_allclose(mine.matrices, matrices(evo), atol=1e-12)


# ------------------------------------------------------------------------------------------ alignment
@EXAMPLES
@given(seed=seeds, n=lengths, method=st.sampled_from(["se3", "sim3", "scale", "origin"]),
       n_align=st.sampled_from([-1, 5, 12]))
def test_alignment_equals_evos_umeyama_and_origin_alignment(seed, n, method, n_align):
    """Umeyama SE(3) / Sim(3) / scale only, on all or the first poses, and origin alignment: same R, t, s and
    the same aligned poses as ``PoseTrajectory3D.align`` / ``align_origin``."""
    ref, est = _case(seed, n, sim3=method in ("sim3", "scale"))
    ref_s, est_s = associate(ref, est, max_diff=MAX_DIFF)
    aligned, al = align(est_s, ref_s, method, n=n_align)
    est_e = to_evo(est_s)
    R, t, s = evo_align(est_e, to_evo(ref_s), method, n=n_align)
    span = 1.0 + np.abs(ref_s.positions).max()
    np.testing.assert_allclose(al.R, R, atol=1e-9)
    np.testing.assert_allclose(al.t, t, atol=1e-9 * span)
    assert _close(al.scale, s, rtol=1e-9)
    np.testing.assert_allclose(aligned.matrices, matrices(est_e), atol=1e-9 * span)


# ------------------------------------------------------------------------------------------ APE
@EXAMPLES
@given(seed=seeds, n=lengths, relation=st.sampled_from(sorted(RELATION)), sim3=st.booleans(),
       sigma_p=st.sampled_from([0.0, 1e-3, 0.05]))
def test_ape_per_pose_errors_and_statistics_equal_evo(seed, n, relation, sim3, sigma_p):
    ref, est = _case(seed, n, sim3, sigma_p)
    ref_s, est_s = associate(ref, est, max_diff=MAX_DIFF)
    aligned, _ = align(est_s, ref_s, "sim3" if sim3 else "se3")
    ours = ape(ref_s, aligned, relation)
    m = evo_metrics.APE(RELATION[relation])
    m.process_data((to_evo(ref_s), to_evo(aligned)))
    np.testing.assert_allclose(ours.error, m.error, rtol=1e-9, atol=1e-9)
    _assert_stats(ours.stats, m.get_all_statistics(), atol=1e-9)


# ------------------------------------------------------------------------------------------ RPE
@EXAMPLES
@given(seed=seeds, n=lengths, relation=st.sampled_from(sorted(RELATION)),
       delta=st.sampled_from([(1, "f"), (3, "f"), (10, "f"), (0.05, "m"), (0.2, "m"), (0.5, "m")]),
       all_pairs=st.booleans(), from_reference=st.booleans())
def test_rpe_pairs_errors_and_statistics_equal_evo(seed, n, relation, delta, all_pairs, from_reference):
    """Pairs δ frames or δ m of path apart (consecutive or all, picked on the estimate or the reference)."""
    value, unit = delta
    ref, est = _case(seed, n, sim3=False)
    ref_s, est_s = associate(ref, est, max_diff=MAX_DIFF)
    m = evo_metrics.RPE(RELATION[relation], delta=value, delta_unit=DELTA_UNIT[unit], all_pairs=all_pairs,
                        pairs_from_reference=from_reference)
    try:
        m.process_data((to_evo(ref_s), to_evo(est_s)))
    except evo_filters.FilterException:  # no pair δ apart: uamtool must refuse too
        with pytest.raises(TrajectoryError, match="produced no pose pairs"):
            rpe(ref_s, est_s, relation, delta=value, delta_unit=unit, all_pairs=all_pairs,
                pairs_from_reference=from_reference)
        return
    ours = rpe(ref_s, est_s, relation, delta=value, delta_unit=unit, all_pairs=all_pairs,
               pairs_from_reference=from_reference)
    assert ours.info["n_pairs"] == len(m.error)
    np.testing.assert_array_equal(ours.stamps, ref_s.stamps[m.delta_ids])
    np.testing.assert_allclose(ours.error, m.error, rtol=1e-9, atol=1e-9)
    _assert_stats(ours.stats, m.get_all_statistics(), atol=1e-9)


# ------------------------------------------------------------------------------------------ evaluate
@EXAMPLES
@given(seed=seeds, n=lengths, metric=st.sampled_from(["ape", "rpe"]), relation=st.sampled_from(["trans", "angle_deg"]),
       alignment=st.sampled_from(["none", "se3", "sim3", "origin"]), sync=st.sampled_from(sorted(SYNC)),
       offset=st.sampled_from([0.0, 0.5]), delta=st.sampled_from([(2, "f"), (0.3, "m")]))
def test_evaluate_equals_the_evo_ape_and_evo_rpe_pipeline(seed, n, metric, relation, alignment, sync, offset, delta):
    """What ``uamtool metrics ape|rpe`` computes is what ``evo_ape|evo_rpe`` computes with the same options."""
    if sync == "interpolate":
        offset = 0.0  # see test_interpolated_association_with_a_time_offset_resamples_as_evo
    ref, est = _case(seed, n, sim3=alignment == "sim3", offset=offset)
    kwargs = dict(metric=metric, relation=relation, alignment=alignment, max_diff=MAX_DIFF, offset=offset, sync=sync,
                  delta=delta[0], delta_unit=delta[1])
    try:
        theirs = evo_pipeline(ref, est, **kwargs)
    except evo_filters.FilterException:
        with pytest.raises(TrajectoryError, match="produced no pose pairs"):
            evaluate(ref, est, **kwargs)
        return
    ours, _ = evaluate(ref, est, **kwargs)
    _assert_stats(ours.stats, theirs.get_all_statistics(), rtol=1e-8, atol=1e-9)


def test_sim3_alignment_matters_and_evo_agrees_on_how_much():
    """A scaled estimate: the rigid alignment leaves metres of error, the similarity removes all but the noise."""
    ref, est = _case(7, 80, sim3=True, sigma_p=1e-3)
    rigid, _ = evaluate(ref, est, alignment="se3", max_diff=MAX_DIFF)
    similar, al = evaluate(ref, est, alignment="sim3", max_diff=MAX_DIFF)
    assert similar.stats["rmse"] < 0.01 < rigid.stats["rmse"]
    for ours, method in ((rigid, "se3"), (similar, "sim3")):
        _assert_stats(ours.stats, evo_pipeline(ref, est, alignment=method, max_diff=MAX_DIFF).get_all_statistics())


# ------------------------------------------------------------------------------------------ files
@settings(max_examples=15, deadline=None)
@given(seed=seeds, n=st.integers(2, 60))
def test_tum_files_read_the_same_in_evo_and_uamtool_both_ways(tmp_path_factory, seed, n):
    """A TUM file written by evo reads the same in uamtool, and one written by uamtool the same in evo."""
    folder = tmp_path_factory.mktemp("tum")
    traj = random_path(np.random.default_rng(seed), n)
    file_interface.write_tum_trajectory_file(str(folder / "evo.tum"), to_evo(traj))
    ours = read_tum(folder / "evo.tum")
    theirs = file_interface.read_tum_trajectory_file(str(folder / "evo.tum"))
    np.testing.assert_array_equal(ours.stamps, theirs.timestamps)
    np.testing.assert_allclose(ours.matrices, matrices(theirs), atol=1e-12)
    write_tum(folder / "uamtool.tum", traj)
    back = file_interface.read_tum_trajectory_file(str(folder / "uamtool.tum"))
    np.testing.assert_allclose(back.timestamps, traj.stamps, rtol=0, atol=1e-9)
    np.testing.assert_allclose(matrices(back), traj.matrices, atol=1e-8)
    np.testing.assert_allclose(read_tum(folder / "uamtool.tum").matrices, matrices(back), atol=1e-12)


def test_kitti_files_written_by_evo_read_the_same_in_uamtool(tmp_path):
    traj = random_path(np.random.default_rng(3), 40)
    file_interface.write_kitti_poses_file(str(tmp_path / "poses.txt"), PosePath3D(poses_se3=list(traj.matrices)))
    theirs = file_interface.read_kitti_poses_file(str(tmp_path / "poses.txt"))
    ours = read_kitti(tmp_path / "poses.txt")
    assert not ours.has_stamps and len(ours) == theirs.num_poses
    np.testing.assert_allclose(ours.matrices, matrices(theirs), atol=1e-12)
    # without stamps the poses pair by index, as evo's PosePath3D metrics do
    noisy = copy.deepcopy(theirs)
    noisy.scale(1.01)
    m = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    m.process_data((theirs, noisy))
    file_interface.write_kitti_poses_file(str(tmp_path / "noisy.txt"), noisy)
    res, _ = evaluate(ours, read_kitti(tmp_path / "noisy.txt"))
    _assert_stats(res.stats, m.get_all_statistics())
