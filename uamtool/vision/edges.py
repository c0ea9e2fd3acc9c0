"""Marker corners re-measured on the marker's outer edges (the contour lines of Section III).

ArUco's corner refinement (``cornerSubPix`` on a convex corner) is biased inwards by ~0.15 px and
follows an occluder that touches a corner. The four outer edges of a marker (its black border
against the white quiet zone) are long straight lines in the undistorted image: fitting them and
intersecting adjacent ones gives corners to a few hundredths of a pixel on rendered frames and
ignores what happens right at a corner.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from uamtool.geometry import Array
from uamtool.vision.camera import PinholeCamera

__all__ = ["refine_corners_on_edges"]

_FRACTIONS = np.array([0.15, 0.3, 0.45, 0.55, 0.7, 0.85])
_PREV = [3, 0, 1, 2]  # corner i lies on edge i-1 (from corner i-1) and edge i (to corner i+1)
_NEXT = [1, 2, 3, 0]


_STEP = 0.25


def _search_offsets(search_px: float) -> Array:
    return np.arange(-search_px - _STEP, search_px + 2 * _STEP, _STEP)


def _edge_search(gray: NDArray[np.uint8], start: Array, normal: Array, search_px: float,
                 min_step: float) -> tuple[Array, NDArray[np.bool_]]:
    """Sub-pixel offset along ``normal`` (N, 2) of the strongest dark-to-bright step near each ``start`` (N, 2)."""
    s = _search_offsets(search_px)
    pts = (start[:, None, :] + s[None, :, None] * normal[:, None, :]).astype(np.float32)
    vals = cv2.remap(gray, pts[..., 0].reshape(1, -1), pts[..., 1].reshape(1, -1), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).reshape(pts.shape[:2]).astype(float)
    g = (vals[:, 2:] - vals[:, :-2]) * (0.5 / _STEP)
    sg = s[1:-1]
    k = np.argmax(g, axis=1)
    # centroid of the positive gradient within 1.25 px of the peak: a bilinearly sampled step has
    # a flat-topped gradient, whose argmax (or a parabola through it) wanders within a pixel
    wgt = np.maximum(g, 0.0)
    wgt[np.abs(sg[None, :] - sg[k][:, None]) > 1.25] = 0.0
    tot = wgt.sum(axis=1)
    off = (wgt @ sg) / np.where(tot > 0, tot, 1.0)
    found = (k > 0) & (k < g.shape[1] - 1) & (g[np.arange(g.shape[0]), k] >= min_step)
    return off, found


def refine_corners_on_edges(gray: NDArray[np.uint8], camera: PinholeCamera, corners_px: Array, *,
                            search_px: float = 4.0, min_step: float = 8.0, iterations: int = 2
                            ) -> tuple[Array, NDArray[np.bool_]]:
    """Marker corners as intersections of lines fitted to the four outer edges (normalised plane).

    Along each edge, the dark-to-bright step of the black border against the white quiet zone
    is located at six points (15-85 % of the edge) by a 1-D sub-pixel search along the outward
    normal; the points are undistorted, a line is fitted per edge (total least squares, one
    pass of outlier rejection at 1 px) and adjacent lines are intersected. This removes the
    inward bias of corner-based sub-pixel refinement and repairs a corner dragged off by an
    occluder, since only the straight edges are used. A second pass searches along the lines
    of the first when the corners moved by more than 0.5 px.

    Returns:
        ``(corners_norm (M, 4, 2), refined (M,))``; markers that could not be refined keep their
        undistorted input corners.
    """
    M = corners_px.shape[0]
    corners_norm = camera.pixels_to_normalized(corners_px.reshape(-1, 2)).reshape(M, 4, 2)
    refined = np.zeros(M, dtype=bool)
    if M == 0:
        return corners_norm, refined
    cur_px = np.asarray(corners_px, dtype=float)
    cur_norm = corners_norm
    f = 0.5 * (camera.fx + camera.fy)
    nF = _FRACTIONS.size
    for it in range(iterations):
        t = cur_px[:, _NEXT] - cur_px  # edge i: corner i -> corner i+1 (top, right, bottom, left)
        x, y = cur_px[..., 0], cur_px[..., 1]
        sign = np.where(np.sum(x * y[:, _NEXT] - x[:, _NEXT] * y, axis=1) >= 0, 1.0, -1.0)
        n = np.stack([t[..., 1], -t[..., 0]], axis=-1) * (sign[:, None] / np.maximum(np.hypot(t[..., 0], t[..., 1]),
                                                                                      1e-9))[..., None]  # outward
        starts = (cur_px[:, :, None, :] + _FRACTIONS[:, None] * t[:, :, None, :]).reshape(-1, 2)
        normals = np.repeat(n.reshape(-1, 2), nF, axis=0)
        off, found = _edge_search(gray, starts, normals, search_px, min_step)
        pts = camera.pixels_to_normalized(starts + off[:, None] * normals).reshape(M, 4, nF, 2)
        w = found.reshape(M, 4, nF).astype(float)
        for rejection in range(2):
            cnt = w.sum(axis=-1)
            c = (w[..., None] * pts).sum(axis=2) / np.maximum(cnt, 1.0)[..., None]
            d = pts - c[:, :, None, :]
            dx, dy = d[..., 0], d[..., 1]
            wdx = w * dx
            theta = 0.5 * np.arctan2(2.0 * (wdx * dy).sum(-1), (wdx * dx).sum(-1) - (w * dy * dy).sum(-1))
            ux, uy = np.cos(theta), np.sin(theta)
            if rejection == 0:
                far = (np.abs(dy * ux[..., None] - dx * uy[..., None]) * f >= 1.0) & (w > 0)
                if not far.any():
                    break
                w = w * ~far
        u = np.stack([ux, uy], axis=-1)
        p1, d1 = c[:, _PREV], u[:, _PREV]
        den = d1[..., 0] * uy - d1[..., 1] * ux
        dp = c - p1
        tt = (dp[..., 0] * uy - dp[..., 1] * ux) / np.where(np.abs(den) > 1e-12, den, 1.0)
        new = p1 + tt[..., None] * d1
        ok = (cnt >= 3).all(axis=1) & (np.abs(den) > 0.2).all(axis=1)  # edges meet at > ~12 deg
        ok &= np.abs(new - corners_norm).max(axis=(1, 2)) * f < 2 * search_px
        moved = np.abs(new - cur_norm).max(axis=(1, 2)) * f
        cur_norm = np.where(ok[:, None, None], new, cur_norm)
        refined |= ok
        if it + 1 == iterations or not np.any(ok & (moved > 0.5)):
            break
        cur_px = np.where(ok[:, None, None], camera.normalized_to_pixels(cur_norm.reshape(-1, 2)).reshape(M, 4, 2),
                          cur_px)
    return np.where(refined[:, None, None], cur_norm, corners_norm), refined
