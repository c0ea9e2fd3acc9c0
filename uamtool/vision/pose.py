"""Object pose from markers: one marker (eqs. 2-3, corrected) and all markers at once (eq. 4 + PnP/RANSAC).

Single marker (docs/math.md S.5, erratum of eq. 2): with the marker pose ``T_cam_marker`` measured by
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
a planar set: docs/design.md, "Implementation notes"). The hypothesis with the most inliers (reprojection error below
the threshold, every point in front of the camera) wins, ties broken by the truncated squared
error; it is refined to the least-squares optimum on its inliers (Gauss-Newton, OpenCV's
Levenberg-Marquardt where that does not converge), the inliers are re-selected and it is refined again.

Per frame this runs in compiled scalar kernels and a few batched numpy expressions
(:mod:`uamtool.vision.pnp`, numba): IPPE written out, the hypotheses scored at once, Gauss-Newton, the
per-object constants packed once
(:attr:`ObjectModel.packed`). ``tests/vision/test_fast_path.py`` checks every accepted pose against
OpenCV's least-squares optimum on its inliers.
"""

from __future__ import annotations

import itertools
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
from uamtool.vision.pnp import contours_and_poses, refine_pose, score_poses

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
        """Object pose in the body frame, ``T_body_cam @ T_cam_obj`` (docs/math.md S.5, camera offset)."""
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
    """Eqs. (2)-(3), corrected (docs/math.md S.5): ``T_cam_obj = T_cam_marker T_obj_marker^-1``.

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


def _residuals(T: Array, obj: Array, img: Array) -> tuple[Array, Array]:
    """Reprojection error norms (normalised units) and in-front mask of every point for pose T."""
    p = obj @ T[:3, :3].T + T[:3, 3]
    z = p[:, 2]
    front = z > 1e-9
    zs = np.where(front, z, 1.0)
    r = np.hypot(p[:, 0] / zs - img[:, 0], p[:, 1] / zs - img[:, 1])
    return np.where(front, r, np.inf), front


def _lm(obj_h: Array, img_t: Array, A: Array) -> Array:
    """OpenCV's Levenberg-Marquardt from ``A`` (3, 4): the fallback when Gauss-Newton does not converge."""
    rvec, tvec = cv2.solvePnPRefineLM(np.ascontiguousarray(obj_h[:3].T).reshape(-1, 1, 3),
                                      np.ascontiguousarray(img_t.T).reshape(-1, 1, 2), _EYE3, None,
                                      cv2.Rodrigues(A[:3, :3])[0], A[:3, 3:].copy(), _LM_CRITERIA)
    out = np.empty((3, 4))
    out[:, :3] = cv2.Rodrigues(rvec)[0]
    out[:, 3] = tvec.reshape(3)
    return out


_LAST_ROW = np.array([[0.0, 0.0, 0.0, 1.0]])


def _to_T(A: Array) -> Array:
    return A if A.shape[0] == 4 else np.concatenate((A, _LAST_ROW))


def estimate_object_pose(model: ObjectModel, camera: PinholeCamera, detections: MarkerDetections,
                         config: PoseConfig = PoseConfig(), image: NDArray[np.uint8] | None = None) -> PoseEstimate:
    """Object pose ``T_cam_obj`` from detected marker corners (pixels, distorted as the camera sees them).

    Markers whose id is not in ``model`` are ignored. With the gray ``image`` the corners are
    re-measured on the marker edges (``config.refine_edges``). See the module docstring.
    """
    t0 = time.perf_counter()
    pk = model.packed
    prow = pk.row
    det_ids = detections.ids.tolist()
    keep = [k for k, i in enumerate(det_ids) if i in prow]
    if not keep:
        return PoseEstimate(False, "no_markers", _nan_pose(), t_pose_s=time.perf_counter() - t0)
    all_kept = len(keep) == len(det_ids)
    ids = det_ids if all_kept else [det_ids[k] for k in keep]
    corners_px = detections.corners if all_kept else detections.corners[keep]
    if image is not None and config.refine_edges:
        corners_norm, _ = refine_corners_on_edges(image, camera, corners_px, search_px=config.edge_search_px)
    else:
        corners_norm = camera.pixels_to_normalized(corners_px.reshape(-1, 2))
    n_markers = len(ids)
    npm = 8 if config.use_midpoints else 4
    rows = tuple(prow[i] for i in ids)
    # contour points in the object frame (eq. 4) and in each marker's own frame, and their marker ids
    obj_h, obj_in_marker, point_ids = pk.object_points(rows, npm)

    # Per marker: its image contour points and both IPPE-square poses T_cam_marker (compiled scalar math);
    # img_t (2, N), A_cm (2 M, 3, 4), rows 2k, 2k+1: marker k's two solutions
    halves = [0.5 * pk.size[r] for r in rows]
    img_t, A_cm, n_sols = contours_and_poses(corners_norm, np.array(halves), npm)
    n_points = img_t.shape[1]
    f = 0.5 * (camera.fx + camera.fy)
    th = config.inlier_threshold_px / f
    th2 = th * th

    # Hypotheses: both IPPE solutions of every marker, mapped to the object frame (eqs. 2-3) and
    # scored at once: the contour points in each marker's frame through that marker's poses.
    n_l, cost_l, good_l, r2_b, front_b = score_poses(A_cm, obj_in_marker, img_t, n_markers, npm, th)
    h_rows = [2 * k + j for k in range(n_markers) for j in range(n_sols[k])]
    # per hypothesis: [pose (3, 4), or its IPPE row until needed; name (None: IPPE); inlier points; truncated cost;
    #                  inlier markers; (squared errors, in-front masks) of its batch; its row there]
    scored: list[list[Any]] = [[h, None, n_l[h], cost_l[h], good_l[h], (r2_b, front_b), h]
                               for h in h_rows]

    def pose_of(s: list[Any]) -> Array:
        if isinstance(s[0], int):  # an IPPE hypothesis: T_cam_obj = T_cam_marker T_marker_obj (eqs. 2-3)
            s[0] = A_cm[s[0]] @ pk.T_marker_obj[rows[s[0] // 2]]
        return s[0]

    def ippe_errors(k: int) -> tuple[int, float, float]:
        """Marker k's better IPPE solution (0 or 1), the RMS corner error of that one and of the other (normalised)."""
        Pk = A_cm[2 * k:2 * k + 2] @ obj_in_marker[k, :, k * npm:k * npm + 4]
        d = Pk[:, :2] / Pk[:, 2:3] - img_t[:, k * npm:k * npm + 4]
        e0, e1 = np.sqrt(np.einsum("hij,hij->h", d, d) / 8.0).tolist()
        return (1, e1, e0) if e1 < e0 else (0, e0, e1)

    def best_of() -> list[Any]:
        return max(scored, key=lambda s: (s[2], -s[3]))

    def add(As: list[Array], names: list[str]) -> None:
        n_, cost_, good_, r2_, front_ = score_poses(np.stack(As), obj_h[None], img_t, n_markers, npm, th)
        scored.extend([A_, nm, n_[j], cost_[j], good_[j], (r2_, front_), j] for j, (A_, nm) in enumerate(zip(As, names)))

    if not scored:  # no marker gave a pose (degenerate quads)
        return PoseEstimate(False, "too_few_inliers", _nan_pose(), n_markers, (), 0, n_points, math.nan,
                            np.zeros(n_points, dtype=bool), point_ids.copy(), "", t_pose_s=time.perf_counter() - t0)
    best = best_of()
    if n_markers > 1 and best[2] < n_points:
        # Marker pairs: refine each marker's best solution on its own and one other marker's points.
        # A single 8 cm marker's rotation error, times the lever arm to the other marker, can push
        # that marker's points past the threshold although both agree.
        As, names = [], []
        for a, b in list(itertools.combinations(range(n_markers), 2))[:10]:
            if not n_sols[a]:
                continue
            sel = np.r_[a * npm:(a + 1) * npm, b * npm:(b + 1) * npm]
            start = pose_of(scored[h_rows.index(2 * a + ippe_errors(a)[0])])
            As.append(_lm(obj_h[:, sel], img_t[:, sel], start))
            names.append(f"pair:{ids[a]},{ids[b]}")
        if As:
            add(As, names)
            best = best_of()
    if n_markers > 1 and best[2] < n_points and n_points >= 4:
        try:
            ok, rvec, tvec, _ = cv2.solvePnPRansac(np.ascontiguousarray(obj_h[:3].T).reshape(-1, 1, 3),
                                                   img_t.T.copy().reshape(-1, 1, 2), _EYE3, None,
                                                   iterationsCount=config.ransac_iterations, reprojectionError=th,
                                                   confidence=0.999, flags=cv2.SOLVEPNP_AP3P)
        except cv2.error:
            ok = False
        if ok:
            add([np.concatenate((cv2.Rodrigues(rvec)[0], tvec.reshape(3, 1)), axis=1)], ["ransac-ap3p"])
            best = best_of()
    A, n_inl, good_m = pose_of(best), best[2], best[4]
    method = best[1] or f"ippe:{ids[best[6] // 2]}"  # (an IPPE hypothesis is named when it wins)
    r2_cur = best[5][0][best[6]]
    if n_inl == 0:
        reason = "behind_camera" if not any(s[5][1][s[6]].any() for s in scored) else "too_few_inliers"
        return PoseEstimate(False, reason, _to_T(A), n_markers, (), 0, n_points, math.nan,
                            np.zeros(n_points, dtype=bool), point_ids.copy(), method, t_pose_s=time.perf_counter() - t0)

    # Refine on the inliers (Gauss-Newton to the least-squares optimum, OpenCV's LM where it does
    # not converge), re-select them at the refined pose and refine again until the set is stable
    # (docs/math.md S.5 step 5). The pose returned is always the optimum on the inliers reported.
    for rounds_left in (2, 1, 0):
        if n_inl < 4:
            break
        everyone = n_inl == n_points
        sel = None if everyone else np.repeat(np.array(good_m), npm)
        res = refine_pose(obj_h, img_t, A) if everyone else refine_pose(obj_h[:, sel], img_t[:, sel], A)
        if res is not None and everyone:  # its squared errors are those of all points
            A, r2_cur = res
            good_new = tuple((r2_cur.reshape(n_markers, npm).max(axis=1) < th2).tolist())
            n_new = npm * sum(good_new)
        else:
            A = res[0] if res is not None else _lm(obj_h[:, sel] if sel is not None else obj_h,
                                                   img_t[:, sel] if sel is not None else img_t, A)
            ns, _, goods, r2s, _ = score_poses(A[None, :3], obj_h[None], img_t, n_markers, npm, th)
            n_new, good_new, r2_cur = ns[0], goods[0], r2s[0]
        if good_new == good_m or n_new < 4 or not rounds_left:
            break
        good_m, n_inl = good_new, n_new
    if n_inl == n_points:
        inl = np.ones(n_points, dtype=bool)
        rms_px = math.sqrt(float(r2_cur.sum()) / n_points) * f
    else:
        inl = np.repeat(np.array(good_m), npm)
        rms_px = math.sqrt(float(r2_cur[inl].sum()) / n_inl) * f
    used_set = {i for i, g in zip(ids, good_m) if g}
    used = tuple(sorted(used_set))
    reason = ""
    if n_inl < config.min_inliers:
        reason = "too_few_inliers"
    elif rms_px > config.max_rms_px:
        reason = "high_reprojection_error"
    elif len(used) == 1:
        k = ids.index(used[0])
        if n_sols[k] == 2:
            _, e_best, e_alt = ippe_errors(k)
            e_best, e_alt = e_best * f, e_alt * f
            differ = rotation_angle(A_cm[2 * k, :, :3].T @ A_cm[2 * k + 1, :, :3]) > math.radians(2.0)
            if differ and e_alt < config.ambiguity_ratio * max(e_best, config.noise_floor_px):
                reason = "ambiguous"
    if not reason and len(used_set) < len(set(ids)):
        # Another hypothesis supported as strongly, and as tightly, by a disjoint set of markers:
        # the markers disagree (e.g. one moved). A marker with a misdetected corner explains its
        # own points only loosely, and does not count. (With every marker used, none is disjoint.)
        floor = config.ambiguity_ratio * max(rms_px, config.noise_floor_px)
        for s in scored:
            n_o, cost_o = s[2], s[3]
            other = {i for i, g in zip(ids, s[4]) if g}
            if other and not other & used_set and n_o >= n_inl:
                rms_o = math.sqrt(max(cost_o - (n_points - n_o) * th2, 0.0) / n_o) * f
                if rms_o < floor:
                    reason = "inconsistent_markers"
                    break
    return PoseEstimate(not reason, reason, _to_T(A), n_markers, used, n_inl, n_points, rms_px, inl,
                        point_ids.copy(), method, t_pose_s=time.perf_counter() - t0)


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
