"""Object pose from markers: one marker (eqs. 2-3, corrected) and all markers at once (eq. 4 + PnP/RANSAC).

Single marker (MATH.md S.5, erratum of eq. 2): with the marker pose ``T_cam_marker`` measured by
planar PnP (IPPE-square) and the known ``T_obj_marker``,
``R_cam_obj = R_cam_marker R_obj_marker^T`` (eq. 3) and
``o_cam_obj = o_cam_marker - R_cam_obj o_obj_marker`` (eq. 2 corrected), i.e.
``T_cam_obj = T_cam_marker T_obj_marker^-1``.

Multi-marker: the contour points (corners + edge mid-points) of every visible marker, in the
object frame by eq. (4), matched to their image points (the mid-points are mapped through the
marker's image homography, exact under perspective), all in the normalised image plane
(undistorted). When the image is at hand, each marker's corners are first re-measured as the
intersections of lines fitted to its four outer edges (:func:`refine_corners_on_edges`): this
removes the inward bias of ArUco's corner refinement and repairs a corner dragged off by an
occluder. Hypotheses: both IPPE solutions of every marker (a marker-level minimal sample)
and AP3P inside RANSAC over all points (``solvePnPRansac`` with EPnP keeps only 5 of 12 points of
a planar set: TOOLCHAIN.md §4). The hypothesis with the most inliers (reprojection error below
the threshold, every point in front of the camera) wins, ties broken by the truncated squared
error; it is refined with Levenberg-Marquardt on its inliers, the inliers are re-selected and it is
refined again.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from uamtool.geometry import Array, invert, rotation_angle
from uamtool.vision.camera import PinholeCamera
from uamtool.vision.edges import refine_corners_on_edges
from uamtool.vision.markers import MarkerDetections
from uamtool.vision.object_model import ObjectModel, marker_corner_points

__all__ = [
    "FAILURE_REASONS",
    "PoseConfig",
    "PoseEstimate",
    "estimate_object_pose",
    "estimate_object_pose_single_marker",
    "object_pose_from_marker",
    "single_marker_poses",
]

#: Values of :attr:`PoseEstimate.reason` when ``ok`` is False.
FAILURE_REASONS = {
    "no_markers": "no marker of the object was detected",
    "too_few_inliers": "too few contour points agree on one pose",
    "ambiguous": "the planar pose is ambiguous (two solutions explain the corners equally well)",
    "inconsistent_markers": "markers disagree: two disjoint sets of markers support different poses",
    "high_reprojection_error": "the refined pose reprojects worse than max_rms_px",
    "behind_camera": "no pose puts the object in front of the camera",
}

_EYE3 = np.eye(3)
_LM_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-12)


@dataclass(frozen=True)
class PoseConfig:
    """Thresholds of the object pose estimator.

    Attributes:
        inlier_threshold_px: a contour point is an inlier when its reprojection error is below this (px).
        min_inliers: fewest inlier points for a trusted pose (8 = one whole marker's contour).
        max_rms_px: largest RMS reprojection error of the refined pose on its inliers (px).
        ambiguity_ratio: a single-marker pose is ambiguous when the other IPPE solution reprojects
            within this factor of the best (with a floor of ``noise_floor_px`` on the best).
        noise_floor_px: expected corner noise (px), the floor used by the ambiguity test.
        ransac_iterations: AP3P RANSAC iterations (multi-marker only).
        use_midpoints: use the edge mid-points as well as the corners (eq. 4 contour points).
        refine_edges: when the image is given, re-measure each marker's corners as intersections of
            lines fitted to its four outer edges (:func:`refine_corners_on_edges`).
        edge_search_px: half-length of the 1-D edge search (px).
    """

    inlier_threshold_px: float = 3.0
    min_inliers: int = 8
    max_rms_px: float = 2.0
    ambiguity_ratio: float = 2.0
    noise_floor_px: float = 0.25
    ransac_iterations: int = 100
    use_midpoints: bool = True
    refine_edges: bool = True
    edge_search_px: float = 4.0


@dataclass(frozen=True, eq=False)
class PoseEstimate:
    """The object pose estimated from one frame.

    Attributes:
        ok: True when the pose can be trusted (then ``reason`` is ``""``).
        reason: a key of :data:`FAILURE_REASONS` when ``ok`` is False.
        T_cam_obj: ``(4, 4)`` object pose in the camera optical frame; the best guess even when
            ``ok`` is False, NaN when there was none (no markers).
        n_markers: markers of the object detected in the frame.
        markers_used: ids of the markers whose contour points are inliers of the pose.
        n_inliers: inlier contour points; ``n_points``: all contour points considered.
        rms_px: RMS reprojection error of the inliers (px), NaN without a pose.
        inliers: ``(n_points,)`` bool mask over the points (marker order of ``point_ids``).
        point_ids: ``(n_points,)`` marker id of each point.
        method: which hypothesis won (``"ippe:<id>"``, ``"ransac-ap3p"``).
        t_detect_s, t_pose_s: wall time of detection (0 when corners were given) and of the pose (s).
    """

    ok: bool
    reason: str
    T_cam_obj: Array
    n_markers: int = 0
    markers_used: tuple[int, ...] = ()
    n_inliers: int = 0
    n_points: int = 0
    rms_px: float = math.nan
    inliers: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    point_ids: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    method: str = ""
    t_detect_s: float = 0.0
    t_pose_s: float = 0.0

    @property
    def T_obj_cam(self) -> Array:
        """The camera pose w.r.t. the object (inverse of ``T_cam_obj``)."""
        return invert(self.T_cam_obj)

    def T_body_obj(self, T_body_cam: Array) -> Array:
        """Object pose in the body frame, ``T_body_cam @ T_cam_obj`` (MATH.md S.5, camera offset)."""
        return np.asarray(T_body_cam, dtype=float) @ self.T_cam_obj

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (no per-point arrays)."""
        finite = bool(np.all(np.isfinite(self.T_cam_obj)))
        return {"ok": self.ok, "reason": self.reason, "n_markers": self.n_markers,
                "markers_used": list(self.markers_used), "n_inliers": self.n_inliers, "n_points": self.n_points,
                "rms_px": None if not math.isfinite(self.rms_px) else round(self.rms_px, 4), "method": self.method,
                "T_cam_obj": np.round(self.T_cam_obj, 9).tolist() if finite else None}


def _nan_pose() -> Array:
    return np.full((4, 4), np.nan)


def _rt_to_T(rvec: Any, tvec: Any) -> Array:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))[0]
    T[:3, 3] = np.asarray(tvec, dtype=float).reshape(3)
    return T


def _T_to_rt(T: Array) -> tuple[Array, Array]:
    return cv2.Rodrigues(T[:3, :3])[0], T[:3, 3].reshape(3, 1).copy()


def object_pose_from_marker(T_cam_marker: Array, T_obj_marker: Array) -> Array:
    """Eqs. (2)-(3), corrected (MATH.md S.5): ``T_cam_obj = T_cam_marker T_obj_marker^-1``.

    ``R_cam_obj = R_cam_marker R_obj_marker^T`` and ``o_cam_obj = o_cam_marker - R_cam_obj o_obj_marker``.
    """
    R_cm, o_cm = T_cam_marker[:3, :3], T_cam_marker[:3, 3]
    R_om, o_om = T_obj_marker[:3, :3], T_obj_marker[:3, 3]
    T = np.eye(4)
    T[:3, :3] = R_cm @ R_om.T
    T[:3, 3] = o_cm - T[:3, :3] @ o_om
    return T


def single_marker_poses(corners_norm: Array, size: float) -> list[tuple[Array, float]]:
    """Both IPPE-square solutions ``(T_cam_marker, rms)`` of one marker, best first.

    Args:
        corners_norm: ``(4, 2)`` corners TL, TR, BR, BL in the normalised image plane (undistorted).
        size: marker side (m).

    Returns:
        ``[(T_cam_marker, rms_normalised), ...]``; rms is in normalised units (multiply by f for px).
    """
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(marker_corner_points(size), corners_norm.reshape(4, 1, 2), _EYE3,
                                                None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    out = [(_rt_to_T(rvecs[i], tvecs[i]), float(np.asarray(errs).reshape(-1)[i])) for i in range(n)]
    return sorted(out, key=lambda x: x[1])


_SQUARE = np.float32([[-1, 1], [1, 1], [1, -1], [-1, -1]])
_MIDS_H = np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [0.0, -1.0, 1.0], [-1.0, 0.0, 1.0]])


def _image_contour(corners_norm: Array, out: Array) -> None:
    """Image contour points into ``out`` (8, 2): the corners and, through the marker homography, the mid-points."""
    out[:4] = corners_norm
    if out.shape[0] > 4:
        H = cv2.getPerspectiveTransform(_SQUARE, corners_norm.astype(np.float32))
        mids = _MIDS_H @ H.T
        out[4:] = mids[:, :2] / mids[:, 2:3]


def _residuals(T: Array, obj: Array, img: Array) -> tuple[Array, Array]:
    """Reprojection error norms (normalised units) and in-front mask of every point for pose T."""
    p = obj @ T[:3, :3].T + T[:3, 3]
    z = p[:, 2]
    front = z > 1e-9
    zs = np.where(front, z, 1.0)
    r = np.hypot(p[:, 0] / zs - img[:, 0], p[:, 1] / zs - img[:, 1])
    return np.where(front, r, np.inf), front


def estimate_object_pose(model: ObjectModel, camera: PinholeCamera, detections: MarkerDetections,
                         config: PoseConfig = PoseConfig(), image: NDArray[np.uint8] | None = None) -> PoseEstimate:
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
        k = [j for j, i in enumerate(ids) if int(i) == used[0]][0]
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


def estimate_object_pose_single_marker(model: ObjectModel, camera: PinholeCamera, detections: MarkerDetections,
                                       config: PoseConfig = PoseConfig(), marker_id: int | None = None) -> PoseEstimate:
    """Object pose from one marker only, eqs. (2)-(3) corrected (the paper's single-marker path).

    Uses ``marker_id``, or the largest detected marker of the object (in image area). The
    IPPE solution with the lower reprojection error is mapped to the object frame with
    :func:`object_pose_from_marker`; ``ambiguous`` is reported as in :func:`estimate_object_pose`.
    """
    t0 = time.perf_counter()
    cand = [k for k, i in enumerate(detections.ids) if int(i) in model.markers
            and (marker_id is None or int(i) == marker_id)]
    if not cand:
        return PoseEstimate(False, "no_markers", _nan_pose(), t_pose_s=time.perf_counter() - t0)

    def area(c: Array) -> float:
        x, y = c[:, 0], c[:, 1]
        return 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))

    k = max(cand, key=lambda j: area(detections.corners[j]))
    mid = int(detections.ids[k])
    m = model.markers[mid]
    c = camera.pixels_to_normalized(detections.corners[k])
    sols = single_marker_poses(c, m.size)
    f = 0.5 * (camera.fx + camera.fy)
    T = object_pose_from_marker(sols[0][0], m.T_obj_marker)
    r, front = _residuals(sols[0][0], marker_corner_points(m.size), c)
    rms_px = float(np.sqrt(np.mean(r ** 2)) * f)
    inl = r * f < config.inlier_threshold_px
    reason = ""
    if not np.all(front):
        reason = "behind_camera"
    elif not np.all(inl):
        reason = "high_reprojection_error"
    elif len(sols) == 2:
        differ = rotation_angle(sols[0][0][:3, :3].T @ sols[1][0][:3, :3]) > math.radians(2.0)
        if differ and sols[1][1] * f < config.ambiguity_ratio * max(sols[0][1] * f, config.noise_floor_px):
            reason = "ambiguous"
    return PoseEstimate(not reason, reason, T, len(cand), (mid,), int(inl.sum()), 4, rms_px, inl,
                        np.full(4, mid, dtype=np.int64), f"ippe:{mid}", t_pose_s=time.perf_counter() - t0)
