"""The compiled kernels of the pose estimator (uamtool.vision.pnp) against OpenCV, numpy and their own
interpreted source.

Each kernel is one Python function compiled by numba; ``.py_func`` is that same source run by the
interpreter, so the compiled and interpreted runs must agree. The oracles: ``cv2.Rodrigues`` for the
rotation update, ``np.linalg.solve`` and ``cv2.solve(DECOMP_CHOLESKY)`` for the normal equations,
``cv2.projectPoints`` (K = I) for the reprojection errors, and the per-marker entry point for the batch.
"""

from __future__ import annotations

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool.geometry import make_transform, rpy_to_matrix
from uamtool.vision.object_model import marker_contour_points
from uamtool.vision.pnp import (_cholesky_solve, _refine_pose, _rotation_exp, contours_and_poses,
                                marker_contour_and_poses, refine_pose, score_poses)

from .helpers import CAMERA, PLATE, facing_pose

seeds = st.integers(0, 2**32 - 1)


@settings(max_examples=300, deadline=None)
@given(seeds, st.sampled_from([1e-12, 1e-8, 1e-4, 1e-2, 0.5, 2.0, 3.1]))
def test_rotation_update_is_opencvs_rodrigues(seed, angle):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    w = angle * axis / np.linalg.norm(axis)
    R = np.empty((3, 3))
    _rotation_exp(w, R)
    np.testing.assert_allclose(R, cv2.Rodrigues(w)[0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(R @ R.T, np.eye(3), rtol=0, atol=1e-14)
    R0 = np.empty((3, 3))
    _rotation_exp(np.zeros(3), R0)
    np.testing.assert_array_equal(R0, np.eye(3))


@settings(max_examples=200, deadline=None)
@given(seeds, st.integers(1, 7))
def test_cholesky_solve_is_numpys_solve_and_refuses_what_opencv_refuses(seed, n):
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(n, n + 2))
    G = B @ B.T + 1e-3 * np.eye(n)
    g = rng.normal(size=n)
    x = np.empty(n)
    assert _cholesky_solve(G.copy(), g, x)
    np.testing.assert_allclose(x, np.linalg.solve(G, g), rtol=1e-9, atol=1e-9 * np.abs(x).max())
    # one eigenvalue turned negative: not positive definite, refused (as OpenCV's Cholesky refuses it;
    # OpenCV solves matrices up to 3x3 by determinants whatever the method, so it is the oracle from 4x4)
    lam, V = np.linalg.eigh(G)
    D = G - (lam[0] + 1.0) * np.outer(V[:, 0], V[:, 0])
    if n >= 4:
        assert not cv2.solve(D, g.reshape(-1, 1), flags=cv2.DECOMP_CHOLESKY)[0]
    assert not _cholesky_solve(D.copy(), g, x)


@settings(max_examples=100, deadline=None)
@given(seeds, st.integers(1, 4), st.sampled_from([4, 8]), st.booleans())
def test_scores_are_opencvs_reprojection_errors_and_the_marker_consensus(seed, n_markers, npm, behind):
    rng = np.random.default_rng(seed)
    obj = rng.uniform(-0.2, 0.2, (n_markers * npm, 3))
    img = rng.uniform(-0.3, 0.3, (n_markers * npm, 2))
    poses = [make_transform(rpy_to_matrix(rng.normal(0, 0.2, 3)), [*rng.uniform(-0.1, 0.1, 2), rng.uniform(0.5, 2)])
             for _ in range(3)]
    if behind:  # one point of the first marker behind the camera
        poses[0][2, 3] = -obj[0] @ poses[0][2, :3] - 0.01
    P = np.stack([T[:3, :3] @ obj.T + T[:3, 3:] for T in poses])
    th = 0.05
    obj_h = np.vstack([obj.T, np.ones(len(obj))])
    n, cost, good, r2, front = score_poses(np.stack(poses)[:, :3], obj_h[None], img.T.copy(), n_markers, npm, th)
    # one set of points per pose: the same scores
    per_pose = score_poses(np.stack(poses)[:, :3], np.stack([obj_h] * 3), img.T.copy(), n_markers, npm, th)
    assert per_pose[:3] == (n, cost, good)
    np.testing.assert_array_equal(per_pose[3], r2)
    for h, T in enumerate(poses):
        infront = P[h, 2] > 1e-9
        proj = cv2.projectPoints(obj, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], np.eye(3), None)[0].reshape(-1, 2)
        e2 = ((proj - img) ** 2).sum(axis=1)
        np.testing.assert_array_equal(front[h], infront)
        np.testing.assert_allclose(r2[h][infront], e2[infront], rtol=1e-9, atol=1e-15)
        assert np.isnan(r2[h][~infront]).all()
        g = tuple(bool(infront[k * npm:(k + 1) * npm].all() and e2[k * npm:(k + 1) * npm].max() < th * th)
                  for k in range(n_markers))
        assert good[h] == g and n[h] == npm * sum(g)
        in_pts = np.repeat(np.array(g), npm)
        assert np.isclose(cost[h], e2[in_pts].sum() + (len(e2) - in_pts.sum()) * th * th, rtol=1e-12, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(seeds, st.sampled_from([4, 8]))
def test_the_batch_of_markers_is_each_marker_alone(seed, npm):
    rng = np.random.default_rng(seed)
    sizes = rng.uniform(0.03, 0.2, 3)
    corners = []
    for s in sizes:
        T = facing_pose(rng, rng.uniform(0.3, 2.0), 40, 0.2)
        p = marker_contour_points(s)[:4] @ T[:3, :3].T + T[:3, 3]
        corners.append(p[:, :2] / p[:, 2:] + rng.normal(0, 1e-3, (4, 2)))
    corners[1][2] = corners[1][1]  # a corner twice (three corners on a line): no poses, NaN mid-points
    img, A, n_sols = contours_and_poses(np.array(corners), sizes / 2, npm)
    for k, (c, s) in enumerate(zip(corners, sizes)):
        xs, ys, flat = marker_contour_and_poses(c.tolist(), s / 2)
        np.testing.assert_array_equal(img[:, k * npm:(k + 1) * npm], np.array([xs, ys])[:, :npm])
        assert n_sols[k] == (0 if flat is None else 2)
        if flat is not None:
            np.testing.assert_array_equal(A[2 * k:2 * k + 2].reshape(24), flat)
        else:  # every point behind the camera
            assert (A[2 * k:2 * k + 2, 2, 3] < 0).all()
    assert n_sols[1] == 0 and (npm == 4 or np.isnan(img[:, npm + 4:2 * npm]).all())


@settings(max_examples=40, deadline=None)
@given(seeds, st.floats(0.4, 2.5), st.floats(0.0, 2.0), st.floats(0.0, 0.05))
def test_compiled_refinement_is_its_interpreted_source(seed, distance, noise_px, start_error):
    """The plate's four markers, noisy, from a perturbed start: compiled and interpreted Gauss-Newton agree."""
    rng = np.random.default_rng(seed)
    obj_h = PLATE.packed.object_points(tuple(range(len(PLATE.ids))), 8)[0]
    A_true = facing_pose(rng, distance, 50, 0.2)[:3]
    P = A_true @ obj_h
    img = P[:2] / P[2] + rng.normal(0.0, noise_px / CAMERA.fx, P[:2].shape)
    w = rng.normal(0.0, start_error, 3)
    R_start = np.empty((3, 3))
    _rotation_exp(w, R_start)
    start = R_start @ A_true + np.hstack([np.zeros((3, 3)), rng.normal(0.0, start_error, (3, 1))])
    res = refine_pose(obj_h, img, start)
    T_py, r2_py = np.empty((4, 4)), np.empty(obj_h.shape[1])
    ok_py = _refine_pose.py_func(obj_h, img, start, 1e-7, 20, T_py, r2_py)
    assert ok_py == (res is not None)
    if res is not None:
        np.testing.assert_allclose(res[0], T_py, rtol=0, atol=1e-12)
        np.testing.assert_allclose(res[1], r2_py, rtol=1e-9, atol=1e-20)
