"""Stamped pose trajectories, association by stamp and interpolation.

A :class:`Trajectory` holds ``n`` stamped poses ``T_ref_x`` as stamps (s), positions (m) and
scalar-first unit quaternions ``(w, x, y, z)``. Association follows evo's
``sync.associate_trajectories`` exactly (nearest stamp within ``max_diff``, the shorter trajectory
drives the matching, ``offset`` is added to the second trajectory's stamps), so that the APE/RPE
computed on the associated pair equal evo's numbers on the same files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uamtool.errors import InputError

Array = NDArray[np.float64]

__all__ = [
    "NoMatchingStampsError",
    "Trajectory",
    "TrajectoryError",
    "associate",
    "matching_indices",
    "matrices_to_quats",
    "quats_to_matrices",
]


class TrajectoryError(InputError):
    """A trajectory is malformed, or two trajectories cannot be compared."""


class NoMatchingStampsError(TrajectoryError):
    """Association found no pair of stamps within ``max_diff``."""


def quats_to_matrices(q_wxyz: ArrayLike) -> Array:
    """Rotation matrices (n, 3, 3) of scalar-first quaternions (n, 4), normalised first.

    Same arithmetic as ``transformations.quaternion_matrix`` (used by evo): ``q *= sqrt(2/|q|^2)``
    and ``R = I - ...`` from the outer product; a zero quaternion gives the identity.
    """
    q = np.array(q_wxyz, dtype=float, ndmin=2, copy=True)
    n = np.einsum("ij,ij->i", q, q)
    ok = n > np.finfo(float).eps * 4.0
    q[ok] *= np.sqrt(2.0 / n[ok])[:, None]
    w, x, y, z = q.T
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1.0 - y * y - z * z
    R[:, 0, 1] = x * y - z * w
    R[:, 0, 2] = x * z + y * w
    R[:, 1, 0] = x * y + z * w
    R[:, 1, 1] = 1.0 - x * x - z * z
    R[:, 1, 2] = y * z - x * w
    R[:, 2, 0] = x * z - y * w
    R[:, 2, 1] = y * z + x * w
    R[:, 2, 2] = 1.0 - x * x - y * y
    R[~ok] = np.eye(3)
    return R


def matrices_to_quats(R: ArrayLike) -> Array:
    """Unit scalar-first quaternions (n, 4) of rotation matrices (n, 3, 3), ``w >= 0``."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(np.asarray(R, dtype=float).reshape(-1, 3, 3)).as_quat()
    q = np.concatenate([xyzw[:, 3:4], xyzw[:, :3]], axis=1)
    q[q[:, 0] < 0] *= -1.0
    return q


@dataclass(frozen=True, eq=False)
class Trajectory:
    """``n`` stamped poses.

    Attributes:
        stamps: (n,) times in s, non-decreasing.
        positions: (n, 3) positions in m.
        quats_wxyz: (n, 4) orientations, scalar first (normalised on construction).
        name: label for messages and plots (usually the file name).
        has_stamps: False for formats without time (KITTI): then ``stamps`` are the indices.
    """

    stamps: Array
    positions: Array
    quats_wxyz: Array
    name: str = "trajectory"
    has_stamps: bool = True

    def __post_init__(self) -> None:
        stamps = np.asarray(self.stamps, dtype=float).reshape(-1)
        pos = np.asarray(self.positions, dtype=float).reshape(-1, 3)
        q = np.asarray(self.quats_wxyz, dtype=float).reshape(-1, 4)
        if not (len(stamps) == len(pos) == len(q)):
            raise TrajectoryError(f"{self.name}: {len(stamps)} stamps, {len(pos)} positions and {len(q)} "
                                  "orientations; they must have the same length")
        if not (np.all(np.isfinite(stamps)) and np.all(np.isfinite(pos)) and np.all(np.isfinite(q))):
            raise TrajectoryError(f"{self.name}: contains NaN or infinite values")
        norms = np.linalg.norm(q, axis=1)
        if len(q) and np.any(norms < 1e-12):
            i = int(np.argmax(norms < 1e-12))
            raise TrajectoryError(f"{self.name}: pose {i} (t={stamps[i]:.6f}) has a zero quaternion")
        object.__setattr__(self, "stamps", stamps)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "quats_wxyz", q / norms[:, None] if len(q) else q)

    @classmethod
    def from_matrices(cls, stamps: ArrayLike, T: ArrayLike, name: str = "trajectory",
                      has_stamps: bool = True) -> Trajectory:
        """From (n, 4, 4) homogeneous transforms."""
        T = np.asarray(T, dtype=float).reshape(-1, 4, 4)
        traj = cls(stamps, T[:, :3, 3], matrices_to_quats(T[:, :3, :3]), name=name, has_stamps=has_stamps)
        object.__setattr__(traj, "_matrices", T.copy())
        return traj

    def __len__(self) -> int:
        return len(self.stamps)

    @property
    def rotations(self) -> Array:
        """(n, 3, 3) rotation matrices."""
        cached = getattr(self, "_matrices", None)
        if cached is not None:
            return cached[:, :3, :3].copy()
        return quats_to_matrices(self.quats_wxyz)

    @property
    def matrices(self) -> Array:
        """(n, 4, 4) homogeneous transforms."""
        cached = getattr(self, "_matrices", None)
        if cached is not None:
            return cached.copy()
        T = np.zeros((len(self), 4, 4))
        T[:, :3, :3] = quats_to_matrices(self.quats_wxyz)
        T[:, :3, 3] = self.positions
        T[:, 3, 3] = 1.0
        return T

    @property
    def duration(self) -> float:
        return float(self.stamps[-1] - self.stamps[0]) if len(self) else 0.0

    @property
    def path_length(self) -> float:
        """Arc length of the positions in m."""
        return float(np.sum(np.linalg.norm(np.diff(self.positions, axis=0), axis=1)))

    def time_range(self) -> str:
        if not len(self):
            return "[empty]"
        return f"[{self.stamps[0]:.6f}, {self.stamps[-1]:.6f}] s"

    def subset(self, ids: ArrayLike) -> Trajectory:
        """The poses at ``ids`` (repeats allowed, as in evo's ``reduce_to_ids``)."""
        ids = np.asarray(ids, dtype=int)
        out = Trajectory(self.stamps[ids], self.positions[ids], self.quats_wxyz[ids], name=self.name,
                         has_stamps=self.has_stamps)
        cached = getattr(self, "_matrices", None)
        if cached is not None:
            object.__setattr__(out, "_matrices", cached[ids].copy())
        return out

    def shifted(self, offset: float) -> Trajectory:
        """The same poses with ``offset`` s added to every stamp."""
        out = self.subset(np.arange(len(self)))
        object.__setattr__(out, "stamps", self.stamps + float(offset))
        return out

    def interpolate(self, stamps: ArrayLike) -> Trajectory:
        """Poses at ``stamps`` (inside the trajectory's time range): linear positions, slerp rotations."""
        from scipy.spatial.transform import Rotation, Slerp

        stamps = np.asarray(stamps, dtype=float).reshape(-1)
        if len(self) < 2:
            raise TrajectoryError(f"{self.name}: need at least 2 poses to interpolate")
        if np.any(np.diff(self.stamps) <= 0):
            raise TrajectoryError(f"{self.name}: stamps must be strictly increasing to interpolate")
        if stamps.size and (stamps.min() < self.stamps[0] or stamps.max() > self.stamps[-1]):
            raise TrajectoryError(f"{self.name}: interpolation stamps [{stamps.min():.6f}, {stamps.max():.6f}] s "
                                  f"leave the trajectory's range {self.time_range()}")
        pos = np.column_stack([np.interp(stamps, self.stamps, self.positions[:, k]) for k in range(3)])
        rot = Slerp(self.stamps, Rotation.from_matrix(self.rotations))(stamps)
        return Trajectory.from_matrices(stamps, _compose(rot.as_matrix(), pos), name=self.name)


def _compose(R: Array, p: Array) -> Array:
    T = np.zeros((len(R), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return T


def matching_indices(stamps_1: ArrayLike, stamps_2: ArrayLike, max_diff: float = 0.01,
                     offset_2: float = 0.0) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """For each stamp of ``stamps_1``, the index of the nearest of ``stamps_2 + offset_2`` if within ``max_diff``.

    Ties go to the lower index (``np.argmin``), as in evo's ``matching_time_indices``.

    Returns:
        (indices into stamps_1, indices into stamps_2) of the matches, same length.
    """
    s1 = np.asarray(stamps_1, dtype=float)
    s2 = np.asarray(stamps_2, dtype=float) + offset_2
    if s2.size == 0 or s1.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if np.all(np.diff(s2) >= 0):
        right = np.clip(np.searchsorted(s2, s1, side="left"), 0, len(s2) - 1)
        left = np.clip(right - 1, 0, len(s2) - 1)
        d_left = np.abs(s2[left] - s1)
        d_right = np.abs(s2[right] - s1)
        best = np.where(d_left <= d_right, left, right)
        diff = np.minimum(d_left, d_right)
    else:  # unsorted: brute force, in blocks to bound memory
        best = np.empty(len(s1), dtype=np.int64)
        diff = np.empty(len(s1))
        for start in range(0, len(s1), 512):
            block = np.abs(s2[None, :] - s1[start:start + 512, None])
            best[start:start + 512] = np.argmin(block, axis=1)
            diff[start:start + 512] = block[np.arange(len(block)), best[start:start + 512]]
    ok = diff <= max_diff
    return np.flatnonzero(ok).astype(np.int64), best[ok].astype(np.int64)


def associate(traj_1: Trajectory, traj_2: Trajectory, max_diff: float = 0.01, offset_2: float = 0.0,
              method: str = "nearest") -> tuple[Trajectory, Trajectory]:
    """Pair the poses of two trajectories by stamp (evo ``associate_trajectories``).

    The trajectory with fewer poses drives the matching, so none of its matched poses is lost;
    ``offset_2`` (s) is added to the stamps of ``traj_2`` for the matching only.

    Args:
        traj_1: usually the ground truth (reference).
        traj_2: usually the estimate.
        max_diff: largest accepted |Δt| in s.
        offset_2: time offset of ``traj_2`` in s.
        method: ``"nearest"`` (evo's default) or ``"interpolate"`` (the denser trajectory is resampled
            at the matched stamps of the sparser one).

    Returns:
        The two synchronised trajectories, of equal length.

    Raises:
        NoMatchingStampsError: no pair within ``max_diff``; the message gives both time ranges.
    """
    if method not in ("nearest", "interpolate"):
        raise TrajectoryError(f"unknown association method {method!r} (use 'nearest' or 'interpolate')")
    if not (traj_1.has_stamps and traj_2.has_stamps):
        if len(traj_1) != len(traj_2):
            raise TrajectoryError(f"{traj_1.name} has {len(traj_1)} poses and {traj_2.name} {len(traj_2)}; "
                                  "trajectories without stamps (KITTI) must have the same number of poses")
        return traj_1, traj_2
    second_longer = len(traj_2) > len(traj_1)
    short, long_ = (traj_1, traj_2) if second_longer else (traj_2, traj_1)
    off = offset_2 if second_longer else -offset_2
    i_short, i_long = matching_indices(short.stamps, long_.stamps, max_diff, off)
    if i_short.size == 0:
        raise NoMatchingStampsError(
            f"found no matching timestamps between {traj_1.name} {traj_1.time_range()} and {traj_2.name} "
            f"{traj_2.time_range()} with max. time diff {max_diff} s and time offset {offset_2} s; "
            "hint: shift the estimate with --t-offset, widen --t-max-diff, or check the time source "
            "(header stamp vs log time, --time-source)")
    short = short.subset(i_short)
    if method == "interpolate":
        # the offset only pairs the poses: each keeps its own clock, so the denser one is resampled at the
        # matched times in its own frame; a match just past its ends (within max_diff) holds the end pose
        target = short.stamps - off
        resampled = long_.interpolate(np.clip(target, long_.stamps[0], long_.stamps[-1]))
        long_ = Trajectory.from_matrices(target, resampled.matrices, name=long_.name)
    else:
        long_ = long_.subset(i_long)
    return (short, long_) if second_longer else (long_, short)
