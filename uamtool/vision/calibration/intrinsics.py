"""Camera intrinsics from views of a chessboard or ChArUco pattern (``cv2.calibrateCameraExtended``,
``cv2.fisheye.calibrate``).

Every view gets its own RMS reprojection error; a view whose error exceeds ``outlier_factor``
times the median is flagged (and left out of a second solve when ``drop_outliers``). Every estimated
parameter comes with OpenCV's standard deviation, and a distortion coefficient whose standard
deviation exceeds its magnitude (for k3..k6: whose value is within :data:`SIGNIFICANT_SIGMA`
standard deviations of 0) gets a warning that names the fix (``--fix k3``).

Distortion models: ``plumb_bob`` (k1, k2, p1, p2, k3: OpenCV's default, ROS's ``plumb_bob``),
``rational`` (k1..k6 with p1, p2: ``CALIB_RATIONAL_MODEL``, ROS's ``rational_polynomial``) and
``fisheye`` (k1..k4 of the Kannala-Brandt equidistant model: ``cv2.fisheye.calibrate`` with
``CALIB_RECOMPUTE_EXTRINSIC | CALIB_FIX_SKEW``, ROS's ``equidistant``). ``cv2.fisheye.calibrate``
gives no standard deviations: for the fisheye model every estimated parameter's standard deviation is
unknown (NaN here, ``null`` in JSON), the result says so in a warning, and no coefficient gets the
"not determined" warning, which needs one.

Views in which the pattern is not found are kept as :class:`ViewResult` with ``found=False`` and
listed in :attr:`IntrinsicsResult.skipped` with the reason; a driver adds the files it could not read.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from uamtool.errors import CalibrationError
from uamtool.geometry import Array
from uamtool.vision.calibration.patterns import CalibrationPattern, PatternView
from uamtool.vision.camera import PinholeCamera

__all__ = ["CAMERA_MODEL", "DISTORTION_MODELS", "FISHEYE_FIXABLE", "FIXABLE", "IntrinsicsResult", "ViewResult",
           "calibrate_from_views", "calibrate_flags", "calibrate_intrinsics", "view_reprojection"]

MIN_VIEWS = 3
#: A higher-order coefficient (k3..k6) within this many standard deviations of 0 is not determined by the
#: views: OpenCV's standard deviation, estimated from the same few views, is itself optimistic.
SIGNIFICANT_SIGMA = 4.0

#: Distortion model name -> (base flags, coefficient names in OpenCV's order). The fisheye flags are
#: ``cv2.fisheye.CALIB_*`` (a different numbering from ``cv2.CALIB_*``).
DISTORTION_MODELS: dict[str, tuple[int, tuple[str, ...]]] = {
    "plumb_bob": (0, ("k1", "k2", "p1", "p2", "k3")),
    "rational": (cv2.CALIB_RATIONAL_MODEL, ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")),
    "fisheye": (cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW, ("k1", "k2", "k3", "k4")),
}
#: ``PinholeCamera.distortion_model`` (ROS name) of each model.
CAMERA_MODEL = {"plumb_bob": "plumb_bob", "rational": "rational_polynomial", "fisheye": "equidistant"}
#: What ``fix`` may name -> the ``cv2.CALIB_*`` flag that holds it (at 0, or at the initial guess for the
#: principal point and aspect ratio).
FIXABLE: dict[str, int] = {
    "k1": cv2.CALIB_FIX_K1, "k2": cv2.CALIB_FIX_K2, "k3": cv2.CALIB_FIX_K3, "k4": cv2.CALIB_FIX_K4,
    "k5": cv2.CALIB_FIX_K5, "k6": cv2.CALIB_FIX_K6, "tangential": cv2.CALIB_ZERO_TANGENT_DIST,
    "principal_point": cv2.CALIB_FIX_PRINCIPAL_POINT, "aspect": cv2.CALIB_FIX_ASPECT_RATIO,
}
#: What ``fix`` may name with the fisheye model -> its ``cv2.fisheye.CALIB_*`` flag.
FISHEYE_FIXABLE: dict[str, int] = {
    "k1": cv2.fisheye.CALIB_FIX_K1, "k2": cv2.fisheye.CALIB_FIX_K2, "k3": cv2.fisheye.CALIB_FIX_K3,
    "k4": cv2.fisheye.CALIB_FIX_K4, "principal_point": cv2.fisheye.CALIB_FIX_PRINCIPAL_POINT,
}
_FIXES_COEFFS = {"tangential": ("p1", "p2")}
FISHEYE_NO_STD = ("fisheye: OpenCV's fisheye calibration gives no standard deviations; the uncertainty of every "
                  "parameter is unknown (std n/a)")


def calibrate_flags(model: str = "plumb_bob", fix: Sequence[str] = ()) -> int:
    """The ``cv2.CALIB_*`` flags of a distortion model with the named parameters held fixed.

    Raises:
        CalibrationError: an unknown model or parameter name (the message lists the valid ones).
    """
    if model not in DISTORTION_MODELS:
        raise CalibrationError(f"unknown distortion model {model!r} (use one of: {', '.join(DISTORTION_MODELS)})")
    flags, coeffs = DISTORTION_MODELS[model]
    fixable = _fixable(model)
    for name in fix:
        if name not in fixable or (name.startswith("k") and name not in coeffs):
            valid = [n for n in fixable if not n.startswith("k") or n in coeffs]
            raise CalibrationError(f"cannot fix {name!r} with the {model} model (fixable: {', '.join(valid)})")
        flags |= fixable[name]
    return flags


def _fixable(model: str) -> dict[str, int]:
    return FISHEYE_FIXABLE if model == "fisheye" else FIXABLE


def _fixed_names(flags: int, model: str = "plumb_bob") -> set[str]:
    names = {n for n, f in _fixable(model).items() if flags & f}
    for n, coeffs in _FIXES_COEFFS.items():
        if n in names:
            names.update(coeffs)
    return names


@dataclass(frozen=True, eq=False)
class ViewResult:
    """One input view: whether the pattern was found, its point count, RMS error (px), outlier flag."""

    name: str
    found: bool
    n_points: int = 0
    rms_px: float = math.nan
    outlier: bool = False
    used: bool = False
    T_cam_board: Array | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "found": self.found, "n_points": self.n_points,
                "rms_px": None if not math.isfinite(self.rms_px) else round(self.rms_px, 4),
                "outlier": self.outlier, "used": self.used}


@dataclass(frozen=True, eq=False)
class IntrinsicsResult:
    """Calibrated camera, overall RMS (px, OpenCV's), per-view results and the pattern used."""

    camera: PinholeCamera
    rms_px: float
    views: tuple[ViewResult, ...]
    pattern: str
    flags: int = 0
    std_intrinsics: Array = field(default_factory=lambda: np.full(4, np.nan))
    pattern_views: tuple[PatternView | None, ...] = field(default=(), repr=False, compare=False)
    #: name -> (value, standard deviation) of every parameter: fx, fy, cx, cy (px), then the distortion
    #: coefficients of the model; a fixed parameter has standard deviation 0.
    parameters: dict[str, tuple[float, float]] = field(default_factory=dict)
    model: str = "plumb_bob"
    warnings: tuple[str, ...] = ()
    #: (image name, reason) of every input not used: no pattern found, too few corners, or (added by the
    #: driver) a file that could not be read.
    skipped: tuple[tuple[str, str], ...] = ()

    @property
    def n_used(self) -> int:
        return sum(v.used for v in self.views)

    @property
    def outliers(self) -> list[str]:
        return [v.name for v in self.views if v.outlier]

    def to_dict(self) -> dict[str, Any]:
        return {"pattern": self.pattern, "model": self.model, "rms_px": round(self.rms_px, 5),
                "camera": self.camera.to_dict(),
                "std_fx_fy_cx_cy": [None if not math.isfinite(v) else round(float(v), 5) for v in self.std_intrinsics],
                "parameters": {n: {"value": v, "std": None if not math.isfinite(sd) else sd}
                               for n, (v, sd) in self.parameters.items()},
                "warnings": list(self.warnings),
                "skipped": [{"image": n, "reason": r} for n, r in self.skipped],
                "n_views": len(self.views), "n_used": self.n_used, "outliers": self.outliers,
                "views": [v.to_dict() for v in self.views]}


def view_reprojection(camera: PinholeCamera, view: PatternView) -> tuple[float, Array]:
    """RMS reprojection error (px) of the best board pose for one view with fixed intrinsics, and that pose.

    A fisheye (equidistant) camera: the pose from the undistorted points (``K = I``), reprojected with
    ``cv2.fisheye.projectPoints``.
    """
    if camera.is_fisheye:
        return _fisheye_view_reprojection(camera, view)
    ok, rvec, tvec = cv2.solvePnP(view.object_points, view.image_points, camera.K, camera.distortion,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return math.inf, np.eye(4)
    rvec, tvec = cv2.solvePnPRefineLM(view.object_points, view.image_points, camera.K, camera.distortion, rvec, tvec)
    proj = cv2.projectPoints(view.object_points, rvec, tvec, camera.K, camera.distortion)[0].reshape(-1, 2)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.reshape(3)
    return float(np.sqrt(np.mean(np.sum((proj - view.image_points) ** 2, axis=1)))), T


def _fisheye_view_reprojection(camera: PinholeCamera, view: PatternView) -> tuple[float, Array]:
    obj = np.ascontiguousarray(view.object_points, dtype=float).reshape(-1, 3)
    s = camera.pixels_to_normalized(view.image_points)
    eye, none = np.eye(3), np.zeros(0)
    ok, rvec, tvec = cv2.solvePnP(obj, s, eye, none, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return math.inf, np.eye(4)
    rvec, tvec = cv2.solvePnPRefineLM(obj, s, eye, none, rvec, tvec)
    proj = cv2.fisheye.projectPoints(obj.reshape(-1, 1, 3), rvec, tvec, camera.K, camera.distortion)[0].reshape(-1, 2)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.reshape(3)
    return float(np.sqrt(np.mean(np.sum((proj - view.image_points) ** 2, axis=1)))), T


def calibrate_from_views(views: Sequence[PatternView | None], names: Sequence[str], image_size: tuple[int, int],
                         pattern: CalibrationPattern, *, flags: int | None = None, model: str = "plumb_bob",
                         fix: Sequence[str] = (), outlier_factor: float = 3.0, drop_outliers: bool = False,
                         name: str = "camera") -> IntrinsicsResult:
    """Calibrate from detected views (``None`` for images without the pattern).

    Args:
        image_size: ``(width, height)`` in px.
        flags: raw ``cv2.CALIB_*`` flags (``cv2.fisheye.CALIB_*`` with ``model="fisheye"``); when None
            they come from ``model`` and ``fix`` (:func:`calibrate_flags`). Other than with fisheye, the
            model follows the flags (``CALIB_RATIONAL_MODEL``).
        model: ``plumb_bob``, ``rational`` or ``fisheye`` (:data:`DISTORTION_MODELS`).
        fix: parameters held fixed (:data:`FIXABLE`: ``k1``..``k6``, ``tangential``, ``principal_point``, ``aspect``;
            fisheye: :data:`FISHEYE_FIXABLE`, ``k1``..``k4`` and ``principal_point``).
        outlier_factor: flag views whose RMS exceeds this multiple of the median view RMS.
        drop_outliers: recalibrate without the flagged views.

    Raises:
        CalibrationError: fewer than 3 usable views (names the images without the pattern).
    """
    if flags is None:
        flags = calibrate_flags(model, fix)
    elif model != "fisheye":
        model = "rational" if flags & cv2.CALIB_RATIONAL_MODEL else "plumb_bob"
    coeff_names = DISTORTION_MODELS[model][1]
    fisheye = model == "fisheye"
    usable = [k for k, v in enumerate(views) if v is not None and len(v.image_points) >= pattern.min_points]
    if len(usable) < MIN_VIEWS:
        missing = [names[k] for k, v in enumerate(views) if k not in usable]
        shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        raise CalibrationError(f"{pattern.spec}: found in {len(usable)} of {len(views)} images, need at least "
                               f"{MIN_VIEWS} views" + (f"; no pattern in {shown}" if missing else "")
                               + " (check the pattern size: a chessboard is given by its inner corners)")

    def solve(idx: list[int]) -> tuple[float, Array, Array, Array]:
        if fisheye:
            return solve_fisheye(idx)
        obj = [views[k].object_points.astype(np.float32) for k in idx]  # type: ignore[union-attr]
        img = [views[k].image_points.astype(np.float32).reshape(-1, 1, 2) for k in idx]  # type: ignore[union-attr]
        try:
            rms, K, D, _, _, std_in, _, _ = cv2.calibrateCameraExtended(obj, img, image_size, None, None, flags=flags)
        except cv2.error as exc:
            raise CalibrationError(f"{pattern.spec}: OpenCV calibrateCamera failed "
                                   f"({str(exc).strip().splitlines()[-1]})") from None
        return float(rms), K, D.reshape(-1), std_in.reshape(-1)

    def solve_fisheye(idx: list[int]) -> tuple[float, Array, Array, Array]:
        obj = [views[k].object_points.astype(np.float64).reshape(-1, 1, 3) for k in idx]  # type: ignore[union-attr]
        img = [views[k].image_points.astype(np.float64).reshape(-1, 1, 2) for k in idx]  # type: ignore[union-attr]
        try:
            rms, K, D, _, _ = cv2.fisheye.calibrate(obj, img, image_size, np.eye(3), np.zeros(4), flags=flags,
                                                    criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
                                                              100, 1e-12))
        except cv2.error as exc:
            raise CalibrationError(f"{pattern.spec}: OpenCV fisheye.calibrate failed "
                                   f"({str(exc).strip().splitlines()[-1]})") from None
        # no covariance from cv2.fisheye.calibrate: the standard deviations are unknown, never invented
        return float(rms), K, D.reshape(-1), np.full(4 + len(coeff_names), np.nan)

    def camera(K: Array, D: Array) -> PinholeCamera:
        return PinholeCamera(K, D[:len(coeff_names)], image_size[0], image_size[1], name, CAMERA_MODEL[model])

    rms, K, D, std = solve(usable)
    cam = camera(K, D)
    per_view = {k: view_reprojection(cam, views[k]) for k in usable}  # type: ignore[arg-type]
    med = float(np.median([e for e, _ in per_view.values()]))
    flagged = {k for k, (e, _) in per_view.items() if e > outlier_factor * max(med, 1e-3)}
    used = set(usable)
    if drop_outliers and flagged and len(usable) - len(flagged) >= MIN_VIEWS:
        used = set(usable) - flagged
        rms, K, D, std = solve(sorted(used))
        cam = camera(K, D)
        per_view = {k: view_reprojection(cam, views[k]) for k in usable}  # type: ignore[arg-type]
    results = []
    skipped = tuple((names[k], "no pattern found" if v is None else
                     f"only {len(v.image_points)} pattern points (need {pattern.min_points})")
                    for k, v in enumerate(views) if k not in usable)
    for k, v in enumerate(views):
        if k in per_view:
            e, T = per_view[k]
            results.append(ViewResult(names[k], True, len(v.image_points), e, k in flagged, k in used, T))  # type: ignore[union-attr]
        else:
            results.append(ViewResult(names[k], v is not None, 0 if v is None else len(v.image_points)))
    # OpenCV's order: fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6, ...; D is k1, k2, p1, p2, k3, k4, k5, k6
    # (fisheye: all NaN, in the order of coeff_names)
    std_names = coeff_names if fisheye else ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
    std_coeffs = dict(zip(std_names, std[4:4 + len(std_names)].tolist()))
    fixed = _fixed_names(flags, model)
    parameters = {n: (float(v), float(sd)) for n, v, sd in zip(("fx", "fy", "cx", "cy"), (cam.fx, cam.fy, cam.cx, cam.cy),
                                                                 std[:4].tolist())}
    if fisheye and "principal_point" in fixed:
        for n in ("cx", "cy"):
            parameters[n] = (parameters[n][0], 0.0)
    warnings = [FISHEYE_NO_STD] if fisheye else []
    for n, v in zip(coeff_names, cam.distortion.tolist()):
        sd = 0.0 if n in fixed else float(std_coeffs[n])
        parameters[n] = (float(v), sd)
        limit = SIGNIFICANT_SIGMA * sd if n in ("k3", "k4", "k5", "k6") else sd
        # not significant (within the limit of 0) while its uncertainty is material: a well-determined ~0 is fine
        if n not in fixed and math.isfinite(sd) and limit > abs(v) and sd > 1e-2:
            warnings.append(f"{n} = {v:.3g} \u00b1 {sd:.2g}: too few or too similar views to determine it "
                            f"({len(used)} used); use --fix {'tangential' if n in ('p1', 'p2') else n}")
    return IntrinsicsResult(cam, rms, tuple(results), pattern.spec, flags, std[:4], tuple(views), parameters, model,
                            tuple(warnings), skipped)


def calibrate_intrinsics(images: Sequence[NDArray[Any]], names: Sequence[str], pattern: CalibrationPattern, *,
                         flags: int | None = None, model: str = "plumb_bob", fix: Sequence[str] = (),
                         outlier_factor: float = 3.0, drop_outliers: bool = False) -> IntrinsicsResult:
    """Detect ``pattern`` in every image and calibrate (see :func:`calibrate_from_views`).

    Raises:
        CalibrationError: images of different sizes (naming the first that differs), or < 3 views.
    """
    if not images:
        raise CalibrationError("no images given")
    size = (images[0].shape[1], images[0].shape[0])
    for img, n in zip(images, names):
        if (img.shape[1], img.shape[0]) != size:
            raise CalibrationError(f"{n}: image is {img.shape[1]}x{img.shape[0]}, the first image is "
                                   f"{size[0]}x{size[1]}; calibrate one camera resolution at a time")
    views = [pattern.detect(img) for img in images]
    return calibrate_from_views(views, names, size, pattern, flags=flags, model=model, fix=fix,
                                outlier_factor=outlier_factor, drop_outliers=drop_outliers)
