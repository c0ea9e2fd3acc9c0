"""Small PnP kernels of the object pose estimator: contour mid-points, hypothesis scoring, refinement.

All in the normalised image plane (``K = I``, undistorted), for the handful of points of a few
markers per frame. They are written for that size: scalar math where numpy's per-call overhead
would dominate, one batched numpy expression where there are several hypotheses.

- :func:`marker_contour_and_poses`: a marker's four corners, the images of its edge mid-points
  through the square-to-quad homography (exact under perspective) and both IPPE-square poses
  (OpenCV's ``SOLVEPNP_IPPE_SQUARE``, written out); :func:`contour_image_points`: the points only.
- :func:`score_poses`: reprojection errors of every contour point for several poses at once, and
  the marker-level consensus of :func:`uamtool.vision.pose.estimate_object_pose`.
- :func:`refine_pose`: Gauss-Newton on the squared reprojection error (the cost OpenCV's
  ``solvePnPRefineLM`` minimises), run to convergence; ``None`` when it does not converge, so that
  the caller can fall back to Levenberg-Marquardt.

``tests/vision/test_fast_path.py`` checks them against OpenCV (``solvePnPGeneric`` with
IPPE-square, ``solvePnPRefineLM``, ``projectPoints``) and exact projections.
"""

from __future__ import annotations

import math
import threading

import cv2
import numpy as np

from uamtool.geometry import Array

__all__ = ["contour_image_points", "marker_contour_and_poses", "refine_pose", "score_poses"]


def _jacobian_map() -> Array:
    """``C`` with ``F = C W``: the image Jacobian rows and the residuals from products of ``V``.

    ``V = (1/z, x, y, 1, e_x, e_y)`` per point and ``W[4 a + b] = V[a] V[b]`` (``b < 4``); rows
    ``2 j`` and ``2 j + 1`` of ``F`` are the x- and y-rows of Jacobian column ``j`` of
    ``(dt, w)``, rows 12 and 13 the residuals (see :func:`refine_pose`).
    """
    iz, x, y, one, ex, ey = range(6)
    C = np.zeros((14, 24))
    terms = {0: [(iz, one, 1.0)], 3: [(iz, one, 1.0)],
             4: [(x, iz, -1.0)], 5: [(y, iz, -1.0)],
             6: [(x, y, -1.0)], 7: [(one, one, -1.0), (y, y, -1.0)],
             8: [(one, one, 1.0), (x, x, 1.0)], 9: [(x, y, 1.0)],
             10: [(y, one, -1.0)], 11: [(x, one, 1.0)],
             12: [(ex, one, 1.0)], 13: [(ey, one, 1.0)]}
    for row, ts in terms.items():
        for a, b, c in ts:
            C[row, 4 * a + b] += c
    return C


_C = _jacobian_map()
_LAST_ROW = np.array([[0.0, 0.0, 0.0, 1.0]])


def contour_image_points(corners_norm: Array) -> tuple[list[float], list[float]]:
    """The 8 image contour points of one marker, as ``(xs, ys)``.

    Corners TL, TR, BR, BL, then the images of the top, right, bottom and left edge mid-points
    under the homography mapping the marker square onto the quad, exact under perspective.
    A degenerate quad (three corners on a line) gives NaN mid-points, which then count as outliers.

    Args:
        corners_norm: ``(4, 2)`` corners in the normalised image plane.
    """
    xs, ys, _ = marker_contour_and_poses(corners_norm.tolist(), 1.0, poses=False)
    return xs, ys


def _square_homography(c: list[list[float]]) -> tuple[float, ...] | None:
    """Heckbert's closed form of the homography taking the unit square ``(0, 0), (1, 0), (1, 1), (0, 1)``
    onto the quad ``c`` (TL, TR, BR, BL): ``x = (a u + b v + x0) / w``, ``y = (d u + e v + y0) / w``,
    ``w = g u + h v + 1``. Returns ``(a, b, d, e, g, h)``, or None for a degenerate quad."""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = c
    dx1, dx2, dy1, dy2 = x1 - x2, x3 - x2, y1 - y2, y3 - y2
    sx, sy = x0 - x1 + x2 - x3, y0 - y1 + y2 - y3
    den = dx1 * dy2 - dx2 * dy1
    if den == 0.0:
        return None
    g = (sx * dy2 - dx2 * sy) / den
    h = (dx1 * sy - sx * dy1) / den
    return x1 - x0 + g * x1, x3 - x0 + h * x3, y1 - y0 + g * y1, y3 - y0 + h * y3, g, h


def marker_contour_and_poses(c: list[list[float]], half: float, *, poses: bool = True
                             ) -> tuple[list[float], list[float], list[float] | None]:
    """A marker's 8 image contour points and both IPPE-square poses ``T_cam_marker``, in scalar math.

    The contour points are the corners TL, TR, BR, BL and the images of the top, right, bottom
    and left edge mid-points through the square's homography ``H`` (exact under perspective).
    The poses are IPPE's (Collins & Bartoli 2014; the algorithm of OpenCV's
    ``SOLVEPNP_IPPE_SQUARE``): from the Jacobian ``J`` of ``H`` at the marker centre and the
    centre's image ``(p, q)``, the two rotations whose first two columns map to ``J`` up to scale
    (the planar ambiguity), and for each the translation that minimises the algebraic error
    of the four corners. Written out for four points, it costs a fraction of the OpenCV call.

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
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = c
    hom = _square_homography(c)
    if hom is None:
        nan = math.nan
        return [x0, x1, x2, x3, nan, nan, nan, nan], [y0, y1, y2, y3, nan, nan, nan, nan], None
    a, b, d, e, g, h = hom
    # (u, v) = (1/2, 0) top, (1, 1/2) right, (1/2, 1) bottom, (0, 1/2) left
    wt, wr, wb, wl = 1.0 + 0.5 * g, 1.0 + g + 0.5 * h, 1.0 + 0.5 * g + h, 1.0 + 0.5 * h
    xs = [x0, x1, x2, x3, (0.5 * a + x0) / wt, (a + 0.5 * b + x0) / wr, (0.5 * a + b + x0) / wb, (0.5 * b + x0) / wl]
    ys = [y0, y1, y2, y3, (0.5 * d + y0) / wt, (d + 0.5 * e + y0) / wr, (0.5 * d + e + y0) / wb, (0.5 * e + y0) / wl]
    # OpenCV gives no solution when the quad's diagonals are nearly parallel (its square homography's
    # determinant, half the side times the diagonals' cross product, below 1e-9): nor does this
    if not poses or abs(half * ((x0 - x2) * (y1 - y3) - (y0 - y2) * (x1 - x3))) < 1e-9:
        return xs, ys, None
    try:
        return xs, ys, _ippe_square(c, half, a, b, d, e, g, h)
    except ZeroDivisionError:  # a degenerate homography the test above let through
        return xs, ys, None


def _ippe_square(c: list[list[float]], half: float, a: float, b: float, d: float, e: float, g: float,
                 h: float) -> list[float]:
    """Both IPPE poses (24 values) of the quad ``c`` with unit-square homography ``(a, b, d, e, g, h)``."""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = c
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
    return [S00 + V00, S01 + V01, W0 + U0, tSx + tVx, S10 + V10, S11 + V11, W1 + U1, tSy + tVy,
            S20 + V20, S21 + V21, W2 + U2, tSz + tVz,
            S00 - V00, S01 - V01, W0 - U0, tSx - tVx, S10 - V10, S11 - V11, W1 - U1, tSy - tVy,
            S20 - V20, S21 - V21, W2 - U2, tSz - tVz]


def score_poses(P: Array, img_t: Array, n_markers: int, npm: int, th: float
                ) -> tuple[list[int], list[float], list[tuple[bool, ...]], Array, Array]:
    """Reprojection errors and marker-level consensus of ``H`` poses at once.

    A marker is an inlier as a whole when all its ``npm`` points are in front of the camera and
    reproject within ``th`` (its mid-points are derived from its corners). The truncated cost is
    the sum of the inliers' squared errors plus ``th**2`` for every other point.

    Args:
        P: ``(H, 3, N)`` the contour points in the camera frame under each pose, marker after marker.
        img_t: ``(2, N)`` their image points (normalised plane).
        n_markers, npm: ``N = n_markers * npm``.
        th: inlier threshold (normalised units).

    Returns:
        ``(n, cost, good, r2, front)``: per pose the inlier points, the truncated cost and which
        markers are inliers; ``r2 (H, N)`` the squared errors (NaN behind the camera) and
        ``front (H, N)`` which points are in front of the camera.
    """
    z = P[:, 2]
    front = z > 1e-9
    d = P[:, :2] / np.where(front, z, np.nan)[:, None] - img_t
    d *= d
    r2 = d[:, 0] + d[:, 1]
    r2m = r2.reshape(-1, npm)  # (H * n_markers, npm)
    th2 = th * th
    ok = (r2m.max(axis=1) < th2).tolist()  # NaN (behind the camera) is not < th2
    sums = r2m.sum(axis=1).tolist()
    n_all = r2.shape[1]
    ns: list[int] = []
    costs: list[float] = []
    goods: list[tuple[bool, ...]] = []
    for h in range(0, len(ok), n_markers):
        g = tuple(ok[h:h + n_markers])
        n = npm * g.count(True)
        cost = (n_all - n) * th2
        for j in range(h, h + n_markers):
            if ok[j]:
                cost += sums[j]
        ns.append(n)
        costs.append(cost)
        goods.append(g)
    return ns, costs, goods, r2, front


class _Buffers:
    """:func:`refine_pose`'s arrays for ``n`` points and their views, made once per ``n`` and thread."""

    def __init__(self, n: int) -> None:
        self.P = np.empty((3, n))
        self.z, self.xy = self.P[2], self.P[:2]
        self.V = np.empty((6, n))  # (1/z, x, y, 1, e_x, e_y)
        self.V[3] = 1.0
        self.iz, self.q, self.e = self.V[0], self.V[1:3], self.V[4:6]
        self.Va, self.Vb = self.V[:, None], self.V[None, :4]
        self.W = np.empty((6, 4, n))
        self.W2 = self.W.reshape(24, n)
        self.F = np.empty((14, n))
        self.F2 = self.F.reshape(7, 2 * n)
        self.F2T = self.F2.T
        self.G = np.empty((7, 7))
        self.G6, self.g = self.G[:6, :6], self.G[:6, 6:]
        self.step = np.empty((6, 1))
        self.dt, self.w = self.step[:3, 0], self.step[3:]


_local = threading.local()


def _buffers(n: int) -> _Buffers:
    cache: dict[int, _Buffers] | None = getattr(_local, "buffers", None)
    if cache is None:
        cache = _local.buffers = {}
    b = cache.get(n)
    if b is None:
        if len(cache) > 64:
            cache.clear()
        b = cache[n] = _Buffers(n)
    return b


def refine_pose(obj_h: Array, img_t: Array, A: Array, *, tol: float = 1e-7,
                max_iter: int = 20) -> tuple[Array, Array] | None:
    """Least-squares pose on the normalised reprojection error, by Gauss-Newton from ``A``.

    Minimises ``sum_i ||s_i - pi(R p_i + t)||^2`` with ``pi(x, y, z) = (x/z, y/z)``, the cost of
    OpenCV's ``solvePnPRefineLM``. The update is left-multiplicative, ``R <- exp([w]x) R``,
    ``t <- exp([w]x) t + dt``, with the image Jacobian of a point ``(x, y) = pi(p)``, ``a = 1/z``:
    ``dx = [a, 0, -a x, -x y, 1 + x^2, -y] (dt, w)`` and ``dy = [0, a, -a y, -(1 + y^2), x y, x] (dt, w)``;
    a step that increases the cost is halved until it does not. Gauss-Newton converges linearly near a minimum with residuals, at a rate ``rho`` of about
    ``s_k / s_(k-1)`` (step norms), so the distance left after step ``s_k`` is about
    ``s_k rho / (1 - rho)``; it stops when that is below ``tol`` (m and rad), or after a step
    below ``1e-3 tol`` (exact data). With the default, the pose is typically within
    1e-8 of the minimum (OpenCV's LM, 30 iterations to 1e-12, stops within ~3e-8, at times 1e-5).

    Args:
        obj_h: ``(4, N)`` homogeneous object points, ``N >= 3``.
        img_t: ``(2, N)`` their image points.
        A: ``(3, 4)`` (or ``(4, 4)``) starting pose ``[R | t]``.

    Returns:
        ``(T, r2)``: the refined pose ``(4, 4)`` and the squared reprojection errors ``(N,)``
        there (to first order in the last step); ``None`` when a step increased the cost, the system was singular, a point ended
        behind the camera or it did not converge in ``max_iter`` steps.
    """
    n = obj_h.shape[1]
    b = _buffers(n)
    P, z, xy, iz, q, e, Va, Vb, W, W2 = b.P, b.z, b.xy, b.iz, b.q, b.e, b.Va, b.Vb, b.W, b.W2
    F, F2, F2T, G, G6, g, step, dt, w = b.F, b.F2, b.F2T, b.G, b.G6, b.g, b.step, b.dt, b.w
    # the pose being evaluated and the last accepted one, 4x4 with the last row (0, 0, 0, 1)
    Ta = np.concatenate((A[:3], _LAST_ROW))
    Tb = Ta.copy()
    T, A, t_col = Ta, Ta[:3], Ta[:3, 3]
    T_prev, A_prev, t_prev = Tb, Tb[:3], Tb[:3, 3]
    cost_prev = math.inf
    s_prev = 0.0  # no estimate of the distance left before the second step
    halvings = slow = 0
    for _ in range(max_iter):
        np.matmul(A, obj_h, out=P)
        np.divide(1.0, z, out=iz)
        np.multiply(xy, iz, out=q)
        np.subtract(img_t, q, out=e)
        np.multiply(Va, Vb, out=W)
        np.matmul(_C, W2, out=F)
        np.matmul(F2, F2T, out=G)
        cost = G[6, 6]
        if not cost <= cost_prev * (1.0 + 1e-9) + 1e-24:  # also NaN (a point at z = 0)
            # the step overshot: halve it (a damped Gauss-Newton step), at most 8 times
            if halvings == 8:
                return None
            halvings += 1
            step *= 0.5
            np.matmul(cv2.Rodrigues(w)[0], A_prev, out=A)
            t_col += dt
            continue
        halvings = 0
        cost_prev = cost
        T, A, t_col, T_prev, A_prev, t_prev = T_prev, A_prev, t_prev, T, A, t_col
        if not cv2.solve(G6, g, step, cv2.DECOMP_CHOLESKY)[0]:
            return None
        np.matmul(cv2.Rodrigues(w)[0], A_prev, out=A)
        t_col += dt
        s = math.sqrt(float(np.vdot(step, step)))
        rate = s / s_prev if s_prev > 0.0 else 1.0
        if (rate < 0.5 and s * rate < tol * (1.0 - rate)) or s < 1e-3 * tol:
            if not z.min() > 1e-9:
                return None
            # the residuals after this last, small step, to first order: e - J step (the error,
            # O(|step|^2), is below 1e-10 px here)
            e_new = F2[6] - step.T @ F2[:6]
            e_new *= e_new
            return T, e_new[0, :n] + e_new[0, n:]
        slow = slow + 1 if rate > 0.8 else 0
        if slow == 3:  # not converging (residual curvature beats the information: LM's case)
            return None
        s_prev = s
    return None
