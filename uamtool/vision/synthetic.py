"""Synthetic camera data at known poses: marker corners ("ideal vision") and rendered images.

Used by the tests, the benchmark, the calibration tests and the simulator's ideal-vision mode.
Rendering warps a planar texture (a marker with its white quiet zone, a chessboard, a ChArUco
board) into a pinhole image by the plane's homography ``K [r1 r2 t]``, super-sampled and
area-averaged, then applies the plumb_bob distortion with ``cv2.remap``. Pure: arrays in, arrays out.
The corner projection's per-marker visibility tests are scalar loops compiled by numba (``cache=True``).
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numba import njit
from numpy.typing import NDArray

from uamtool.geometry import Array
from uamtool.vision.camera import PinholeCamera
from uamtool.vision.markers import MarkerDetections, get_dictionary
from uamtool.vision.object_model import ObjectModel

__all__ = [
    "chessboard_texture",
    "marker_texture",
    "project_marker_corners",
    "render_markers",
    "render_planes",
]


def project_marker_corners(camera: PinholeCamera, model: ObjectModel, T_cam_obj: Array, *, noise_px: float = 0.0,
                           rng: np.random.Generator | None = None, visible_only: bool = True,
                           min_cos: float = 0.1) -> MarkerDetections:
    """Pixel corners of the object's markers at pose ``T_cam_obj``, as a detector would return them.

    Markers come in ascending id order. The noise is drawn for the markers that pass the
    visibility test before it, in that order, 8 values per marker, so a seeded ``rng`` gives
    the same corners whatever else the caller does between frames.

    Args:
        noise_px: standard deviation of Gaussian noise added to each corner coordinate (px).
        visible_only: drop markers behind the camera, facing away (cos of the view angle below
            ``min_cos``) or with a corner outside the image.
    """
    rng = rng if rng is not None else np.random.default_rng()
    pk = model.packed
    n = len(pk.ids)
    # (3, 6 M): every marker's corners, then centres and normals, in the camera frame
    Q = np.asarray(T_cam_obj, dtype=float)[:3] @ pk.project_h
    P = Q[:, :4 * n]
    keep: Any = None  # None: every marker
    if visible_only:
        mask = np.empty(n, dtype=np.bool_)
        _facing_camera(Q, min_cos, mask)
        if not mask.any():
            return MarkerDetections.empty()
        if not mask.all():
            keep = mask
            P = P.reshape(3, n, 4)[:, mask].reshape(3, -1)
    uv = camera.normalized_to_pixels((P[:2] / P[2]).T).reshape(-1, 4, 2)
    if noise_px > 0:
        uv += rng.normal(0.0, noise_px, uv.shape)
    if visible_only:
        inside = np.empty(uv.shape[0], dtype=np.bool_)
        _inside_image(uv, camera.max_pixel, inside)
        if not inside.all():
            keep = np.flatnonzero(keep)[inside] if keep is not None else np.flatnonzero(inside)
            uv = uv[inside]
    ids = pk.ids_array.copy() if keep is None else pk.ids_array[keep]
    return MarkerDetections(ids, uv)


@njit(cache=True)
def _facing_camera(Q: Array, min_cos: float, mask: Array) -> None:
    """Per marker of :func:`project_marker_corners` (``Q``: its corners, centres and normals in the
    camera frame), whether all its corners are in front of the camera (``z > 1e-3``) and it faces
    the camera (the cosine between its normal and the ray to its centre at least ``min_cos``)."""
    n = mask.shape[0]
    for k in range(n):
        ok = True
        for i in range(4 * k, 4 * k + 4):
            if Q[2, i] <= 1e-3:
                ok = False
        c0, c1, c2 = Q[0, 4 * n + k], Q[1, 4 * n + k], Q[2, 4 * n + k]
        m0, m1, m2 = Q[0, 5 * n + k], Q[1, 5 * n + k], Q[2, 5 * n + k]
        mask[k] = ok and not -(m0 * c0 + m1 * c1 + m2 * c2) / math.sqrt(c0 * c0 + c1 * c1 + c2 * c2) < min_cos


@njit(cache=True)
def _inside_image(uv: Array, max_pixel: Array, inside: Array) -> None:
    """Per marker, whether its four pixel corners ``uv (M, 4, 2)`` lie within ``[-0.5, max_pixel]``."""
    for k in range(uv.shape[0]):
        ok = True
        for i in range(4):
            for a in range(2):
                v = uv[k, i, a]
                if v < -0.5 or v > max_pixel[a]:
                    ok = False
        inside[k] = ok


def marker_texture(dictionary: str | Any, marker_id: int, *, px_per_bit: int = 16,
                   quiet_bits: float = 1.0) -> tuple[NDArray[np.uint8], float]:
    """Marker image with a white quiet zone, and the ratio of its width to the marker side."""
    d = get_dictionary(dictionary) if isinstance(dictionary, str) else dictionary
    bits = d.markerSize + 2
    img = d.generateImageMarker(int(marker_id), bits * px_per_bit, borderBits=1)
    q = int(round(quiet_bits * px_per_bit))
    img = cv2.copyMakeBorder(img, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
    return img, img.shape[1] / (bits * px_per_bit)


def chessboard_texture(cols: int, rows: int, *, px_per_square: int = 32, margin_squares: float = 1.0) -> NDArray[np.uint8]:
    """A chessboard of ``(cols + 1) x (rows + 1)`` squares (``cols x rows`` inner corners) with a white margin."""
    sq = np.indices((rows + 1, cols + 1)).sum(axis=0) % 2
    img = np.where(np.kron(sq, np.ones((px_per_square, px_per_square))) > 0, 255, 0).astype(np.uint8)  # top-left black
    m = int(round(margin_squares * px_per_square))
    return cv2.copyMakeBorder(img, m, m, m, m, cv2.BORDER_CONSTANT, value=255)


def render_planes(camera: PinholeCamera, planes: list[tuple[NDArray[np.uint8], float, float, Array]], *,
                  background: float | NDArray[np.uint8] = 128, supersample: int = 2, noise_sigma: float = 0.0,
                  rng: np.random.Generator | None = None) -> NDArray[np.uint8]:
    """Render textured rectangles into a gray image.

    Args:
        planes: ``(texture, width_m, height_m, T_cam_plane)``; the texture is centred on the plane
            frame's origin, its x to the right along the plane's x and its rows downwards along -y;
            only the side its z axis points out of is visible (drawn far to near).
        background: a gray level or an HxW uint8 image.
        supersample: render at this factor and area-average down (anti-aliasing).
        noise_sigma: Gaussian pixel noise (gray levels).
    """
    s = max(1, int(supersample))
    pad = 0
    if camera.has_distortion:
        pad = int(0.25 * max(camera.width, camera.height))
    K = camera.K.copy()
    K[0, 2] += pad
    K[1, 2] += pad
    ideal = PinholeCamera(K, np.zeros(5), camera.width + 2 * pad, camera.height + 2 * pad).scaled(s)
    W, H = ideal.width, ideal.height
    if isinstance(background, np.ndarray):
        bg = cv2.resize(background, (camera.width, camera.height), interpolation=cv2.INTER_LINEAR)
        bg = cv2.copyMakeBorder(bg, pad, pad, pad, pad, cv2.BORDER_REFLECT)
        canvas = cv2.resize(bg, (W, H), interpolation=cv2.INTER_LINEAR)
    else:
        canvas = np.full((H, W), int(background), np.uint8)
    order = sorted(planes, key=lambda p: -float(p[3][2, 3]))
    for tex, w_m, h_m, T in order:
        T = np.asarray(T, dtype=float)
        if float(T[:3, 2] @ T[:3, 3]) >= 0:  # facing away
            continue
        hw, hh = 0.5 * w_m, 0.5 * h_m
        c = np.array([[-hw, hh, 0], [hw, hh, 0], [hw, -hh, 0], [-hw, -hh, 0]]) @ T[:3, :3].T + T[:3, 3]
        if np.any(c[:, 2] <= 1e-3):
            continue
        th, tw = tex.shape[:2]
        A = np.array([[w_m / tw, 0.0, -hw + 0.5 * w_m / tw], [0.0, -h_m / th, hh - 0.5 * h_m / th], [0.0, 0.0, 1.0]])
        Hm = ideal.K @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]) @ A
        cv2.warpPerspective(tex, Hm, (W, H), dst=canvas, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
    img = cv2.resize(canvas, (W // s, H // s), interpolation=cv2.INTER_AREA) if s > 1 else canvas
    if camera.has_distortion:
        mx, my = _distortion_map(camera)
        img = cv2.remap(img, mx + pad, my + pad, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if noise_sigma > 0:
        rng = rng if rng is not None else np.random.default_rng()
        img = np.clip(img.astype(float) + rng.normal(0, noise_sigma, img.shape), 0, 255).astype(np.uint8)
    return img


_MAPS: dict[bytes, tuple[NDArray[np.float32], NDArray[np.float32]]] = {}


def _distortion_map(camera: PinholeCamera) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """For every pixel of the distorted image, where it lies in the ideal pinhole image (cached)."""
    key = camera.K.tobytes() + camera.distortion.tobytes() + np.array([camera.width, camera.height]).tobytes()
    if key not in _MAPS:
        u, v = np.meshgrid(np.arange(camera.width, dtype=float), np.arange(camera.height, dtype=float))
        s = camera.pixels_to_normalized(np.column_stack([u.ravel(), v.ravel()]))
        ideal = s @ camera.K[:2, :2].T + camera.K[:2, 2]
        if len(_MAPS) > 8:
            _MAPS.clear()
        _MAPS[key] = (ideal[:, 0].reshape(u.shape).astype(np.float32), ideal[:, 1].reshape(u.shape).astype(np.float32))
    return _MAPS[key]


def render_markers(camera: PinholeCamera, model: ObjectModel, T_cam_obj: Array, *, dictionary: str | None = None,
                   background: float | NDArray[np.uint8] = 128, supersample: int = 2, noise_sigma: float = 0.0,
                   rng: np.random.Generator | None = None, px_per_bit: int = 16) -> NDArray[np.uint8]:
    """A gray image of the object's markers (each with a one-bit white quiet zone) at pose ``T_cam_obj``."""
    d = get_dictionary(dictionary or model.dictionary)
    planes = []
    for mid in model.ids:
        m = model.markers[mid]
        tex, ratio = marker_texture(d, mid, px_per_bit=px_per_bit)
        planes.append((tex, m.size * ratio, m.size * ratio, T_cam_obj @ m.T_obj_marker))
    return render_planes(camera, planes, background=background, supersample=supersample, noise_sigma=noise_sigma,
                         rng=rng)
