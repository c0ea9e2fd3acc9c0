"""Square fiducial markers: dictionaries (ArUco, AprilTag, custom) and detection.

Detection wraps ``cv2.aruco.ArucoDetector`` (OpenCV >= 4.7 API; the old free functions are gone in
OpenCV 5). Corners come in OpenCV order TL, TR, BR, BL of the marker (docs/conventions.md: the
marker frame has its origin at the centre, z out of the face, corners at ``(-a/2, a/2)``,
``(a/2, a/2)``, ``(a/2, -a/2)``, ``(-a/2, -a/2)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from uamtool.errors import InputError
from uamtool.geometry import Array

__all__ = [
    "REFINEMENT_METHODS",
    "MarkerDetections",
    "MarkerDetector",
    "detector_parameters_from_yaml",
    "dictionary_from_yaml",
    "get_dictionary",
    "predefined_dictionary_names",
    "to_gray",
]

REFINEMENT_METHODS = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}


def predefined_dictionary_names() -> list[str]:
    """Names accepted by :func:`get_dictionary` (``DICT_4X4_50`` ... ``DICT_APRILTAG_36h11``)."""
    names = [n for n in dir(cv2.aruco) if n.startswith("DICT_") and isinstance(getattr(cv2.aruco, n), int)]
    # OpenCV exposes both DICT_APRILTAG_36h11 and DICT_APRILTAG_36H11; list one spelling of each.
    seen: dict[int, str] = {}
    for n in sorted(names):
        seen.setdefault(getattr(cv2.aruco, n), n)
    return sorted(seen.values())


def get_dictionary(name: str) -> cv2.aruco.Dictionary:
    """A predefined dictionary by name, case-insensitive, ``DICT_`` prefix optional.

    Examples: ``DICT_4X4_50``, ``6x6_250``, ``DICT_APRILTAG_36h11``, ``apriltag_36h11``, ``ARUCO_ORIGINAL``.

    Raises:
        InputError: for an unknown name, listing the valid ones.
    """
    key = name.strip().upper()
    if not key.startswith("DICT_"):
        key = "DICT_" + key
    value = getattr(cv2.aruco, key, None)
    if not isinstance(value, int):
        raise InputError(f"unknown marker dictionary {name!r}; use one of {', '.join(predefined_dictionary_names())} "
                         "or --dict-file for a custom one")
    return cv2.aruco.getPredefinedDictionary(value)


def dictionary_from_yaml(text: str, source: str = "<string>") -> cv2.aruco.Dictionary:
    """A custom dictionary from OpenCV's YAML format (``nmarkers``, ``markersize``, ``marker_i`` bit strings).

    This is the format of ``Dictionary::writeDictionary`` / ``readDictionary`` (e.g. the ArUco
    tutorial's ``tutorial_dict.yml``). It is parsed from memory with ``cv2.FileStorage``; nothing
    in the file is executed.

    Raises:
        InputError: naming ``source`` when the text is not such a dictionary.
    """
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except cv2.error:
        raise InputError(f"{source}: not a readable OpenCV YAML dictionary file") from None
    try:
        n = fs.getNode("nmarkers")
        size = fs.getNode("markersize")
        if n.empty() or size.empty():
            raise InputError(f"{source}: not a marker dictionary (needs nmarkers, markersize and marker_0...)")
        nmarkers, msize = int(n.real()), int(size.real())
        if nmarkers <= 0 or not 2 <= msize <= 16:
            raise InputError(f"{source}: nmarkers must be > 0 and markersize in 2..16, got {nmarkers}, {msize}")
        for i in range(nmarkers):
            bits = fs.getNode(f"marker_{i}")
            if bits.empty() or len(bits.string()) != msize * msize or set(bits.string()) - {"0", "1"}:
                raise InputError(f"{source}: marker_{i} must be a string of {msize * msize} bits (0/1)")
        d = cv2.aruco.Dictionary()
        if not d.readDictionary(fs.root()):
            raise InputError(f"{source}: OpenCV could not read the dictionary")
    finally:
        fs.release()
    return d


def detector_parameters_from_yaml(text: str, source: str = "<string>") -> cv2.aruco.DetectorParameters:
    """``DetectorParameters`` from OpenCV YAML (the ArUco tutorial's ``detector_params.yml``)."""
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except cv2.error:
        raise InputError(f"{source}: not a readable OpenCV YAML file") from None
    try:
        p = cv2.aruco.DetectorParameters()
        if not p.readDetectorParameters(fs.root()):
            raise InputError(f"{source}: no detector parameters found")
    finally:
        fs.release()
    return p


def to_gray(image: NDArray[Any]) -> NDArray[np.uint8]:
    """A uint8 grayscale view of a gray, BGR or BGRA image (float images in [0, 1] or [0, 255])."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        if img.dtype.kind == "f" and img.size and float(np.nanmax(img)) <= 1.0:
            img = img * 255.0
        img = np.clip(img, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    raise InputError(f"image must be HxW, HxWx1, HxWx3 or HxWx4, got shape {img.shape}")


@dataclass(frozen=True, eq=False)
class MarkerDetections:
    """Markers found in one image.

    Attributes:
        ids: ``(N,)`` int marker ids.
        corners: ``(N, 4, 2)`` float64 pixel corners, order TL, TR, BR, BL.
        n_rejected: candidate quads that did not decode.
    """

    ids: NDArray[np.int64]
    corners: Array
    n_rejected: int = 0

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @classmethod
    def empty(cls) -> MarkerDetections:
        return cls(np.zeros(0, dtype=np.int64), np.zeros((0, 4, 2)), 0)

    @classmethod
    def from_arrays(cls, ids: Any, corners: Any) -> MarkerDetections:
        """From ids ``(N,)`` and corners ``(N, 4, 2)`` (or OpenCV's tuple of ``(1, 4, 2)`` arrays)."""
        ids_a = np.asarray(ids, dtype=np.int64).reshape(-1)
        c = np.asarray(corners, dtype=float).reshape(-1, 4, 2) if len(ids_a) else np.zeros((0, 4, 2))
        if c.shape[0] != ids_a.shape[0]:
            raise InputError(f"{ids_a.shape[0]} ids but {c.shape[0]} corner sets")
        return cls(ids_a, c)

    def to_dict(self) -> list[dict[str, Any]]:
        """JSON-friendly list ``[{"id": 7, "corners": [[u, v] x4]}, ...]``."""
        return [{"id": int(i), "corners": np.round(c, 3).tolist()} for i, c in zip(self.ids, self.corners)]


class MarkerDetector:
    """ArUco / AprilTag detection with corner refinement.

    Args:
        dictionary: a predefined name (see :func:`get_dictionary`) or a ``cv2.aruco.Dictionary``.
        refinement: ``"subpix"`` (default), ``"none"``, ``"contour"`` or ``"apriltag"``.
        parameters: a ``cv2.aruco.DetectorParameters``, or ``None`` for OpenCV's defaults.
        **overrides: attributes of ``DetectorParameters`` to set (e.g. ``adaptiveThreshWinSizeMax=15``).
    """

    def __init__(self, dictionary: str | cv2.aruco.Dictionary = "DICT_4X4_50", refinement: str = "subpix",
                 parameters: cv2.aruco.DetectorParameters | None = None, **overrides: Any) -> None:
        self.dictionary = get_dictionary(dictionary) if isinstance(dictionary, str) else dictionary
        p = parameters if parameters is not None else cv2.aruco.DetectorParameters()
        if refinement not in REFINEMENT_METHODS:
            raise InputError(f"unknown corner refinement {refinement!r}; use one of {', '.join(REFINEMENT_METHODS)}")
        if parameters is None or refinement != "none":
            p.cornerRefinementMethod = REFINEMENT_METHODS[refinement]
        for key, value in overrides.items():
            if not hasattr(p, key):
                raise InputError(f"DetectorParameters has no field {key!r}")
            setattr(p, key, value)
        self.parameters = p
        self._detector = cv2.aruco.ArucoDetector(self.dictionary, p)

    def detect(self, image: NDArray[Any]) -> MarkerDetections:
        """Detect markers in a gray or BGR image; returns ids and TL, TR, BR, BL pixel corners."""
        gray = to_gray(image)
        corners, ids, rejected = self._detector.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return MarkerDetections(np.zeros(0, dtype=np.int64), np.zeros((0, 4, 2)), len(rejected))
        return MarkerDetections(ids.reshape(-1).astype(np.int64),
                                np.asarray(corners, dtype=float).reshape(-1, 4, 2), len(rejected))
