"""An object as a set of square markers with known poses in the object frame (Section III).

Each marker j of side ``a`` contributes eight **contour points** (MATH.md S.5): its four corners
``(∓a/2, ±a/2, 0)`` in OpenCV order TL, TR, BR, BL, and the four edge mid-points (top, right,
bottom, left). They are mapped to the object frame with eq. (4), ``p_l^t = R_j^t p_l^j + o_j^t``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from uamtool.errors import InputError
from uamtool.geometry import Array

__all__ = ["MarkerModel", "ObjectModel", "marker_contour_points", "marker_corner_points"]

#: Corner and edge-midpoint layout of a marker of side 2 (TL, TR, BR, BL, top, right, bottom, left).
_UNIT_CONTOUR = np.array([
    [-1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, -1.0, 0.0],
    [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0],
])


def marker_corner_points(size: float) -> Array:
    """``(4, 3)`` corners TL, TR, BR, BL of a marker of side ``size`` in its own frame (z = 0)."""
    return _UNIT_CONTOUR[:4] * (0.5 * size)


def marker_contour_points(size: float) -> Array:
    """``(8, 3)`` contour points (4 corners, then the top, right, bottom, left edge mid-points)."""
    return _UNIT_CONTOUR * (0.5 * size)


@dataclass(frozen=True, eq=False)
class MarkerModel:
    """One marker of an object: id, side (m), pose ``T_obj_marker`` and its contour points in the object frame."""

    id: int
    size: float
    T_obj_marker: Array
    contour_obj: Array  # (8, 3), eq. (4)

    @property
    def normal_obj(self) -> Array:
        """Unit normal of the marker face (its z axis) in the object frame."""
        return self.T_obj_marker[:3, 2].copy()


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """A rigid object carrying markers from one dictionary.

    Attributes:
        name: object name (``target``, ``plug_base``...).
        dictionary: dictionary name the markers belong to (e.g. ``DICT_4X4_50``).
        markers: marker id -> :class:`MarkerModel`.
    """

    name: str
    dictionary: str
    markers: dict[int, MarkerModel]

    @classmethod
    def from_markers(cls, markers: list[tuple[int, float, Array]], *, name: str = "object",
                     dictionary: str = "DICT_4X4_50") -> ObjectModel:
        """From ``(id, size, T_obj_marker)`` triples."""
        out: dict[int, MarkerModel] = {}
        for marker_id, size, T in markers:
            T = np.asarray(T, dtype=float)
            if T.shape != (4, 4):
                raise InputError(f"marker {marker_id}: T_obj_marker must be 4x4, got {T.shape}")
            if size <= 0:
                raise InputError(f"marker {marker_id}: size must be > 0, got {size}")
            if int(marker_id) in out:
                raise InputError(f"marker id {marker_id} appears twice in object {name!r}")
            pts = marker_contour_points(size) @ T[:3, :3].T + T[:3, 3]
            out[int(marker_id)] = MarkerModel(int(marker_id), float(size), T, pts)
        if not out:
            raise InputError(f"object {name!r} has no markers")
        return cls(name, dictionary, out)

    @classmethod
    def from_description(cls, obj: Any) -> ObjectModel:
        """From a :class:`uamtool.model.description.ObjectDescription`."""
        return cls.from_markers([(m.id, m.size, m.T_obj_marker) for m in obj.markers], name=obj.name,
                                dictionary=obj.dictionary)

    @classmethod
    def single_marker(cls, marker_id: int, size: float, dictionary: str = "DICT_4X4_50") -> ObjectModel:
        """An object whose frame is the marker's own frame."""
        return cls.from_markers([(marker_id, size, np.eye(4))], name=f"marker{marker_id}", dictionary=dictionary)

    @property
    def ids(self) -> list[int]:
        return sorted(self.markers)

    def contour_points(self, marker_id: int) -> Array:
        """``(8, 3)`` contour points of a marker in the object frame (eq. 4)."""
        return self.markers[marker_id].contour_obj

    def centroid(self) -> Array:
        """3-D centroid of the marker centres in the object frame (the FoV task's point, MATH.md S.2.3)."""
        return np.mean([m.T_obj_marker[:3, 3] for m in self.markers.values()], axis=0)
