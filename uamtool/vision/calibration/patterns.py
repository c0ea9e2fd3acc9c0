"""Calibration targets: chessboard and ChArUco patterns, parsed from ``kind:COLSxROWS:...`` specs.

Sizes follow OpenCV: ``chessboard:9x6:0.025`` is ``patternSize=(9, 6)`` inner corners with 25 mm
squares; ``charuco:5x7:0.04:0.02:DICT_6X6_250`` is ``CharucoBoard((5, 7), 0.04, 0.02, dict)``
(squares, square side, marker side, dictionary).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from uamtool.errors import InputError
from uamtool.geometry import Array
from uamtool.vision.markers import get_dictionary, to_gray

__all__ = ["CalibrationPattern", "PatternView"]

_SPEC = re.compile(r"^(chessboard|charuco):(\d+)x(\d+):([0-9.eE+-]+)(?::([0-9.eE+-]+):([A-Za-z0-9_]+))?$")
_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)


@dataclass(frozen=True, eq=False)
class PatternView:
    """A pattern found in one image: ``image_points (N, 2)`` px matched to ``object_points (N, 3)`` m."""

    image_points: Array
    object_points: Array
    ids: NDArray[np.int64] | None = None


@dataclass(frozen=True)
class CalibrationPattern:
    """A chessboard (``cols x rows`` inner corners) or a ChArUco board (``cols x rows`` squares)."""

    kind: str
    cols: int
    rows: int
    square: float
    marker: float = 0.0
    dictionary: str = ""

    @classmethod
    def parse(cls, spec: str) -> CalibrationPattern:
        """Parse ``chessboard:COLSxROWS:SQUARE`` or ``charuco:COLSxROWS:SQUARE:MARKER:DICT``.

        Raises:
            InputError: with the expected syntax when ``spec`` does not match.
        """
        m = _SPEC.match(spec.strip())
        syntax = "use chessboard:COLSxROWS:SQUARE (inner corners, m) or charuco:COLSxROWS:SQUARE:MARKER:DICT"
        if m is None:
            raise InputError(f"bad pattern {spec!r}; {syntax}")
        kind, cols, rows, square = m.group(1), int(m.group(2)), int(m.group(3)), float(m.group(4))
        if square <= 0 or cols < 2 or rows < 2:
            raise InputError(f"bad pattern {spec!r}: need at least 2x2 and a square side > 0")
        if kind == "chessboard":
            if m.group(5) is not None:
                raise InputError(f"bad pattern {spec!r}: a chessboard takes only COLSxROWS:SQUARE; {syntax}")
            return cls(kind, cols, rows, square)
        if m.group(5) is None:
            raise InputError(f"bad pattern {spec!r}: a ChArUco board needs :MARKER:DICT; {syntax}")
        marker = float(m.group(5))
        if not 0 < marker < square:
            raise InputError(f"bad pattern {spec!r}: the marker side must be > 0 and below the square side")
        get_dictionary(m.group(6))
        return cls(kind, cols, rows, square, marker, m.group(6))

    @property
    def spec(self) -> str:
        base = f"{self.kind}:{self.cols}x{self.rows}:{self.square:g}"
        return base if self.kind == "chessboard" else f"{base}:{self.marker:g}:{self.dictionary}"

    @property
    def min_points(self) -> int:
        """Fewest points a view needs to be used (a whole chessboard; 6 ChArUco corners)."""
        return self.cols * self.rows if self.kind == "chessboard" else 6

    def board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` (ChArUco only)."""
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square, self.marker, get_dictionary(self.dictionary))

    def object_points(self) -> Array:
        """All pattern points in the board frame (chessboard: row by row, x along the columns)."""
        if self.kind == "charuco":
            return np.asarray(self.board().getChessboardCorners(), dtype=float).reshape(-1, 3)
        j, i = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        return np.column_stack([j.ravel() * self.square, i.ravel() * self.square, np.zeros(j.size)])

    def detect(self, image: NDArray[Any]) -> PatternView | None:
        """Find the pattern with sub-pixel corners; ``None`` when it is not (fully) visible."""
        gray = to_gray(image)
        if self.kind == "chessboard":
            found, corners = cv2.findChessboardCorners(gray, (self.cols, self.rows), None)
            if not found:
                return None
            c = corners.reshape(-1, 2)
            grid = c.reshape(self.rows, self.cols, 2)
            spacing = min(np.linalg.norm(np.diff(grid, axis=0), axis=2).min(),
                          np.linalg.norm(np.diff(grid, axis=1), axis=2).min())
            half = int(max(2, min(11, 0.4 * spacing)))
            corners = cv2.cornerSubPix(gray, corners, (half, half), (-1, -1), _SUBPIX).reshape(-1, 2)
            corners = self._canonical_order(gray, corners.astype(float))
            return PatternView(corners, self.object_points())
        detector = cv2.aruco.CharucoDetector(self.board())
        ch_corners, ch_ids, _, _ = detector.detectBoard(gray)
        if ch_ids is None or len(ch_ids) < self.min_points:
            return None
        ids = ch_ids.reshape(-1).astype(np.int64)
        return PatternView(ch_corners.reshape(-1, 2).astype(float), self.object_points()[ids], ids)

    def _canonical_order(self, gray: NDArray[np.uint8], corners: Array) -> Array:
        """Fix the chessboard's 180-degree ambiguity: the square diagonally outside corner 0 is black.

        OpenCV may list the corners from either end; for a static target (hand-eye) the board
        frame must not flip between views. Boards with ``cols + rows`` even are symmetric and
        stay as detected.
        """
        j, i = np.meshgrid(np.arange(self.cols, dtype=float), np.arange(self.rows, dtype=float))
        H, _ = cv2.findHomography(np.column_stack([j.ravel(), i.ravel()]), corners)
        if H is None:
            return corners
        probe = cv2.perspectiveTransform(np.array([[[-0.5, -0.5], [0.5, -0.5]]]), H).reshape(2, 2)
        h, w = gray.shape
        vals = []
        for u, v in probe:
            x, y = int(round(min(max(u, 0), w - 1))), int(round(min(max(v, 0), h - 1)))
            vals.append(float(gray[max(0, y - 1):y + 2, max(0, x - 1):x + 2].mean()))
        return corners[::-1].copy() if vals[0] > vals[1] else corners

    def texture(self, px_per_square: int = 40) -> tuple[NDArray[np.uint8], float, float, Array]:
        """An image of the pattern for rendering, its metric width and height, and the board-frame
        pose of the texture centre (``T_board_texture``; the texture's y axis points down the rows)."""
        if self.kind == "chessboard":
            from uamtool.vision.synthetic import chessboard_texture

            tex = chessboard_texture(self.cols, self.rows, px_per_square=px_per_square, margin_squares=1.0)
            w = (self.cols + 3) * self.square
            h = (self.rows + 3) * self.square
            # inner corner (0, 0) is one square in from the outer corner of the squares, plus the margin
            centre = np.array([(self.cols - 1) / 2 * self.square, (self.rows - 1) / 2 * self.square, 0.0])
        else:
            W, H = self.cols * px_per_square, self.rows * px_per_square
            tex = self.board().generateImage((W, H), marginSize=0, borderBits=1)
            m = px_per_square
            tex = cv2.copyMakeBorder(tex, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
            w, h = (self.cols + 2) * self.square, (self.rows + 2) * self.square
            centre = np.array([self.cols / 2 * self.square, self.rows / 2 * self.square, 0.0])
        # board frame: x right along the columns, y down the rows, z into the board (OpenCV);
        # the texture plane frame has y up and z out of the face, i.e. a rotation of pi about x.
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = centre
        return tex, w, h, T
