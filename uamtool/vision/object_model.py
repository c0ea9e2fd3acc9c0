"""An object as a set of square markers with known poses in the object frame (Section III).

Each marker j of side ``a`` contributes eight **contour points** (docs/math.md S.5): its four corners
``(∓a/2, ±a/2, 0)`` in OpenCV order TL, TR, BR, BL, and the four edge mid-points (top, right,
bottom, left). They are mapped to the object frame with eq. (4), ``p_l^t = R_j^t p_l^j + o_j^t``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uamtool.errors import InputError
from uamtool.geometry import Array

__all__ = ["MarkerModel", "ObjectModel", "PackedMarkers", "marker_contour_points", "marker_corner_points"]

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
class PackedMarkers:
    """An object's per-marker constants as arrays, row ``k`` for marker ``ids[k]`` (ids ascending).

    Built once per :class:`ObjectModel` (:attr:`ObjectModel.packed`) for the per-frame code.

    Attributes:
        ids: marker ids, ascending; ``row``: id -> row.
        size: marker sides (m).
        corners_marker: per row, the ``(4, 3)`` corners in the marker's own frame (IPPE's object points).
        T_marker_obj: ``(M, 4, 4)`` inverses of ``T_obj_marker``.
        contour_h: ``(M, 4, 8)`` homogeneous contour points in the object frame (eq. 4), as columns.
        corners_h: ``(4, 4 M)`` homogeneous corners in the object frame, marker after marker.
        centre_normal_h: ``(4, 2 M)`` homogeneous marker centres, then face normals (w = 0), in the object frame.
        project_h: ``(4, 6 M)``, ``corners_h`` then ``centre_normal_h`` (what the corner projection transforms).
        ids_array: ``ids`` as an int64 array.
    """

    ids: list[int]
    row: dict[int, int]
    size: list[float]
    corners_marker: list[Array]
    T_marker_obj: Array
    contour_h: Array
    corners_h: Array
    centre_normal_h: Array
    project_h: Array
    ids_array: NDArray[np.int64]

    def object_points(self, rows: tuple[int, ...], npm: int) -> tuple[Array, Array, NDArray[np.int64]]:
        """Homogeneous contour points of the markers in ``rows``, ``npm`` per marker (cached: do not modify).

        Returns:
            ``(obj_h, in_marker, point_ids)``: ``(4, N)`` points in the object frame, marker after
            marker, ``(len(rows), 4, N)`` the same points in the frame of each of those markers, and
            ``(N,)`` the marker id of each point.
        """
        key = (rows, npm)
        pts = self._points.get(key)
        if pts is None:
            if len(self._points) > 256:
                self._points.clear()
            obj_h = np.ascontiguousarray(np.concatenate([self.contour_h[r, :, :npm] for r in rows], axis=1))
            in_marker = self.T_marker_obj[list(rows)] @ obj_h
            point_ids = np.repeat(np.array([self.ids[r] for r in rows], dtype=np.int64), npm)
            for a in (obj_h, in_marker, point_ids):
                a.flags.writeable = False
            pts = self._points[key] = (obj_h, in_marker, point_ids)
        return pts

    @cached_property
    def _points(self) -> dict[tuple[tuple[int, ...], int], tuple[Array, Array, NDArray[np.int64]]]:
        return {}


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

    @cached_property
    def packed(self) -> PackedMarkers:
        """The markers' constants as arrays (:class:`PackedMarkers`), computed on first use."""
        ids = self.ids
        ms = [self.markers[i] for i in ids]
        T_mo = np.empty((len(ms), 4, 4))
        for k, m in enumerate(ms):
            R, o = m.T_obj_marker[:3, :3], m.T_obj_marker[:3, 3]
            T_mo[k] = np.eye(4)
            T_mo[k, :3, :3] = R.T
            T_mo[k, :3, 3] = -R.T @ o
        contour_h = np.ones((len(ms), 4, 8))
        for k, m in enumerate(ms):
            contour_h[k, :3] = m.contour_obj.T
        corners_h = np.ascontiguousarray(np.concatenate(list(contour_h[:, :, :4]), axis=1))
        centre_normal_h = np.column_stack([m.T_obj_marker[:, 3] for m in ms] + [m.T_obj_marker[:, 2] for m in ms])
        return PackedMarkers(
            ids=ids, row={i: k for k, i in enumerate(ids)}, size=[m.size for m in ms],
            corners_marker=[np.ascontiguousarray(marker_corner_points(m.size)) for m in ms], T_marker_obj=T_mo,
            contour_h=contour_h, corners_h=corners_h, centre_normal_h=centre_normal_h,
            project_h=np.ascontiguousarray(np.concatenate([corners_h, centre_normal_h], axis=1)),
            ids_array=np.array(ids, dtype=np.int64))

    def centroid(self) -> Array:
        """3-D centroid of the marker centres in the object frame (the FoV task's point, docs/math.md S.2.3)."""
        return np.mean([m.T_obj_marker[:3, 3] for m in self.markers.values()], axis=0)
