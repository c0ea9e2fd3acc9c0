"""Pinhole camera with OpenCV distortion (plumb_bob, rational, equidistant), and the ROS ``camera_info`` YAML format.

The normalised image plane of eq. (1) is ``s = [x/z, y/z]`` of a point ``p_cam`` in the optical
frame (z forward, x right, y down); pixels are ``[u, v, 1] = K [distort(s), 1]`` with one of the
distortion models of ROS ``camera_info`` (``distortion_model``):

* ``plumb_bob``: ``(k1, k2, p1, p2, k3)``, OpenCV's default (``cv2.projectPoints``);
* ``rational_polynomial``: ``(k1, k2, p1, p2, k3, k4, k5, k6)`` (``cv2.CALIB_RATIONAL_MODEL``);
* ``equidistant``: ``(k1, k2, k3, k4)``, the Kannala-Brandt fisheye model of ``cv2.fisheye``:
  with ``r = |s|`` and ``theta = atan(r)``, ``distort(s) = s theta_d / r`` where
  ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``. With all four
  coefficients 0 it is still not the ideal pinhole (``theta_d = atan(r) != r``).

Pixel centres are at integer coordinates (OpenCV).

``camera_info`` YAML is the format of ROS ``camera_calibration_parsers`` (``image_width``,
``camera_matrix: {rows, cols, data}``, ``distortion_model``, ...). Parsing takes the text, never
a path, and uses a safe YAML loader; the caller names the source for error messages.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike

from uamtool.errors import InputError
from uamtool.geometry import Array

__all__ = ["PinholeCamera"]

#: ROS ``distortion_model`` names read; ``none`` and the empty string are plumb_bob (all zeros when no
#: coefficients are given).
_DIST_MODELS = ("plumb_bob", "rational_polynomial", "equidistant", "none", "")
#: Newton iterations of the inverse distortion (``cv2.undistortPoints``, ``cv2.fisheye.undistortPoints``).
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-10)


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """Intrinsics ``K`` (3x3), ``distortion`` coefficients, image ``width`` x ``height`` (px).

    Attributes:
        K: camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``.
        distortion: plumb_bob ``(k1, k2, p1, p2, k3)`` (4 values are padded with k3 = 0), rational
            ``(k1, k2, p1, p2, k3, k4, k5, k6)`` or equidistant ``(k1, k2, k3, k4)``; all zeros and
            plumb_bob for an ideal camera.
        width, height: image size in pixels.
        name: camera name (``camera_name`` in camera_info YAML).
        distortion_model: ``plumb_bob`` (the default), ``rational_polynomial`` or ``equidistant``
            (ROS names). Unless it is ``equidistant`` the model follows the number of coefficients:
            5 are plumb_bob, 8 rational_polynomial.
    """

    K: Array
    distortion: Array = field(default_factory=lambda: np.zeros(5))
    width: int = 640
    height: int = 480
    name: str = "camera"
    distortion_model: str = "plumb_bob"

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        if K.shape != (3, 3):
            raise InputError(f"camera matrix must be 3x3, got shape {K.shape}")
        D = np.asarray(self.distortion, dtype=float).reshape(-1)
        model = self.distortion_model or "plumb_bob"
        if model not in _DIST_MODELS:
            raise InputError(f"distortion model {model!r} is not supported (plumb_bob, rational_polynomial or "
                             "equidistant)")
        if model == "equidistant":
            if D.size != 4:
                raise InputError(f"equidistant distortion must have 4 coefficients (k1 k2 k3 k4), got {D.size}")
        else:
            if D.size == 4:
                D = np.concatenate([D, [0.0]])
            if D.size not in (5, 8):
                raise InputError(f"distortion must have 4, 5 or 8 coefficients (plumb_bob k1 k2 p1 p2 k3), "
                                 f"got {D.size}")
            model = "plumb_bob" if D.size == 5 else "rational_polynomial"
        if not (K[0, 0] > 0 and K[1, 1] > 0 and np.all(np.isfinite(K)) and np.all(np.isfinite(D))):
            raise InputError(f"camera matrix needs finite fx, fy > 0, got fx={K[0, 0]} fy={K[1, 1]}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "distortion", D)
        object.__setattr__(self, "distortion_model", model)
        # the equidistant model bends every ray off the axis even with k1..k4 = 0 (theta_d = atan(r))
        object.__setattr__(self, "_distorted", model == "equidistant" or bool(np.any(D != 0.0)))
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    # ---------------------------------------------------------------- properties
    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def has_distortion(self) -> bool:
        """Whether pixels differ from ``K [s, 1]`` (always for the equidistant model)."""
        return self._distorted  # type: ignore[attr-defined, no-any-return]

    @property
    def is_fisheye(self) -> bool:
        """Whether the distortion is the equidistant (``cv2.fisheye``) model."""
        return self.distortion_model == "equidistant"

    @cached_property
    def max_pixel(self) -> Array:
        """``(width - 0.5, height - 0.5)``: the far edges of the image in pixel coordinates (pixel centres integer)."""
        return np.array([self.width - 0.5, self.height - 0.5])

    @cached_property
    def max_pixel_8(self) -> Array:
        """:attr:`max_pixel` repeated for the four corners of a marker, ``(8,)`` as ``[u0, v0, u1, v1, ...]``."""
        return np.tile(self.max_pixel, 4)

    # constants of the per-point conversions
    @cached_property
    def _K2T(self) -> Array:
        return self.K[:2, :2].T.copy()

    @cached_property
    def _c(self) -> Array:
        return self.K[:2, 2].copy()

    @cached_property
    def _f(self) -> Array:
        return np.array([self.K[0, 0], self.K[1, 1]])

    # ---------------------------------------------------------------- eq. (1)
    def project(self, p_cam: ArrayLike) -> Array:
        """Pixels ``(N, 2)`` of points ``p_cam`` ``(N, 3)`` in the optical frame (eq. 1 + K + distortion)."""
        p = np.asarray(p_cam, dtype=float).reshape(-1, 3)
        s = p[:, :2] / p[:, 2:3]
        return self.normalized_to_pixels(s)

    def normalized_to_pixels(self, s: ArrayLike) -> Array:
        """Pixels of normalised image-plane points ``s = [x/z, y/z]`` ``(N, 2)`` (distortion applied)."""
        s = np.asarray(s, dtype=float).reshape(-1, 2)
        if self.is_fisheye:
            k = self.distortion
            r = np.hypot(s[:, 0], s[:, 1])
            theta = np.arctan(r)
            t2 = theta * theta
            theta_d = theta * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))
            # as cv::fisheye::projectPoints: scale 1 on the axis (r <= 1e-8)
            scale = np.divide(theta_d, r, out=np.ones_like(r), where=r > 1e-8)
            s = s * scale[:, None]
        elif self.has_distortion:
            x, y = s[:, 0], s[:, 1]
            k = self.distortion
            r2 = x * x + y * y
            radial = 1 + k[0] * r2 + k[1] * r2 * r2 + k[4] * r2 ** 3
            if k.size == 8:
                radial = radial / (1 + k[5] * r2 + k[6] * r2 * r2 + k[7] * r2 ** 3)
            xd = x * radial + 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x)
            yd = y * radial + k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y
            s = np.stack([xd, yd], axis=1)
        return s @ self._K2T + self._c

    def pixels_to_normalized(self, uv: ArrayLike) -> Array:
        """Normalised image-plane points ``(N, 2)`` of pixels ``(N, 2)``: ``K^-1 [u, v, 1]``, undistorted.

        Equidistant: ``cv2.fisheye.undistortPoints``, which inverts ``theta_d`` only up to ``pi / 2``
        (it clamps there), i.e. within the field of view where ``theta_d`` grows with ``theta``.
        """
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        if uv.shape[0] == 0:
            return uv.copy()
        if self.is_fisheye:
            out = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.distortion, None, None, None,
                                              _UNDISTORT_CRITERIA)
            return out.reshape(-1, 2).astype(float)
        if self.has_distortion:
            out = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.distortion, None, None, None,
                                      _UNDISTORT_CRITERIA)
            return out.reshape(-1, 2).astype(float)
        return (uv - self._c) / self._f

    def back_project(self, uv: ArrayLike, depth: ArrayLike | float = 1.0) -> Array:
        """Points ``(N, 3)`` in the optical frame for pixels ``uv`` at depth ``z`` (m); the ray when z = 1."""
        s = self.pixels_to_normalized(uv)
        z = np.broadcast_to(np.asarray(depth, dtype=float), (s.shape[0],))
        return np.column_stack([s * z[:, None], z])

    def scaled(self, factor: float) -> PinholeCamera:
        """The same camera for an image resized by ``factor`` (pixel-centre convention kept)."""
        K = self.K.copy()
        K[0, 0] *= factor
        K[1, 1] *= factor
        K[0, 2] = (K[0, 2] + 0.5) * factor - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * factor - 0.5
        return PinholeCamera(K, self.distortion, round(self.width * factor), round(self.height * factor), self.name,
                             self.distortion_model)

    # ---------------------------------------------------------------- constructors
    @classmethod
    def from_description(cls, camera: Any) -> PinholeCamera:
        """From a :class:`uamtool.model.description.CameraDescription`."""
        return cls(np.asarray(camera.K, dtype=float), np.asarray(camera.distortion, dtype=float),
                   int(camera.width), int(camera.height),
                   distortion_model=str(getattr(camera, "distortion_model", "plumb_bob") or "plumb_bob"))

    @classmethod
    def from_camera_info(cls, msg: Any) -> PinholeCamera:
        """From a ``sensor_msgs/CameraInfo``-like object (ROS 1 ``K``/``D`` or ROS 2 ``k``/``d``) or a dict.

        Raises:
            InputError: when K is missing or not 9 values, or the distortion model is unsupported.
        """
        get = (lambda k: msg.get(k)) if isinstance(msg, Mapping) else (lambda k: getattr(msg, k, None))
        K = get("k") if get("k") is not None else get("K")
        D = get("d") if get("d") is not None else get("D")
        model = get("distortion_model") or "plumb_bob"
        if K is None:
            raise InputError("CameraInfo has no K/k field")
        K = np.asarray(K, dtype=float).reshape(-1)
        if K.size != 9:
            raise InputError(f"CameraInfo K must have 9 values, got {K.size}")
        if model not in _DIST_MODELS:
            raise InputError(f"CameraInfo distortion_model {model!r} is not supported (plumb_bob, "
                             "rational_polynomial or equidistant)")
        D = _no_coefficients(model) if D is None or len(D) == 0 else np.asarray(D, dtype=float).reshape(-1)
        frame = ""
        header = get("header")
        if header is not None:
            frame = str(getattr(header, "frame_id", "") or "")
        try:
            return cls(K.reshape(3, 3), D, int(get("width") or 0), int(get("height") or 0), frame or "camera", model)
        except InputError as exc:
            raise InputError(f"CameraInfo: {exc}") from None

    # ---------------------------------------------------------------- camera_info YAML
    @classmethod
    def from_yaml(cls, text: str, source: str = "<string>") -> PinholeCamera:
        """Parse ROS camera_info YAML (camera_calibration_parsers) or OpenCV ``camera_matrix`` YAML.

        The OpenCV FileStorage form (``%YAML:1.0``, ``!!opencv-matrix``, keys ``camera_matrix``
        and ``distortion_coefficients``, optional ``image_width``/``image_height``) is read with
        ``cv2.FileStorage`` from memory. Everything else goes through a safe YAML loader.

        Raises:
            InputError: naming ``source`` and the field, e.g. ``camera_matrix is 2x3, expected 3x3``.
        """
        if text.lstrip().startswith("%YAML:1.0") or "!!opencv-matrix" in text:
            return cls._from_opencv_yaml(text, source)
        doc = _safe_yaml(text, source)
        if not isinstance(doc, dict):
            raise InputError(f"{source}: not a camera_info YAML mapping")
        K = _yaml_matrix(doc, "camera_matrix", (3, 3), source, required=True)
        model = str(doc.get("distortion_model", "plumb_bob") or "plumb_bob")
        if model not in _DIST_MODELS:
            raise InputError(f"{source}: distortion_model {model!r} is not supported (use plumb_bob, "
                             "rational_polynomial or equidistant)")
        D = _yaml_matrix(doc, "distortion_coefficients", None, source, required=False)
        D = _no_coefficients(model) if D is None or D.size == 0 else D.reshape(-1)
        if model == "equidistant" and D.size != 4:
            raise InputError(f"{source}: distortion_coefficients has {D.size} values, expected 4 for equidistant "
                             "(k1 k2 k3 k4)")
        if D.size not in (4, 5, 8):
            raise InputError(f"{source}: distortion_coefficients has {D.size} values, expected 5 (k1 k2 p1 p2 k3)")
        width, height = doc.get("image_width", 0), doc.get("image_height", 0)
        if not isinstance(width, int) or not isinstance(height, int) or width < 0 or height < 0:
            raise InputError(f"{source}: image_width/image_height must be non-negative integers")
        try:
            return cls(K, D, width, height, str(doc.get("camera_name", "camera") or "camera"), model)
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None

    @classmethod
    def _from_opencv_yaml(cls, text: str, source: str) -> PinholeCamera:
        try:
            fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
        except cv2.error as exc:
            raise InputError(f"{source}: not a readable OpenCV YAML file ({str(exc).strip().splitlines()[-1]})") from None
        try:
            K = fs.getNode("camera_matrix").mat()
            D = fs.getNode("distortion_coefficients").mat()
            w = fs.getNode("image_width")
            h = fs.getNode("image_height")
            width = int(w.real()) if not w.empty() else 0
            height = int(h.real()) if not h.empty() else 0
        finally:
            fs.release()
        if K is None:
            raise InputError(f"{source}: no camera_matrix matrix")
        if K.shape != (3, 3):
            raise InputError(f"{source}: camera_matrix is {K.shape[0]}x{K.shape[1]}, expected 3x3")
        D = np.zeros(5) if D is None else D.reshape(-1)
        try:
            return cls(K.astype(float), D.astype(float), width, height)
        except InputError as exc:
            raise InputError(f"{source}: {exc}") from None

    def to_yaml(self) -> str:
        """ROS camera_info YAML text (camera_calibration_parsers layout; P = [K | 0], R = I)."""
        P = np.hstack([self.K, np.zeros((3, 1))])

        def mat(name: str, M: Array) -> str:
            rows, cols = (1, M.size) if M.ndim == 1 else M.shape
            data = ", ".join(_fmt(v) for v in M.reshape(-1))
            return f"{name}:\n  rows: {rows}\n  cols: {cols}\n  data: [{data}]\n"

        return (f"image_width: {self.width}\nimage_height: {self.height}\ncamera_name: {json.dumps(self.name)}\n"
                + mat("camera_matrix", self.K)
                + f"distortion_model: {self.distortion_model}\n"
                + mat("distortion_coefficients", self.distortion)
                + mat("rectification_matrix", np.eye(3))
                + mat("projection_matrix", P))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy, "cx": self.cx,
                "cy": self.cy, "K": self.K.tolist(), "distortion": self.distortion.tolist(),
                "distortion_model": self.distortion_model}


def _no_coefficients(model: str) -> Array:
    """The coefficients of a camera_info that gives none: zeros of the model's length."""
    return np.zeros(4 if model == "equidistant" else 5)


def _fmt(v: float) -> str:
    return repr(float(v)) if math.isfinite(v) else "0.0"


def _safe_yaml(text: str, source: str) -> Any:
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    try:
        return YAML(typ="safe", pure=True).load(io.StringIO(text))
    except YAMLError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{source}: not valid YAML ({first})") from None


def _yaml_matrix(doc: dict[str, Any], key: str, shape: tuple[int, int] | None, source: str, *,
                 required: bool) -> Array | None:
    node = doc.get(key)
    if node is None:
        if required:
            raise InputError(f"{source}: missing {key}")
        return None
    if isinstance(node, list):
        rows, cols, data = None, None, node
    elif isinstance(node, dict):
        rows, cols, data = node.get("rows"), node.get("cols"), node.get("data")
    else:
        raise InputError(f"{source}: {key} must be a mapping with rows, cols, data")
    if not isinstance(data, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in data):
        raise InputError(f"{source}: {key}.data must be a list of numbers")
    M = np.asarray(data, dtype=float)
    if rows is not None and cols is not None:
        if not isinstance(rows, int) or not isinstance(cols, int) or rows * cols != M.size:
            raise InputError(f"{source}: {key} says {rows}x{cols} but has {M.size} values")
        M = M.reshape(rows, cols)
    if shape is not None:
        if M.ndim == 1 and M.size == shape[0] * shape[1] and rows is None:
            M = M.reshape(shape)
        if M.shape != shape:
            got = f"{M.shape[0]}x{M.shape[1]}" if M.ndim == 2 else f"{M.size} values"
            raise InputError(f"{source}: {key} is {got}, expected {shape[0]}x{shape[1]}")
    return M
