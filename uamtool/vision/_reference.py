"""The straightforward implementations the fast ideal-vision path replaced, kept as its oracle.

:func:`estimate_object_pose_reference` is :func:`uamtool.vision.pose.estimate_object_pose` as it
was before the per-frame cost was cut (every hypothesis built from 4x4 matrices and Rodrigues
vectors, OpenCV's Levenberg-Marquardt for every refinement) and
:func:`project_marker_corners_reference` is the per-marker loop of
:func:`uamtool.vision.synthetic.project_marker_corners`. The equivalence tests
(``tests/vision/test_fast_path.py``) and ``benchmarks/bench_vision_ideal.py --reference`` call
them; nothing else should.
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
from numpy.typing import NDArray

from uamtool.geometry import Array, rotation_angle
from uamtool.vision.camera import PinholeCamera
from uamtool.vision.edges import refine_corners_on_edges
from uamtool.vision.markers import MarkerDetections
from uamtool.vision.object_model import ObjectModel, marker_corner_points
from uamtool.vision.pose import (
    PoseConfig,
    PoseEstimate,
    _nan_pose,
    _residuals,
    _rt_to_T,
    _T_to_rt,
    object_pose_from_marker,
    single_marker_poses,
)

__all__ = ["estimate_object_pose_reference", "project_marker_corners_reference"]

_EYE3 = np.eye(3)
_LM_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-12)
_SQUARE = np.float32([[-1, 1], [1, 1], [1, -1], [-1, -1]])
_MIDS_H = np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [0.0, -1.0, 1.0], [-1.0, 0.0, 1.0]])


def _image_contour(corners_norm: Array, out: Array) -> None:
    """Image contour points into ``out`` (8, 2): the corners and, through the marker homography, the mid-points."""
    out[:4] = corners_norm
    if out.shape[0] > 4:
        H = cv2.getPerspectiveTransform(_SQUARE, corners_norm.astype(np.float32))
        mids = _MIDS_H @ H.T
        out[4:] = mids[:, :2] / mids[:, 2:3]


def estimate_object_pose_reference(model: ObjectModel, camera: PinholeCamera, detections: MarkerDetections,
                                   config: PoseConfig = PoseConfig(),  # noqa: B008
                                   image: NDArray[np.uint8] | None = None) -> PoseEstimate:
    """Object pose ``T_cam_obj`` from detected marker corners (pixels, distorted as the camera sees them).

    Markers whose id is not in ``model`` are ignored. With the gray ``image`` the corners are
    re-measured on the marker edges (``config.refine_edges``). See the module docstring.
    """
    t0 = time.perf_counter()
    keep = [k for k, i in enumerate(detections.ids) if int(i) in model.markers]
    if not keep:
        return PoseEstimate(False, "no_markers", _nan_pose(), t_pose_s=time.perf_counter() - t0)
    ids = detections.ids[keep]
    if image is not None and config.refine_edges:
        corners_norm, _ = refine_corners_on_edges(image, camera, detections.corners[keep],
                                                  search_px=config.edge_search_px)
    else:
        corners_norm = camera.pixels_to_normalized(detections.corners[keep].reshape(-1, 2)).reshape(-1, 4, 2)
    npm = 8 if config.use_midpoints else 4
    obj = np.empty((len(ids) * npm, 3))
    img = np.empty((len(ids) * npm, 2))
    hyps: list[tuple[Array, str]] = []
    alt_by_marker: dict[int, list[tuple[Array, float]]] = {}
    first_hyp: dict[int, int] = {}
    for k, (mid, c) in enumerate(zip(ids, corners_norm)):
        m = model.markers[int(mid)]
        obj[k * npm:(k + 1) * npm] = m.contour_obj[:npm]
        _image_contour(c, img[k * npm:(k + 1) * npm])
        sols = single_marker_poses(c, m.size)
        alt_by_marker[k] = sols
        first_hyp[k] = len(hyps)
        hyps.extend((object_pose_from_marker(T, m.T_obj_marker), f"ippe:{int(mid)}") for T, _ in sols)
    point_ids = np.repeat(ids, npm)
    f = 0.5 * (camera.fx + camera.fy)
    th = config.inlier_threshold_px / f
    n_points = obj.shape[0]

    n_markers = len(ids)

    def score(T: Array) -> tuple[int, float, Array]:
        # Marker-level consensus: the mid-points are derived from the corners, so a marker is an
        # inlier as a whole when all its points reproject within the threshold.
        r, _ = _residuals(T, obj, img)
        good = np.all((r < th).reshape(n_markers, npm), axis=1)
        inl = np.repeat(good, npm)
        n = int(inl.sum())
        return n, float(r[inl] @ r[inl]) + (n_points - n) * th * th, inl

    def score_all(Ts: list[Array]) -> list[tuple[int, float, Array]]:
        """:func:`score` of several hypotheses at once (one batched projection)."""
        Tn = np.stack(Ts)
        p = np.einsum("hij,nj->hni", Tn[:, :3, :3], obj) + Tn[:, None, :3, 3]
        z = p[..., 2]
        front = z > 1e-9
        zs = np.where(front, z, 1.0)
        r = np.where(front, np.hypot(p[..., 0] / zs - img[:, 0], p[..., 1] / zs - img[:, 1]), np.inf)
        good = np.all((r < th).reshape(len(Ts), n_markers, npm), axis=2)
        inl = np.repeat(good, npm, axis=1)
        n = inl.sum(axis=1)
        cost = np.where(inl, r, 0.0)
        cost = np.einsum("hn,hn->h", cost, cost) + (n_points - n) * th * th
        return [(int(n[h]), float(cost[h]), inl[h]) for h in range(len(Ts))]

    scored = [(sc, T, name) for sc, (T, name) in zip(score_all([T for T, _ in hyps]), hyps)]
    best = max(scored, key=lambda s: (s[0][0], -s[0][1]))
    if len(ids) > 1 and best[0][0] < n_points:
        # Marker pairs: refine each marker's best solution on its own and one other marker's points.
        # A single 8 cm marker's rotation error, times the lever arm to the other marker, can push
        # that marker's points past the threshold although both agree.
        pairs = [(a, b) for a in range(len(ids)) for b in range(a + 1, len(ids))][:10]
        for a, b in pairs:
            sel = np.r_[a * npm:(a + 1) * npm, b * npm:(b + 1) * npm]
            if not alt_by_marker[a]:
                continue
            rvec, tvec = _T_to_rt(hyps[first_hyp[a]][0])
            rvec, tvec = cv2.solvePnPRefineLM(obj[sel].reshape(-1, 1, 3), img[sel].reshape(-1, 1, 2), _EYE3, None,
                                              rvec, tvec, _LM_CRITERIA)
            T = _rt_to_T(rvec, tvec)
            scored.append((score(T), T, f"pair:{int(ids[a])},{int(ids[b])}"))
        best = max(scored, key=lambda s: (s[0][0], -s[0][1]))
    if len(ids) > 1 and best[0][0] < n_points and n_points >= 4:
        try:
            ok, rvec, tvec, _ = cv2.solvePnPRansac(obj.reshape(-1, 1, 3), img.reshape(-1, 1, 2), _EYE3, None,
                                                   iterationsCount=config.ransac_iterations, reprojectionError=th,
                                                   confidence=0.999, flags=cv2.SOLVEPNP_AP3P)
        except cv2.error:
            ok = False
        if ok:
            T = _rt_to_T(rvec, tvec)
            scored.append((score(T), T, "ransac-ap3p"))
            best = max(scored, key=lambda s: (s[0][0], -s[0][1]))
    (n_inl, _, inl), T, method = best
    if n_inl == 0:
        reason = "behind_camera" if all(not np.any(_residuals(T_, obj, img)[1]) for _, T_, _ in scored) \
            else "too_few_inliers"
        return PoseEstimate(False, reason, T, len(ids), (), 0, n_points, math.nan, inl, point_ids, method,
                            t_pose_s=time.perf_counter() - t0)
    # Refine on the inliers, re-select, refine again (MATH.md S.5 step 5).
    for _ in range(2):
        if inl.sum() >= 4:
            rvec, tvec = _T_to_rt(T)
            rvec, tvec = cv2.solvePnPRefineLM(obj[inl].reshape(-1, 1, 3), img[inl].reshape(-1, 1, 2), _EYE3, None,
                                              rvec, tvec, _LM_CRITERIA)
            T_new = _rt_to_T(rvec, tvec)
            n_new, _, inl_new = score(T_new)
            if n_new < n_inl:
                break
            same = bool(np.array_equal(inl_new, inl))
            T, inl, n_inl = T_new, inl_new, n_new
            if same:
                break
    r, _ = _residuals(T, obj, img)
    rms_px = float(np.sqrt(np.mean(r[inl] ** 2)) * f) if n_inl else math.nan
    used = tuple(sorted({int(i) for i in point_ids[inl]}))
    reason = ""
    if n_inl < config.min_inliers:
        reason = "too_few_inliers"
    elif rms_px > config.max_rms_px:
        reason = "high_reprojection_error"
    elif len(used) == 1:
        k = [j for j, i in enumerate(ids) if int(i) == used[0]][0]  # noqa: RUF015
        sols = alt_by_marker[k]
        if len(sols) == 2:
            e_best, e_alt = sols[0][1] * f, sols[1][1] * f
            differ = rotation_angle(sols[0][0][:3, :3].T @ sols[1][0][:3, :3]) > math.radians(2.0)
            if differ and e_alt < config.ambiguity_ratio * max(e_best, config.noise_floor_px):
                reason = "ambiguous"
    if not reason:
        # Another hypothesis supported as strongly, and as tightly, by a disjoint set of markers:
        # the markers disagree (e.g. one moved). A marker with a misdetected corner explains its
        # own points only loosely, and does not count.
        used_set = set(used)
        floor = config.ambiguity_ratio * max(rms_px, config.noise_floor_px)
        for (n_o, cost_o, inl_o), _, _ in scored:
            other = {int(i) for i in point_ids[inl_o]}
            if other and not other & used_set and n_o >= n_inl:
                rms_o = math.sqrt(max(cost_o - (n_points - n_o) * th * th, 0.0) / n_o) * f
                if rms_o < floor:
                    reason = "inconsistent_markers"
                    break
    return PoseEstimate(not reason, reason, T, len(ids), used, n_inl, n_points, rms_px, inl, point_ids, method,
                        t_pose_s=time.perf_counter() - t0)


def project_marker_corners_reference(camera: PinholeCamera, model: ObjectModel, T_cam_obj: Array, *, noise_px: float = 0.0,
                           rng: np.random.Generator | None = None, visible_only: bool = True,
                           min_cos: float = 0.1) -> MarkerDetections:
    """Pixel corners of the object's markers at pose ``T_cam_obj``, as a detector would return them.

    Args:
        noise_px: standard deviation of Gaussian noise added to each corner coordinate (px).
        visible_only: drop markers behind the camera, facing away (cos of the view angle below
            ``min_cos``) or with a corner outside the image.
    """
    rng = rng if rng is not None else np.random.default_rng()
    ids, corners = [], []
    for mid in model.ids:
        m = model.markers[mid]
        T_cam_marker = T_cam_obj @ m.T_obj_marker
        p = marker_corner_points(m.size) @ T_cam_marker[:3, :3].T + T_cam_marker[:3, 3]
        if visible_only:
            if np.any(p[:, 2] <= 1e-3):
                continue
            centre = T_cam_marker[:3, 3]
            if float(-T_cam_marker[:3, 2] @ centre) / np.linalg.norm(centre) < min_cos:
                continue
        uv = camera.project(p)
        if noise_px > 0:
            uv = uv + rng.normal(0.0, noise_px, uv.shape)
        if visible_only and (np.any(uv < -0.5) or np.any(uv[:, 0] > camera.width - 0.5)
                             or np.any(uv[:, 1] > camera.height - 0.5)):
            continue
        ids.append(mid)
        corners.append(uv)
    return MarkerDetections.from_arrays(ids, np.array(corners).reshape(-1, 4, 2))
