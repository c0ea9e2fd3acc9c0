"""Alignment and pose-error properties on random data (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from uamtool.metrics import Trajectory, align, ape, associate, rpe, umeyama
from uamtool.metrics.trajectory import matching_indices

FAST = settings(max_examples=40, deadline=None)


def _random_trajectory(rng: np.random.Generator, n: int = 30) -> Trajectory:
    R = Rotation.random(n, random_state=int(rng.integers(1 << 31))).as_matrix()
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = rng.normal(size=(n, 3)) * 2.0
    T[:, 3, 3] = 1.0
    return Trajectory.from_matrices(np.arange(n) * 0.1, T, name="gt")


def _apply_sim3(traj: Trajectory, R: np.ndarray, t: np.ndarray, s: float) -> Trajectory:
    T = traj.matrices
    T[:, :3, 3] = s * (R @ T[:, :3, 3].T).T + t
    T[:, :3, :3] = R @ T[:, :3, :3]
    return Trajectory.from_matrices(traj.stamps, T, name="est")


@FAST
@given(seed=st.integers(0, 2**31 - 1), log_scale=st.floats(-2.0, 2.0))
def test_sim3_alignment_recovers_a_random_similarity_exactly(seed, log_scale):
    """Umeyama (eqs. 40-42) inverts an exact Sim(3): the aligned APE is zero in translation and rotation."""
    rng = np.random.default_rng(seed)
    gt = _random_trajectory(rng)
    R = Rotation.random(random_state=seed).as_matrix()
    t = rng.normal(size=3) * 5.0
    s = math.exp(log_scale)
    est = _apply_sim3(gt, R, t, s)
    aligned, al = align(est, gt, "sim3")
    assert al.scale == pytest.approx(1.0 / s, rel=1e-9)
    assert np.allclose(al.R, R.T, atol=1e-9)
    assert ape(gt, aligned, "trans").stats["max"] < 1e-8 * max(1.0, s)
    assert ape(gt, aligned, "angle_deg").stats["max"] < 1e-6


@FAST
@given(seed=st.integers(0, 2**31 - 1))
def test_se3_alignment_recovers_a_random_rigid_motion_and_keeps_scale(seed):
    rng = np.random.default_rng(seed)
    gt = _random_trajectory(rng)
    R = Rotation.random(random_state=seed).as_matrix()
    est = _apply_sim3(gt, R, rng.normal(size=3), 1.0)
    aligned, al = align(est, gt, "se3")
    assert al.scale == 1.0
    assert ape(gt, aligned, "full").stats["max"] < 1e-8


@FAST
@given(seed=st.integers(0, 2**31 - 1), yaw=st.floats(-math.pi, math.pi))
def test_yaw_only_alignment_recovers_a_rotation_about_gravity(seed, yaw):
    """4-DoF alignment: yaw and translation recovered; roll/pitch of the data are not touched."""
    rng = np.random.default_rng(seed)
    gt = _random_trajectory(rng)
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    est = _apply_sim3(gt, Rz, rng.normal(size=3), 1.0)
    aligned, al = align(est, gt, "yaw")
    assert np.allclose(al.R, Rz.T, atol=1e-9)
    assert ape(gt, aligned, "trans").stats["max"] < 1e-8


def test_yaw_only_alignment_cannot_remove_a_tilt():
    """A roll of the estimate is outside the 4-DoF model: a residual error remains, unlike SE(3)."""
    rng = np.random.default_rng(3)
    gt = _random_trajectory(rng)
    est = _apply_sim3(gt, Rotation.from_euler("x", 20, degrees=True).as_matrix(), np.zeros(3), 1.0)
    assert ape(gt, align(est, gt, "yaw")[0]).stats["rmse"] > 0.1
    assert ape(gt, align(est, gt, "se3")[0]).stats["rmse"] < 1e-8


def test_origin_alignment_maps_the_first_pose_onto_the_reference():
    rng = np.random.default_rng(5)
    gt = _random_trajectory(rng)
    est = _apply_sim3(gt, Rotation.random(random_state=1).as_matrix(), np.array([1.0, 2, 3]), 1.0)
    aligned, al = align(est, gt, "origin")
    assert np.allclose(aligned.matrices[0], gt.matrices[0], atol=1e-12)
    assert al.n_used == 1


def test_first_n_alignment_uses_only_the_first_poses():
    """With --n-align k, poses after k do not influence the alignment."""
    rng = np.random.default_rng(7)
    gt = _random_trajectory(rng, 40)
    T = gt.matrices
    T[20:, :3, 3] += 5.0  # corrupt the tail
    est = Trajectory.from_matrices(gt.stamps, T)
    aligned, al = align(est, gt, "se3", n=20)
    assert al.n_used == 20
    assert ape(gt, aligned).error[:20].max() < 1e-9
    assert ape(gt, aligned).error[20:].min() > 4.0


@FAST
@given(seed=st.integers(0, 2**31 - 1))
def test_full_pose_ape_is_frobenius_norm_of_error_minus_identity(seed):
    """APE 'full' is ||P^-1 Q − I||_F and 'angle_rad' the angle of P^-1 Q (evo's definitions)."""
    rng = np.random.default_rng(seed)
    gt = _random_trajectory(rng, 5)
    est = _random_trajectory(rng, 5)
    P, Q = est.matrices, gt.matrices
    E = np.linalg.inv(P) @ Q
    full = np.linalg.norm(E - np.eye(4), axis=(1, 2))
    ang = np.arccos(np.clip((np.trace(E[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert np.allclose(ape(gt, est, "full").error, full, atol=1e-9)
    assert np.allclose(ape(gt, est, "angle_rad").error, ang, atol=1e-6)
    assert np.allclose(ape(gt, est, "angle_deg").error, np.degrees(ang), atol=1e-4)


def test_umeyama_rejects_collinear_points():
    x = np.column_stack([np.linspace(0, 1, 10), np.zeros(10), np.zeros(10)])
    with pytest.raises(Exception, match="degenerate"):
        umeyama(x, x)


def test_rpe_pairs_by_frames_are_consecutive_blocks():
    """delta = 3 frames over 10 poses: pairs (0,3), (3,6), (6,9)."""
    rng = np.random.default_rng(1)
    gt = _random_trajectory(rng, 10)
    res = rpe(gt, gt, delta=3, delta_unit="f")
    assert res.info["n_pairs"] == 3
    assert res.stats["max"] < 1e-12


def test_association_uses_nearest_stamp_within_max_diff_and_offset():
    s1 = np.array([0.0, 1.0, 2.0, 3.0])
    s2 = np.array([0.004, 0.996, 2.02, 5.0])
    i1, i2 = matching_indices(s1, s2, max_diff=0.01)
    assert i1.tolist() == [0, 1] and i2.tolist() == [0, 1]
    i1, i2 = matching_indices(s1, s2, max_diff=0.01, offset_2=-0.02)
    assert i1.tolist() == [2] and i2.tolist() == [2]


def test_interpolated_association_resamples_the_denser_trajectory():
    """Linear positions: the midpoint of a straight segment at the midpoint stamp."""
    n = 11
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n, dtype=float)
    dense = Trajectory.from_matrices(np.arange(n, dtype=float), T, name="dense")
    sparse = Trajectory.from_matrices(np.array([2.4, 5.5]), T[:2], name="sparse")
    a, b = associate(dense, sparse, max_diff=0.6, method="interpolate")
    assert np.allclose(a.positions[:, 0], [2.4, 5.5])
    assert np.allclose(a.stamps, b.stamps)
