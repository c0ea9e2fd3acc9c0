"""Small PnP kernels of the object pose estimator: contour mid-points, hypotheses, scoring, refinement.

All in the normalised image plane (``K = I``, undistorted), for the handful of points of a few
markers per frame. Each kernel is written once, in scalar loops, and compiled by numba
(``cache=True``; the interpreted original is each function's ``.py_func``, and
``NUMBA_DISABLE_JIT=1`` runs them as written); the functions without a leading underscore are
the Python-facing entry points.

- :func:`contours_and_poses`: every marker's four corners, the images of its edge mid-points
  through the square-to-quad homography (exact under perspective) and both IPPE-square poses
  (OpenCV's ``SOLVEPNP_IPPE_SQUARE``, written out); :func:`marker_contour_and_poses` for one
  marker, :func:`contour_image_points` the points only.
- :func:`score_poses`: reprojection errors of every contour point for several poses at once, and
  the marker-level consensus of :func:`uamtool.vision.pose.estimate_object_pose`.
- :func:`refine_pose`: Gauss-Newton on the squared reprojection error (the cost OpenCV's
  ``solvePnPRefineLM`` minimises), run to convergence; ``None`` when it does not converge, so that
  the caller can fall back to Levenberg-Marquardt.

All compiled code of the estimator sits in this one file because numba invalidates a cache only
when its own source file changes (a fresh clone compiles it once, a few seconds, on the first
frame). ``tests/vision/test_fast_path.py`` checks the kernels against OpenCV (``solvePnPGeneric``
with IPPE-square, ``solvePnPRefineLM``, ``projectPoints``, ``Rodrigues``) and exact projections.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from uamtool.geometry import Array

__all__ = ["contour_image_points", "contours_and_poses", "marker_contour_and_poses", "refine_pose", "score_poses"]

#: the pose [R | t] a marker without IPPE solutions contributes to the hypotheses' batch: every
#: point behind the camera (so it scores no inlier)
BEHIND = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0]])


def contour_image_points(corners_norm: Array) -> tuple[list[float], list[float]]:
    """The 8 image contour points of one marker, as ``(xs, ys)``.

    Corners TL, TR, BR, BL, then the images of the top, right, bottom and left edge mid-points
    under the homography mapping the marker square onto the quad, exact under perspective.
    A degenerate quad (three corners on a line) gives NaN mid-points, which then count as outliers.

    Args:
        corners_norm: ``(4, 2)`` corners in the normalised image plane.
    """
    xs, ys, _ = marker_contour_and_poses(np.asarray(corners_norm, dtype=float).tolist(), 1.0, poses=False)
    return xs, ys


def marker_contour_and_poses(c: list[list[float]], half: float, *, poses: bool = True
                             ) -> tuple[list[float], list[float], list[float] | None]:
    """A marker's 8 image contour points and both IPPE-square poses ``T_cam_marker``.

    One marker of :func:`contours_and_poses` (see there).

    Args:
        c: corners ``[[x, y] x 4]`` in the normalised image plane, TL, TR, BR, BL, of a marker
            whose corners are ``(-half, half), (half, half), (half, -half), (-half, -half)``.
        half: half the marker side (m).
        poses: also compute the poses.

    Returns:
        ``(xs, ys, A)``: the contour points, and ``A`` the two poses ``[R | t]`` row-major (24
        values, the two IPPE solutions in no particular order), or None when the quad is
        degenerate (three corners on a line: NaN mid-points; diagonals nearly parallel, where
        OpenCV finds no solution either) or ``poses`` is False.
    """
    img = np.empty((2, 8))
    A = np.empty((2, 3, 4))
    n = _marker_contour_and_poses(np.asarray(c, dtype=float).reshape(4, 2), float(half), poses, img, 0, 8, A, 0)
    xs, ys = img.tolist()
    return xs, ys, A.reshape(24).tolist() if n else None


def contours_and_poses(corners_norm: Array, halves: Array, npm: int) -> tuple[Array, Array, list[int]]:
    """Every marker's image contour points and both IPPE-square poses ``T_cam_marker``.

    The contour points are the corners TL, TR, BR, BL and the images of the top, right, bottom
    and left edge mid-points through the square's homography ``H`` (exact under perspective).
    The poses are IPPE's (Collins & Bartoli 2014; the algorithm of OpenCV's
    ``SOLVEPNP_IPPE_SQUARE``): from the Jacobian ``J`` of ``H`` at the marker centre and the
    centre's image ``(p, q)``, the two rotations whose first two columns map to ``J`` up to scale
    (the planar ambiguity), and for each the translation that minimises the algebraic error
    of the four corners.

    Args:
        corners_norm: ``(M, 4, 2)`` corners TL, TR, BR, BL in the normalised image plane.
        halves: ``(M,)`` half the side of each marker (m).
        npm: contour points kept per marker: 8, or 4 (the corners only).

    Returns:
        ``(img_t, A, n_sols)``: ``(2, M npm)`` the image points, marker after marker; ``(2 M, 3, 4)``
        the poses ``[R | t]``, rows ``2 k`` and ``2 k + 1`` marker ``k``'s two solutions (in no
        particular order; :data:`BEHIND` twice for a marker without: a degenerate quad, see
        :func:`marker_contour_and_poses`); per marker its number of solutions, 2 or 0.
    """
    corners = np.ascontiguousarray(corners_norm, dtype=float).reshape(-1, 4, 2)
    M = corners.shape[0]
    img = np.empty((2, M * npm))
    A = np.empty((2 * M, 3, 4))
    n_sols = np.empty(M, dtype=np.int64)
    _contours_and_poses(corners, np.ascontiguousarray(halves, dtype=float), npm, img, A, n_sols)
    return img, A, n_sols.tolist()


@njit(cache=True)
def _contours_and_poses(corners: Array, halves: Array, npm: int, img: Array, A: Array, n_sols: Array) -> None:
    """:func:`contours_and_poses` into its preallocated outputs."""
    for k in range(corners.shape[0]):
        n = _marker_contour_and_poses(corners[k], halves[k], True, img, k * npm, npm, A, 2 * k)
        n_sols[k] = n
        if n == 0:
            A[2 * k] = BEHIND
            A[2 * k + 1] = BEHIND


@njit(cache=True, error_model="numpy")
def _marker_contour_and_poses(c: Array, half: float, poses: bool, img: Array, col: int, npm: int, A: Array,
                              row: int) -> int:
    """One marker of :func:`contours_and_poses`: its first ``npm`` (8 or 4) contour points into
    ``img[:, col:col + npm]`` and, with ``poses``, its two poses into ``A[row]``, ``A[row + 1]``;
    returns the number of poses (2, or 0 for a degenerate quad or without ``poses``). Divisions by
    zero give infinities here (numba's numpy error model), which the last test turns into 0 poses."""
    x0, y0, x1, y1, x2, y2, x3, y3 = c[0, 0], c[0, 1], c[1, 0], c[1, 1], c[2, 0], c[2, 1], c[3, 0], c[3, 1]
    # Heckbert's closed form of the homography taking the unit square (0, 0), (1, 0), (1, 1), (0, 1)
    # onto the quad (TL, TR, BR, BL): x = (a u + b v + x0) / w, y = (d u + e v + y0) / w, w = g u + h v + 1
    dx1, dx2, dy1, dy2 = x1 - x2, x3 - x2, y1 - y2, y3 - y2
    sx, sy = x0 - x1 + x2 - x3, y0 - y1 + y2 - y3
    den = dx1 * dy2 - dx2 * dy1
    xs = (x0, x1, x2, x3)
    ys = (y0, y1, y2, y3)
    for i in range(min(npm, 4)):
        img[0, col + i], img[1, col + i] = xs[i], ys[i]
    if den == 0.0:  # three corners on a line: no mid-points, no poses
        for i in range(4, npm):
            img[0, col + i], img[1, col + i] = math.nan, math.nan
        return 0
    g = (sx * dy2 - dx2 * sy) / den
    h = (dx1 * sy - sx * dy1) / den
    a, b, d, e = x1 - x0 + g * x1, x3 - x0 + h * x3, y1 - y0 + g * y1, y3 - y0 + h * y3
    if npm == 8:  # (u, v) = (1/2, 0) top, (1, 1/2) right, (1/2, 1) bottom, (0, 1/2) left
        wt, wr, wb, wl = 1.0 + 0.5 * g, 1.0 + g + 0.5 * h, 1.0 + 0.5 * g + h, 1.0 + 0.5 * h
        img[0, col + 4], img[1, col + 4] = (0.5 * a + x0) / wt, (0.5 * d + y0) / wt
        img[0, col + 5], img[1, col + 5] = (a + 0.5 * b + x0) / wr, (d + 0.5 * e + y0) / wr
        img[0, col + 6], img[1, col + 6] = (0.5 * a + b + x0) / wb, (0.5 * d + e + y0) / wb
        img[0, col + 7], img[1, col + 7] = (0.5 * b + x0) / wl, (0.5 * e + y0) / wl
    # OpenCV gives no solution when the quad's diagonals are nearly parallel (its square homography's
    # determinant, half the side times the diagonals' cross product, below 1e-9): nor does this
    if not poses or abs(half * ((x0 - x2) * (y1 - y3) - (y0 - y2) * (x1 - x3))) < 1e-9:
        return 0
    # H in marker-plane coordinates (X, Y) = (half (2u - 1), half (1 - 2v)), scaled to H22 = 1: the
    # centre's image (p, q) and the Jacobian J of the homography there.
    w0 = 1.0 + 0.5 * (g + h)
    p, q = (0.5 * (a + b) + x0) / w0, (0.5 * (d + e) + y0) / w0
    k = 0.5 / (half * w0)
    h00, h01, h10, h11, h20, h21 = a * k, -b * k, d * k, -e * k, g * k, -h * k
    j00, j01, j10, j11 = h00 - h20 * p, h01 - h21 * p, h10 - h20 * q, h11 - h21 * q
    # Rv: the rotation taking the z axis onto the centre's ray (p, q, 1) (OpenCV's rotateVec2ZAxis, transposed)
    nv = 1.0 / math.sqrt(p * p + q * q + 1.0)
    ax, ay, az = p * nv, q * nv, nv
    dd = 1.0 / (1.0 + az)
    rv00, rv01, rv02 = 1.0 - ax * ax * dd, -ax * ay * dd, ax
    rv10, rv11, rv12 = rv01, 1.0 - ay * ay * dd, ay
    rv20, rv21, rv22 = -ax, -ay, 1.0 - (ax * ax + ay * ay) * dd
    b00, b01, b10, b11 = rv00 - p * rv20, rv01 - p * rv21, rv10 - q * rv20, rv11 - q * rv21
    dtinv = 1.0 / (b00 * b11 - b01 * b10)
    bi00, bi01, bi10, bi11 = dtinv * b11, -dtinv * b01, -dtinv * b10, dtinv * b00
    a00, a01 = bi00 * j00 + bi01 * j10, bi00 * j01 + bi01 * j11
    a10, a11 = bi10 * j00 + bi11 * j10, bi10 * j01 + bi11 * j11
    ata00, ata01, ata11 = a00 * a00 + a01 * a01, a00 * a10 + a01 * a11, a10 * a10 + a11 * a11
    gamma = math.sqrt(0.5 * (ata00 + ata11 + math.sqrt((ata00 - ata11) ** 2 + 4.0 * ata01 * ata01)))
    r00, r01, r10, r11 = a00 / gamma, a01 / gamma, a10 / gamma, a11 / gamma
    c0 = math.sqrt(max(1.0 - r00 * r00 - r10 * r10, 0.0))
    c1 = math.sqrt(max(1.0 - r01 * r01 - r11 * r11, 0.0))
    if -r00 * r01 - r10 * r11 < 0:
        c1 = -c1
    m22 = r00 * r11 - r01 * r10
    # the translation of each rotation: least squares of the corners' algebraic error, t = (A^T A)^-1 A^T b
    # with A^T A = [[4, 0, -Su], [0, 4, -Sv], [-Su, -Sv, S(u^2 + v^2)]] shared by both
    su, sv = x0 + x1 + x2 + x3, y0 + y1 + y2 + y3
    srho = x0 * x0 + x1 * x1 + x2 * x2 + x3 * x3 + y0 * y0 + y1 * y1 + y2 * y2 + y3 * y3
    # sums of image coordinate times corner coordinate (corner X = half (-1, 1, 1, -1), Y = half (1, 1, -1, -1))
    sux, suy = half * (-x0 + x1 + x2 - x3), half * (x0 + x1 - x2 - x3)
    svx, svy = half * (-y0 + y1 + y2 - y3), half * (y0 + y1 - y2 - y3)
    r0, r1, r2, r3 = x0 * x0 + y0 * y0, x1 * x1 + y1 * y1, x2 * x2 + y2 * y2, x3 * x3 + y3 * y3
    srx, sry = half * (-r0 + r1 + r2 - r3), half * (r0 + r1 - r2 - r3)
    det_inv = 1.0 / (16.0 * srho - 4.0 * su * su - 4.0 * sv * sv)
    s00, s01, s02 = 4.0 * srho - sv * sv, su * sv, 4.0 * su
    s11, s12, s22 = 4.0 * srho - su * su, 4.0 * sv, 16.0
    # R = Rv M with M's columns (r00, r10, +-c0), (r01, r11, +-c1), (+-k02, +-k12, m22) (the cross product
    # of the first two): R = S +- V in the first two columns, W +- U in the third
    k02, k12 = c1 * r10 - c0 * r11, c0 * r01 - c1 * r00
    S00, S01 = r00 * rv00 + r10 * rv01, r01 * rv00 + r11 * rv01
    S10, S11 = r00 * rv10 + r10 * rv11, r01 * rv10 + r11 * rv11
    S20, S21 = r00 * rv20 + r10 * rv21, r01 * rv20 + r11 * rv21
    V00, V01, V10, V11, V20, V21 = c0 * rv02, c1 * rv02, c0 * rv12, c1 * rv12, c0 * rv22, c1 * rv22
    U0, U1, U2 = k02 * rv00 + k12 * rv01, k02 * rv10 + k12 * rv11, k02 * rv20 + k12 * rv21
    W0, W1, W2 = m22 * rv02, m22 * rv12, m22 * rv22
    # A^T b is linear in R, so t = tS +- tV
    b0, b1 = S20 * sux + S21 * suy, S20 * svx + S21 * svy
    b2 = S00 * sux + S01 * suy + S10 * svx + S11 * svy - S20 * srx - S21 * sry
    d0, d1 = V20 * sux + V21 * suy, V20 * svx + V21 * svy
    d2 = V00 * sux + V01 * suy + V10 * svx + V11 * svy - V20 * srx - V21 * sry
    tSx = det_inv * (s00 * b0 + s01 * b1 + s02 * b2)
    tSy = det_inv * (s01 * b0 + s11 * b1 + s12 * b2)
    tSz = det_inv * (s02 * b0 + s12 * b1 + s22 * b2)
    tVx = det_inv * (s00 * d0 + s01 * d1 + s02 * d2)
    tVy = det_inv * (s01 * d0 + s11 * d1 + s12 * d2)
    tVz = det_inv * (s02 * d0 + s12 * d1 + s22 * d2)
    P = A[row]
    P[0, 0], P[0, 1], P[0, 2], P[0, 3] = S00 + V00, S01 + V01, W0 + U0, tSx + tVx
    P[1, 0], P[1, 1], P[1, 2], P[1, 3] = S10 + V10, S11 + V11, W1 + U1, tSy + tVy
    P[2, 0], P[2, 1], P[2, 2], P[2, 3] = S20 + V20, S21 + V21, W2 + U2, tSz + tVz
    P = A[row + 1]
    P[0, 0], P[0, 1], P[0, 2], P[0, 3] = S00 - V00, S01 - V01, W0 - U0, tSx - tVx
    P[1, 0], P[1, 1], P[1, 2], P[1, 3] = S10 - V10, S11 - V11, W1 - U1, tSy - tVy
    P[2, 0], P[2, 1], P[2, 2], P[2, 3] = S20 - V20, S21 - V21, W2 - U2, tSz - tVz
    for i in range(2):  # a degenerate homography the test above let through (a division by zero)
        for j in range(3):
            for m in range(4):
                if not math.isfinite(A[row + i, j, m]):
                    return 0
    return 2


def score_poses(A: Array, X: Array, img_t: Array, n_markers: int, npm: int, th: float
                ) -> tuple[list[int], list[float], list[tuple[bool, ...]], Array, Array]:
    """Reprojection errors and marker-level consensus of ``H`` poses at once.

    Pose ``h`` maps the points ``X[h // (H // len(X))]`` into the camera frame: one set of points
    for every pose (``X`` of length 1), or one per group of consecutive poses (a marker's two IPPE
    poses ``T_cam_marker`` and the contour points in that marker's frame). A marker is an inlier as a
    whole when all its ``npm`` points are in front of the camera and reproject within ``th`` (its
    mid-points are derived from its corners). The truncated cost is the sum of the inliers'
    squared errors plus ``th**2`` for every other point.

    Args:
        A: ``(H, 3, 4)`` the poses ``[R | t]``.
        X: ``(G, 4, N)`` homogeneous points, ``G`` dividing ``H``, marker after marker.
        img_t: ``(2, N)`` their image points (normalised plane).
        n_markers, npm: ``N = n_markers * npm``.
        th: inlier threshold (normalised units).

    Returns:
        ``(n, cost, good, r2, front)``: per pose the inlier points, the truncated cost and which
        markers are inliers; ``r2 (H, N)`` the squared errors (NaN behind the camera) and
        ``front (H, N)`` which points are in front of the camera.
    """
    H, N = A.shape[0], X.shape[2]
    if H % X.shape[0]:
        raise ValueError(f"score_poses: {H} poses do not split into {X.shape[0]} groups of points")
    n = np.empty(H, dtype=np.int64)
    cost = np.empty(H)
    good = np.empty((H, n_markers), dtype=np.bool_)
    r2 = np.empty((H, N))
    front = np.empty((H, N), dtype=np.bool_)
    _score_poses(np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(X, dtype=float),
                 np.ascontiguousarray(img_t, dtype=float), npm, th, n, cost, good, r2, front)
    return n.tolist(), cost.tolist(), [tuple(g) for g in good.tolist()], r2, front


@njit(cache=True, error_model="numpy")
def _score_poses(A: Array, X: Array, img_t: Array, npm: int, th: float, n: Array, cost: Array, good: Array,
                 r2: Array, front: Array) -> None:
    """:func:`score_poses` into its preallocated outputs."""
    H, N = A.shape[0], X.shape[2]
    per = H // X.shape[0]
    th2 = th * th
    for h in range(H):
        Ah, Xh = A[h], X[h // per]
        n_in = 0
        c = 0.0
        for k in range(N // npm):
            worst = 0.0
            s = 0.0
            for i in range(k * npm, (k + 1) * npm):
                x, y, z, w = Xh[0, i], Xh[1, i], Xh[2, i], Xh[3, i]
                pz = Ah[2, 0] * x + Ah[2, 1] * y + Ah[2, 2] * z + Ah[2, 3] * w
                f = pz > 1e-9
                front[h, i] = f
                if f:
                    px = Ah[0, 0] * x + Ah[0, 1] * y + Ah[0, 2] * z + Ah[0, 3] * w
                    py = Ah[1, 0] * x + Ah[1, 1] * y + Ah[1, 2] * z + Ah[1, 3] * w
                    dx, dy = px / pz - img_t[0, i], py / pz - img_t[1, i]
                    e = dx * dx + dy * dy
                else:
                    e = math.nan
                r2[h, i] = e
                s += e
                if not e <= worst:  # also NaN: behind the camera, or a NaN mid-point
                    worst = e
            g = worst < th2  # NaN is not < th2
            good[h, k] = g
            if g:
                n_in += npm
                c += s
        n[h] = n_in
        cost[h] = c + (N - n_in) * th2


def refine_pose(obj_h: Array, img_t: Array, A: Array, *, tol: float = 1e-7,
                max_iter: int = 20) -> tuple[Array, Array] | None:
    """Least-squares pose on the normalised reprojection error, by Gauss-Newton from ``A``.

    Minimises ``sum_i ||s_i - pi(R p_i + t)||^2`` with ``pi(x, y, z) = (x/z, y/z)``, the cost of
    OpenCV's ``solvePnPRefineLM``. The update is left-multiplicative, ``R <- exp([w]x) R``,
    ``t <- exp([w]x) t + dt``, with the image Jacobian of a point ``(x, y) = pi(p)``, ``a = 1/z``:
    ``dx = [a, 0, -a x, -x y, 1 + x^2, -y] (dt, w)`` and ``dy = [0, a, -a y, -(1 + y^2), x y, x] (dt, w)``;
    the step solves the normal equations ``J^T J (dt, w) = J^T e`` (Cholesky), and a step that
    increases the cost is halved until it does not. Gauss-Newton converges linearly near a minimum
    with residuals, at a rate ``rho`` of about ``s_k / s_(k-1)`` (step norms), so the distance left
    after step ``s_k`` is about ``s_k rho / (1 - rho)``; it stops when that is below ``tol`` (m and
    rad), or after a step below ``1e-3 tol`` (exact data). With the default, the pose is typically
    within 1e-8 of the minimum (OpenCV's LM, 30 iterations to 1e-12, stops within ~3e-8, at times 1e-5).

    Args:
        obj_h: ``(4, N)`` homogeneous object points, ``N >= 3``.
        img_t: ``(2, N)`` their image points.
        A: ``(3, 4)`` (or ``(4, 4)``) starting pose ``[R | t]``.

    Returns:
        ``(T, r2)``: the refined pose ``(4, 4)`` and the squared reprojection errors ``(N,)``
        there (to first order in the last step); ``None`` when a step increased the cost, the system was singular, a point ended
        behind the camera or it did not converge in ``max_iter`` steps.
    """
    T = np.empty((4, 4))
    r2 = np.empty(obj_h.shape[1])
    ok = _refine_pose(np.ascontiguousarray(obj_h, dtype=float), np.ascontiguousarray(img_t, dtype=float),
                      np.ascontiguousarray(A[:3], dtype=float), tol, max_iter, T, r2)
    return (T, r2) if ok else None


@njit(cache=True, error_model="numpy")
def _rotation_exp(w: Array, R: Array) -> None:
    """``R = exp([w]x) = I + s [w]x + c1 [w]x^2``, Rodrigues' formula with ``s = sin(theta) / theta`` and
    ``c1 = (1 - cos(theta)) / theta^2 = (sin(theta / 2) / (theta / 2))^2 / 2``, ``theta = |w|`` (OpenCV's
    ``Rodrigues``; the half-angle form keeps ``c1`` accurate for small angles)."""
    theta = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if theta < 1e-150:
        s, c1 = 1.0, 0.5
    else:
        h = math.sin(0.5 * theta) / (0.5 * theta)
        s, c1 = math.sin(theta) / theta, 0.5 * h * h
    x, y, z = w[0], w[1], w[2]
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - c1 * (y * y + z * z), c1 * x * y - s * z, c1 * x * z + s * y
    R[1, 0], R[1, 1], R[1, 2] = c1 * x * y + s * z, 1.0 - c1 * (x * x + z * z), c1 * y * z - s * x
    R[2, 0], R[2, 1], R[2, 2] = c1 * x * z - s * y, c1 * y * z + s * x, 1.0 - c1 * (x * x + y * y)


@njit(cache=True, error_model="numpy")
def _cholesky_solve(G: Array, g: Array, x: Array) -> bool:
    """``x = G^-1 g`` for a symmetric positive definite ``G`` (n, n) by Cholesky, ``G = L L^T``
    (``G``'s lower triangle is overwritten by ``L``); False, as OpenCV's ``DECOMP_CHOLESKY``,
    when ``G`` is not positive definite."""
    n = G.shape[0]
    for j in range(n):
        d = G[j, j]
        for k in range(j):
            d -= G[j, k] * G[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        G[j, j] = d
        for i in range(j + 1, n):
            v = G[i, j]
            for k in range(j):
                v -= G[i, k] * G[j, k]
            G[i, j] = v / d
    for i in range(n):  # L y = g
        v = g[i]
        for k in range(i):
            v -= G[i, k] * x[k]
        x[i] = v / G[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        v = x[i]
        for k in range(i + 1, n):
            v -= G[k, i] * x[k]
        x[i] = v / G[i, i]
    return True


@njit(cache=True, error_model="numpy")
def _refine_pose(obj_h: Array, img_t: Array, A0: Array, tol: float, max_iter: int, T: Array, r2: Array) -> bool:
    """:func:`refine_pose` into ``T`` (4, 4) and ``r2`` (N,); False where it returns None (a point at
    ``z = 0`` gives an infinite cost here, numba's numpy error model, and the step is halved)."""
    n = obj_h.shape[1]
    A = A0.copy()  # the pose being evaluated
    A_prev = A0.copy()  # the last accepted one
    J = np.empty((6, 2 * n))  # the image Jacobian at the accepted pose, x-rows then y-rows
    e = np.empty(2 * n)  # the residuals there
    G = np.empty((6, 6))
    g = np.empty(6)
    step = np.zeros(6)  # (dt, w)
    Rw = np.empty((3, 3))
    z_min = math.inf
    cost_prev = math.inf
    s_prev = 0.0  # no estimate of the distance left before the second step
    halvings = slow = 0
    for _ in range(max_iter):
        # the cost at A, and (kept only if A is accepted) its Jacobian and residuals
        cost = 0.0
        zm = math.inf
        for i in range(n):
            X, Y, Z = obj_h[0, i], obj_h[1, i], obj_h[2, i]
            px = A[0, 0] * X + A[0, 1] * Y + A[0, 2] * Z + A[0, 3]
            py = A[1, 0] * X + A[1, 1] * Y + A[1, 2] * Z + A[1, 3]
            pz = A[2, 0] * X + A[2, 1] * Y + A[2, 2] * Z + A[2, 3]
            zm = min(zm, pz)
            iz = 1.0 / pz
            x, y = px * iz, py * iz
            ex, ey = img_t[0, i] - x, img_t[1, i] - y
            cost += ex * ex + ey * ey
            e[i], e[n + i] = ex, ey
            J[0, i], J[1, i], J[2, i], J[3, i], J[4, i], J[5, i] = iz, 0.0, -x * iz, -x * y, 1.0 + x * x, -y
            J[0, n + i], J[1, n + i], J[2, n + i] = 0.0, iz, -y * iz
            J[3, n + i], J[4, n + i], J[5, n + i] = -(1.0 + y * y), x * y, x
        if not cost <= cost_prev * (1.0 + 1e-9) + 1e-24:  # also NaN (a point at z = 0)
            # the step overshot: halve it (a damped Gauss-Newton step), at most 8 times
            if halvings == 8:
                return False
            halvings += 1
            for j in range(6):
                step[j] *= 0.5
            _apply_step(step, A_prev, Rw, A)
            continue
        halvings = 0
        cost_prev = cost
        z_min = zm
        A_prev[:, :] = A
        # the normal equations J^T J step = J^T e
        for a in range(6):
            for b in range(a + 1):
                v = 0.0
                for i in range(2 * n):
                    v += J[a, i] * J[b, i]
                G[a, b] = G[b, a] = v
            v = 0.0
            for i in range(2 * n):
                v += J[a, i] * e[i]
            g[a] = v
        if not _cholesky_solve(G, g, step):
            return False
        _apply_step(step, A_prev, Rw, A)
        s = 0.0
        for j in range(6):
            s += step[j] * step[j]
        s = math.sqrt(s)
        rate = s / s_prev if s_prev > 0.0 else 1.0
        if (rate < 0.5 and s * rate < tol * (1.0 - rate)) or s < 1e-3 * tol:
            if not z_min > 1e-9:
                return False
            # the residuals after this last, small step, to first order: e - J step (the error,
            # O(|step|^2), is below 1e-10 px here)
            for i in range(n):
                ex, ey = e[i], e[n + i]
                for j in range(6):
                    ex -= J[j, i] * step[j]
                    ey -= J[j, n + i] * step[j]
                r2[i] = ex * ex + ey * ey
            T[:3] = A
            T[3, 0], T[3, 1], T[3, 2], T[3, 3] = 0.0, 0.0, 0.0, 1.0
            return True
        slow = slow + 1 if rate > 0.8 else 0
        if slow == 3:  # not converging (residual curvature beats the information: LM's case)
            return False
        s_prev = s
    return False


@njit(cache=True)
def _apply_step(step: Array, A_prev: Array, Rw: Array, A: Array) -> None:
    """``A = exp([w]x) A_prev`` with its translation column then ``+ dt``: the update of :func:`refine_pose`."""
    _rotation_exp(step[3:], Rw)
    for r in range(3):
        for c in range(4):
            A[r, c] = Rw[r, 0] * A_prev[0, c] + Rw[r, 1] * A_prev[1, c] + Rw[r, 2] * A_prev[2, c]
        A[r, 3] += step[r]
