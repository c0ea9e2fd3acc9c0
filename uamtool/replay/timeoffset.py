"""The camera-to-mocap/IMU time offset of a log, from the log alone: ``uamtool calib timeoffset LOG``.

Sign convention (the one of ``uamtool replay --t-offset`` and the topic map's ``[time] t_offset``,
which are *added* to camera times)::

    t_reference = t_camera_stamp + t_offset

A camera whose stamps lag the true capture time by ``d`` (stamp = capture + d) has
``t_offset = -d``; the printed value can be passed as is to ``uamtool replay --t-offset``.
The offset is measured in one time base for every stream: the header stamps by default (where
the clocks of a camera and a motion capture system disagree), or the log (receive) times with
``time_source="log"``. :meth:`TimeOffsetResult.command` is the replay command in that time base.

Method (docs/conventions.md, "Camera time offset"):

1. In every camera frame the object pose ``T_cam_obj`` is estimated from the markers (the
   pipeline's per-frame estimator, :func:`uamtool.pipeline.build_estimator` and
   :func:`uamtool.pipeline.measure`). The object is static, so two successive frames k, k+1
   give the camera's mean angular rate over the interval in the camera frame,
   ``omega_cam = log(R_cam_obj[k] R_cam_obj[k+1]^T) / (t[k+1] - t[k])``, and in the body frame
   ``R_body_cam omega_cam`` (the camera is rigid on the base).
2. The reference is the gyro (``[imu]``, rotated by the map's ``R_body_imu``) or, without one,
   the mocap attitude (``[base_pose]``: ``log(R_world_body[i]^T R_world_body[i+1])``). Its
   angular rate is integrated once; the mean over any interval is then the difference of the
   integral at its ends divided by its length, exactly what the camera rate measures.
3. For each candidate offset on a grid (``±max_offset`` at ``step``) the camera intervals
   ``[t_k + offset, t_k+1 + offset]`` are averaged in the reference. Both rate series lose
   their per-axis mean (a gyro bias does not matter), and their correlation (the normalised
   inner product of the stacked 3-vectors) is computed. Without known extrinsics, the rotation
   ``R_body_cam`` that fits best is solved for at each offset (Kabsch), so the correlation is
   then that of the rates up to a rotation.
4. The grid's peak is refined with a bounded scalar search between its neighbours. Pairs whose
   residual is over :data:`OUTLIER_FACTOR` times the median one (a wrong pose spoils the two
   pairs around it) are left out and the fit repeated. The uncertainty is the least-squares one
   of the offset: residual rate variance over the rates' sensitivity to the offset
   (``sum |d a / d offset|^2``), conservative for the difference noise of poses.

A frame whose pose the estimator could not disambiguate alone (one small marker: ``ambiguous``;
two markers that disagree) is used when its attitude is within :data:`TRACK_GATE_DEG` of the pose
accepted just before, as the pipeline's tracking does.

What it needs: angular motion while the camera sees the object, with changing rate (an
angular acceleration; a constant rate has no timing information): a few tenths of rad/s over
a few seconds is plenty. A log that does not have it (hover, a static camera), a flat or
ambiguous correlation peak, or a peak at the edge of the search window is refused with a
:class:`~uamtool.errors.CheckFailed` (exit 3) that says what was missing.

Example::

    from uamtool.replay.timeoffset import time_offset_from_log

    res = time_offset_from_log("runs/x/recording.mcap")
    print(res.t_offset, res.uncertainty)      # s
"""

from __future__ import annotations

import dataclasses
import shlex
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

from uamtool.errors import CheckFailed, InputError, LogError
from uamtool.geometry import Array, rotation_angle
from uamtool.io.logs import TopicMap, load_topic_map, open_log
from uamtool.io.logs import messages as M
from uamtool.io.logs.reader import message_time, open_reader, read_messages
from uamtool.model import UamModel
from uamtool.pipeline import build_estimator, measure
from uamtool.replay.run import find_topic_map, observed_object
from uamtool.vision import ObjectModel, PinholeCamera

__all__ = ["MIN_FRAME_PAIRS", "MIN_RATE_STD", "RateSignal", "TimeOffsetResult", "camera_rates",
           "estimate_time_offset", "gyro_signal", "pose_signal", "time_offset_from_log"]

Progress = Callable[[int, int | None], None]  # frames done, frames in the log (or None)

#: The reference streams: the gyro, the mocap attitude, or the gyro when the topic map names one.
REFERENCES = ("auto", "imu", "mocap")
#: Least std (rad/s, over the three axes) of the reference angular rate over the frames used.
MIN_RATE_STD = 0.05
#: Least number of successive camera-frame pairs with an object pose.
MIN_FRAME_PAIRS = 20
#: Least peak correlation between the camera and the reference rates.
MIN_CORRELATION = 0.5
#: Least rise of the correlation peak above the lowest correlation of the search window.
MIN_PROMINENCE = 0.05
#: A second correlation peak at this fraction of the main one or more makes the estimate ambiguous.
MAX_SECOND_PEAK = 0.9
#: Largest accepted 1-sigma uncertainty of the offset (s).
MAX_UNCERTAINTY = 0.005
#: A pose the estimator could not disambiguate from one frame (one small marker, two markers that
#: disagree) is used when it is within this rotation (deg) of the pose accepted at most
#: TRACK_MAX_AGE s before, as the pipeline's tracking does.
TRACKED_REASONS = ("ambiguous", "inconsistent_markers")
TRACK_GATE_DEG = 5.0
TRACK_MAX_AGE = 0.1
#: A pair whose rate residual exceeds this many times the median residual is an outlier (a wrong pose).
OUTLIER_FACTOR = 4.0
MAX_OUTLIER_PASSES = 5


@dataclass(frozen=True)
class RateSignal:
    """A reference angular rate in the body frame, as its running integral.

    Attributes:
        t: knot times (s), increasing.
        integral: ``(len(t), 3)`` integral of the body rate from ``t[0]`` (rad); the mean rate over
            ``[a, b]`` is ``(integral(b) - integral(a)) / (b - a)`` with linear interpolation.
        source: ``"imu"`` or ``"mocap"``.
        samples: messages it was built from.
    """

    t: Array
    integral: Array
    source: str
    samples: int

    def mean_rate(self, a: ArrayLike, b: ArrayLike) -> Array:
        """Mean body rate (rad/s) over each interval ``[a[i], b[i]]`` (any shape; the result adds a last axis 3)."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        ia = np.stack([np.interp(a, self.t, self.integral[:, j]) for j in range(3)], axis=-1)
        ib = np.stack([np.interp(b, self.t, self.integral[:, j]) for j in range(3)], axis=-1)
        return (ib - ia) / (b - a)[..., None]


def gyro_signal(t: ArrayLike, omega_body: ArrayLike, source: str = "imu") -> RateSignal:
    """A :class:`RateSignal` from gyro samples (rad/s in B) at times ``t`` (trapezoidal integral)."""
    t, w = _sorted_unique(np.asarray(t, dtype=float), np.asarray(omega_body, dtype=float).reshape(-1, 3))
    if t.size < 2:
        raise CheckFailed(f"the {source} has {t.size} usable sample(s); the time offset needs its angular rate")
    inc = 0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None]
    return RateSignal(t, np.vstack([np.zeros(3), np.cumsum(inc, axis=0)]), source, int(t.size))


def pose_signal(t: ArrayLike, R_world_body: ArrayLike, source: str = "mocap") -> RateSignal:
    """A :class:`RateSignal` from attitudes ``R_world_body`` (n, 3, 3) at times ``t``.

    Between two samples the body rate is taken constant: the integral grows by
    ``log(R[i]^T R[i+1])`` (its rotation vector, in B).
    """
    t = np.asarray(t, dtype=float)
    R = np.asarray(R_world_body, dtype=float).reshape(-1, 3, 3)
    order = np.argsort(t, kind="stable")
    t, R = t[order], R[order]
    keep = np.concatenate([[True], np.diff(t) > 0])
    t, R = t[keep], R[keep]
    if t.size < 2:
        raise CheckFailed(f"the {source} has {t.size} usable pose(s); the time offset needs its angular rate")
    inc = Rotation.from_matrix(np.einsum("nji,njk->nik", R[:-1], R[1:])).as_rotvec()
    return RateSignal(t, np.vstack([np.zeros(3), np.cumsum(inc, axis=0)]), source, int(t.size))


def _sorted_unique(t: Array, x: Array) -> tuple[Array, Array]:
    order = np.argsort(t, kind="stable")
    t, x = t[order], x[order]
    keep = np.concatenate([[True], np.diff(t) > 0]) if t.size else np.zeros(0, dtype=bool)
    return t[keep], x[keep]


def camera_rates(t: ArrayLike, R_cam_obj: ArrayLike, *, max_gap: float | None = None
                 ) -> tuple[Array, Array, Array]:
    """The camera's mean angular rate (rad/s, camera frame) between successive frames of a static object.

    Args:
        t: frame times (s), increasing.
        R_cam_obj: ``(n, 3, 3)`` object attitude in the camera frame per frame.
        max_gap: pairs further apart than this are not used (default: 1.5 median frame intervals,
            so that a frame without a pose breaks the chain instead of spanning two intervals).

    Returns:
        ``(t0, t1, omega_cam)``: the interval ends and ``log(R_cam_obj[k] R_cam_obj[k+1]^T) / (t1 - t0)``.
    """
    t = np.asarray(t, dtype=float)
    R = np.asarray(R_cam_obj, dtype=float).reshape(-1, 3, 3)
    if t.size < 2:
        return np.zeros(0), np.zeros(0), np.zeros((0, 3))
    dt = np.diff(t)
    gap = 1.5 * float(np.median(dt)) if max_gap is None else float(max_gap)
    ok = (dt > 0) & (dt <= gap)
    rel = np.einsum("nij,nkj->nik", R[:-1][ok], R[1:][ok])  # R[k] R[k+1]^T
    omega = Rotation.from_matrix(rel).as_rotvec() / dt[ok][:, None] if ok.any() else np.zeros((0, 3))
    return t[:-1][ok], t[1:][ok], omega


@dataclass
class TimeOffsetResult:
    """An estimated camera time offset (``t_reference = t_camera + t_offset``) and its confidence.

    Attributes:
        t_offset: the offset (s), to pass to ``uamtool replay --t-offset``.
        uncertainty: its 1-sigma uncertainty (s), least squares (see the module docstring).
        correlation: the rates' correlation at the offset (1: identical up to noise).
        second_peak: the highest other local maximum of the correlation over the window (or None).
        peak_width: full width (s) of the correlation peak at half its prominence (halfway down to the
            lowest correlation of the window; the window's width when it does not fall that far).
        frames: camera frames read; ``frames_with_pose``: those with an object pose;
            ``pairs_used``: successive pairs compared; ``pairs_rejected``: those left out as outliers.
        reference: ``"imu"`` or ``"mocap"``; ``reference_samples``: its messages.
        rate_std: std of the reference rate over the pairs used (rad/s, the three axes together).
        R_body_cam_source: where the camera's rotation came from: ``"topic map"``, ``"vehicle"``,
            ``"given"`` or ``"estimated"`` (solved from the rates themselves).
        R_body_cam: the rotation used (or estimated) at the offset.
        max_offset, step: the search window (s).
        time_source: the time base (``header`` or ``log``), None for arrays.
        path: the log, None for arrays; ``topic_map``: the topic map file given, if one was.
        topic_map_time_source, topic_map_t_offset: the map's ``[time] source`` and ``t_offset``
            (the latter is not applied: ``t_offset`` is the whole offset).
    """

    t_offset: float
    uncertainty: float
    correlation: float
    second_peak: float | None
    peak_width: float
    pairs_used: int
    pairs_rejected: int
    reference: str
    reference_samples: int
    rate_std: float
    R_body_cam_source: str
    R_body_cam: Array
    max_offset: float
    step: float
    frames: int = 0
    frames_with_pose: int = 0
    time_source: str | None = None
    path: str | None = None
    topic_map: str | None = None
    topic_map_time_source: str | None = None
    topic_map_t_offset: float = 0.0

    def command(self) -> str:
        """The replay command line that applies the offset (in the time base it was measured in)."""
        parts = ["uamtool", "replay", shlex.quote(self.path or "LOG")]
        if self.topic_map is not None:
            parts += ["--topics", shlex.quote(self.topic_map)]
        if self.time_source is not None and self.time_source != self.topic_map_time_source:
            parts += ["--time-source", self.time_source]
        return " ".join(parts + ["--t-offset", f"{self.t_offset:.4f}"])

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (times in s, rates in rad/s)."""
        return {"t_offset": self.t_offset, "uncertainty": self.uncertainty, "convention":
                "t_reference = t_camera_stamp + t_offset (as replay --t-offset)",
                "correlation": self.correlation, "second_peak": self.second_peak, "peak_width": self.peak_width,
                "frames": self.frames, "frames_with_pose": self.frames_with_pose, "pairs_used": self.pairs_used,
                "pairs_rejected": self.pairs_rejected,
                "reference": self.reference, "reference_samples": self.reference_samples,
                "rate_std": self.rate_std, "R_body_cam_source": self.R_body_cam_source,
                "R_body_cam": np.asarray(self.R_body_cam).tolist(), "max_offset": self.max_offset,
                "step": self.step, "time_source": self.time_source, "path": self.path,
                "topic_map": self.topic_map, "topic_map_time_source": self.topic_map_time_source,
                "topic_map_t_offset": self.topic_map_t_offset, "command": self.command()}


def _kabsch(a: Array, c: Array) -> Array:
    """The rotation R maximising ``sum a_k . (R c_k)`` (a, c: (..., K, 3)); batched over leading axes."""
    H = np.einsum("...ki,...kj->...ij", a, c)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.zeros(H.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    return U @ D @ Vt


class _Fit:
    """Correlation of the camera rates with the reference rates shifted by an offset."""

    def __init__(self, ref: RateSignal, t0: Array, t1: Array, omega_cam: Array, R_body_cam: Array | None) -> None:
        self.ref, self.t0, self.t1, self.R_given = ref, t0, t1, R_body_cam
        self.c = omega_cam - omega_cam.mean(axis=0)
        self.c_norm = float(np.sqrt(np.sum(self.c ** 2)))

    def reference(self, offsets: Array) -> Array:
        """Demeaned reference rates (D, K, 3) over the camera intervals shifted by each offset."""
        a = self.ref.mean_rate(self.t0[None, :] + offsets[:, None], self.t1[None, :] + offsets[:, None])
        return a - a.mean(axis=1, keepdims=True)

    def rotations(self, a: Array) -> Array:
        if self.R_given is not None:
            return np.broadcast_to(self.R_given, a.shape[:-2] + (3, 3))
        return _kabsch(a, np.broadcast_to(self.c, a.shape))

    def correlation(self, offsets: Array) -> tuple[Array, Array]:
        """``(rho (D,), R (D, 3, 3))``: the correlation at each offset and the rotation used."""
        a = self.reference(offsets)
        R = self.rotations(a)
        rc = np.einsum("dij,kj->dki", R, self.c)
        num = np.einsum("dki,dki->d", a, rc)
        den = np.sqrt(np.einsum("dki,dki->d", a, a)) * self.c_norm
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0), R


def _peak(rho: Array) -> tuple[int, int, int]:
    """The grid peak ``i`` and the contiguous run ``[a, b]`` around it above half its prominence
    (halfway between the peak and the lowest correlation of the window)."""
    i = int(np.argmax(rho))
    half = rho >= (rho[i] + rho.min()) / 2
    a, b = i, i
    while a > 0 and half[a - 1]:
        a -= 1
    while b < rho.size - 1 and half[b + 1]:
        b += 1
    return i, a, b


def _refine(fit: _Fit, x0: float, step: float, rho0: float) -> float:
    """The correlation's maximum between the grid neighbours of ``x0`` (``x0`` itself if none is better)."""
    best = minimize_scalar(lambda x: -float(fit.correlation(np.array([x]))[0][0]), bounds=(x0 - step, x0 + step),
                           method="bounded", options={"xatol": 1e-6})
    return float(best.x) if -best.fun >= rho0 else float(x0)


def _residuals(fit: _Fit, t_off: float) -> tuple[Array, Array]:
    """``(residual (K, 3), R)``: the reference minus the rotated camera rates at ``t_off``."""
    a = fit.reference(np.array([t_off]))
    R = fit.rotations(a)[0]
    return a[0] - fit.c @ R.T, R


def estimate_time_offset(t_cam: ArrayLike, R_cam_obj: ArrayLike, ref: RateSignal, *,
                         R_body_cam: ArrayLike | None = None, R_body_cam_source: str | None = None,
                         max_offset: float = 0.2, step: float = 0.001, min_rate_std: float = MIN_RATE_STD,
                         max_uncertainty: float = MAX_UNCERTAINTY, min_pairs: int = MIN_FRAME_PAIRS
                         ) -> TimeOffsetResult:
    """The offset ``t_offset`` with ``t_reference = t_cam + t_offset`` from the poses of a static object.

    After a first fit, pairs whose residual exceeds :data:`OUTLIER_FACTOR` times the median
    residual (a wrong pose spoils the two pairs around it) are left out and the fit is repeated,
    until none is.

    Args:
        t_cam: camera frame times (s) of the frames with a pose.
        R_cam_obj: ``(n, 3, 3)`` object attitude in the camera frame, per frame.
        ref: the reference body rate (:func:`gyro_signal` or :func:`pose_signal`).
        R_body_cam: the camera's rotation in the body frame; None to estimate it from the rates.
        R_body_cam_source: where ``R_body_cam`` came from, for the result (default ``"given"``).
        max_offset, step: the search grid ``[-max_offset, max_offset]`` (s).
        min_rate_std, max_uncertainty, min_pairs: the refusal thresholds (module constants).

    Raises:
        CheckFailed: too few frame pairs, too little angular motion, a weak, flat or ambiguous
            correlation peak, a peak at the edge of the window, or too large an uncertainty (the
            message says which and what to record instead).
    """
    if not (max_offset > 0 and 0 < step < max_offset):
        raise ValueError(f"need max_offset > step > 0, got max_offset={max_offset}, step={step}")
    t0, t1, omega = camera_rates(t_cam, R_cam_obj)
    inside = (t0 - max_offset - step >= ref.t[0]) & (t1 + max_offset + step <= ref.t[-1])
    t0, t1, omega = t0[inside], t1[inside], omega[inside]
    what = "successive camera frames with an object pose inside the reference's time span"
    if t0.size < min_pairs:
        raise CheckFailed(f"only {t0.size} pairs of {what} (at least {min_pairs} needed, ±{max_offset:g} s from "
                          f"its ends); record longer with the markers in view")
    R_given = None if R_body_cam is None else np.asarray(R_body_cam, dtype=float).reshape(3, 3)
    offsets = np.arange(-round(max_offset / step), round(max_offset / step) + 1) * step
    ref0 = ref.mean_rate(t0, t1)
    rate_std = float(np.sqrt(np.mean(np.sum((ref0 - ref0.mean(axis=0)) ** 2, axis=1))))
    if not rate_std >= min_rate_std:
        raise CheckFailed(f"too little angular motion to estimate the camera time offset: the {ref.source} rate "
                          f"varies by {rate_std:.3f} rad/s (std) over the {t0.size} frame pairs, at least "
                          f"{min_rate_std:g} is needed; record a few seconds of rolling, pitching or yawing "
                          "with the markers in view")
    keep = np.ones(t0.size, dtype=bool)
    for npass in range(MAX_OUTLIER_PASSES):
        fit = _Fit(ref, t0[keep], t1[keep], omega[keep], R_given)
        rho, _ = fit.correlation(offsets)
        i, a, b = _peak(rho)
        t_off = _refine(fit, float(offsets[i]), step, float(rho[i]))
        resid, R_fit = _residuals(fit, t_off)
        limit = OUTLIER_FACTOR * float(np.median(np.linalg.norm(resid, axis=1)))
        # every pair's residual with the fit's centring and rotation
        ref_all = ref.mean_rate(t0 + t_off, t1 + t_off)
        ref_all -= ref_all[keep].mean(axis=0)
        cam_all = (omega - omega[keep].mean(axis=0)) @ R_fit.T
        new_keep = np.linalg.norm(ref_all - cam_all, axis=1) <= limit
        if np.array_equal(new_keep, keep) or new_keep.sum() < min_pairs or npass == MAX_OUTLIER_PASSES - 1:
            break
        keep = new_keep
    n = int(keep.sum())
    peak = float(rho[i])
    width = float((b - a + 1) * step)
    # the second peak: the best local maximum outside the main peak (a window end counts when rising to it)
    padded = np.concatenate([[-np.inf], rho, [-np.inf]])
    local = (padded[1:-1] >= padded[:-2]) & (padded[1:-1] >= padded[2:])
    local[a:b + 1] = False
    second = float(rho[local].max()) if local.any() else None
    if not peak >= MIN_CORRELATION:
        raise CheckFailed(f"the camera and {ref.source} angular rates do not agree (best correlation {peak:.2f} < "
                          f"{MIN_CORRELATION}): check the topic map (camera, [imu]/[base_pose]) and that the object "
                          "does not move; with too little motion the marker noise dominates")
    if peak - float(rho.min()) < MIN_PROMINENCE:
        raise CheckFailed(f"the camera-to-{ref.source} correlation is flat over the search window (±{max_offset:g} s: "
                          f"{rho.min():.2f} to {peak:.2f}): the angular rate changes too slowly; record motion "
                          "with changing roll, pitch or yaw rate with the markers in view")
    if i in (0, rho.size - 1):
        raise CheckFailed(f"the camera-to-{ref.source} correlation peaks at the edge of the search window "
                          f"({offsets[i]:+.3f} s): the offset may be larger; widen --max-offset")
    if second is not None and second >= MAX_SECOND_PEAK * peak:
        raise CheckFailed(f"the camera-to-{ref.source} correlation is ambiguous: peaks {peak:.2f} at "
                          f"{offsets[i]:+.3f} s and {second:.2f} elsewhere within ±{max_offset:g} s; the motion is "
                          "too periodic or too weak; record motion that changes irregularly")
    # least-squares uncertainty: residual variance over the sensitivity of the rates to the offset
    resid, R = _residuals(fit, t_off)
    h = 1e-4
    a_p, a_m = fit.reference(np.array([t_off + h, t_off - h]))
    sens = float(np.sum(((a_p - a_m) / (2 * h)) ** 2))
    dof = max(3 * n - (1 if R_given is not None else 4), 1)
    unc = float(np.sqrt(float(np.sum(resid ** 2)) / dof / sens)) if sens > 0 else float("inf")
    if not unc <= max_uncertainty:
        raise CheckFailed(f"the camera time offset is poorly determined ({t_off:+.4f} s ± {unc:.4f} s, more than "
                          f"{max_uncertainty:g} s): the angular rate changes too little over the {n} frame pairs; "
                          "record motion with changing roll, pitch or yaw rate with the markers in view")
    corr = float(fit.correlation(np.array([t_off]))[0][0])
    source = R_body_cam_source or ("given" if R_given is not None else "estimated")
    return TimeOffsetResult(t_offset=t_off, uncertainty=unc, correlation=corr, second_peak=second,
                            peak_width=width, pairs_used=n, pairs_rejected=int(t0.size - n), reference=ref.source,
                            reference_samples=ref.samples, rate_std=rate_std, R_body_cam_source=source, R_body_cam=R,
                            max_offset=float(max_offset), step=float(step))


# ------------------------------------------------------------------------------------------------ logs
def _reference_signal(path: Path, tm: TopicMap, reference: str, time_source: str) -> RateSignal:
    """The gyro (``imu``) or mocap attitude (``mocap``) of the log as a :class:`RateSignal`."""
    if reference == "auto":
        reference = "imu" if tm.imu else "mocap"
    if reference == "imu" and not tm.imu:
        raise LogError(f"{path}: the topic map {tm.source} names no [imu] topic (use --reference mocap)")
    if reference == "mocap" and tm.base_pose is None:
        raise LogError(f"{path}: the topic map {tm.source} names neither [imu] nor [base_pose]; the time offset "
                       "needs the gyro or the mocap attitude")
    topic = tm.imu if reference == "imu" else tm.base_pose.topic  # type: ignore[union-attr]
    reader = open_reader(path)
    t: list[int] = []
    values: list[Array] = []
    try:
        for _, msgtype, log_ns, msg in read_messages(reader, [topic], path):
            when = message_time(msg, log_ns, time_source)
            if reference == "imu":
                w = M.imu_from_msg(msg, log_ns).omega_body
                if M.is_finite_sample(w):
                    t.append(when)
                    values.append(w)
                continue
            ps = tm.base_pose
            for s in M.poses_from_msg(msg, msgtype, log_ns):
                if ps is not None and ((ps.parent is not None and s.parent != ps.parent)
                                       or (ps.child is not None and s.child != ps.child)):
                    continue
                if M.is_finite_sample(s.q_wxyz) and M.quat_is_valid(s.q_wxyz):
                    t.append(s.stamp_ns if time_source == "header" and s.stamp_ns else log_ns)
                    values.append(s.q_wxyz / np.linalg.norm(s.q_wxyz))
    finally:
        reader.close()
    ts = np.asarray(t, dtype=float) * 1e-9
    if reference == "imu":
        w = np.asarray(values, dtype=float).reshape(-1, 3) @ tm.R_body_imu.T
        return gyro_signal(ts, w, "imu")
    q = np.asarray(values, dtype=float).reshape(-1, 4)
    R = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix() if q.size else np.zeros((0, 3, 3))
    return pose_signal(ts, R, "mocap")


def _replay_object(tm: TopicMap, source: str) -> tuple[ObjectModel, UamModel]:
    """The observed object's layout and the vehicle, as replay finds them ([control] and [objects])."""
    control = dict(tm.control)
    model = UamModel.from_file(control.get("vehicle", "section6-quadrotor"))
    return observed_object(model, tm, control.get("object", "target"), source), model


def time_offset_from_log(path: str | Path, topic_map: TopicMap | str | Path | None = None, *,
                         reference: str = "auto", time_source: str = "header", obj: ObjectModel | None = None,
                         R_body_cam: ArrayLike | str | None = None, max_offset: float = 0.2, step: float = 0.001,
                         max_pixels: int | None = None, progress: Progress | None = None,
                         **thresholds: Any) -> TimeOffsetResult:
    """Estimate a log's camera time offset (see the module docstring).

    Args:
        path: an ``.mcap``/``.bag``/``.db3`` log, a ROS 2 bag folder or a simulate run folder.
        topic_map: a :class:`TopicMap`, a TOML path, or None: ``topics.toml`` next to the log,
            else the proposal of :func:`uamtool.io.logs.open_log`.
        reference: ``"imu"`` (gyro), ``"mocap"`` (base pose attitude) or ``"auto"`` (the gyro
            when the map names one).
        time_source: ``"header"`` (default: the camera's stamps, which is where clocks disagree)
            or ``"log"`` (receive times, for a replay in log time).
        obj: the marker layout; default: the one replay uses (``[control] object`` in the map's
            ``[objects]`` or the vehicle's).
        R_body_cam: the camera's rotation in B; default (None): the map's ``[camera] T_body_cam``,
            else the ``[control] vehicle``'s, else estimated from the rates; ``"estimate"``: always
            estimated from the rates.
        max_offset, step: the search grid (s).
        progress: called with (frames done, frames in the log).
        **thresholds: ``min_rate_std``, ``max_uncertainty``, ``min_pairs`` of :func:`estimate_time_offset`.

    Raises:
        LogError: the log cannot be read or lacks the camera or the reference stream.
        CheckFailed: the log does not determine the offset (see :func:`estimate_time_offset`).
    """
    if time_source not in ("header", "log"):
        raise InputError(f"--time-source must be 'header' or 'log', got {time_source!r}")
    if reference not in REFERENCES:
        raise InputError(f"--reference must be one of {', '.join(REFERENCES)}, got {reference!r}")
    p = Path(path)
    given_map = str(topic_map) if isinstance(topic_map, (str, Path)) else None
    if not p.exists():
        raise LogError(f"{p}: log not found (an .mcap, .bag or .db3 file, a ROS 2 bag folder or a run folder)")
    if topic_map is None:
        topic_map = find_topic_map(p)
    if isinstance(topic_map, (str, Path)):
        topic_map = load_topic_map(topic_map)
    if topic_map is None:  # the proposal, as replay makes it
        with open_log(p, None) as probe:
            topic_map = probe.topic_map
    tm: TopicMap = topic_map
    ts = time_source
    source_name = str(tm.source)
    model: UamModel | None = None
    if obj is None:
        obj, model = _replay_object(tm, source_name)
    R_src = None
    if isinstance(R_body_cam, str):
        if R_body_cam != "estimate":
            raise InputError(f"R_body_cam must be a rotation matrix, None or 'estimate', got {R_body_cam!r}")
        R_body_cam = None
    elif R_body_cam is not None:
        R_src = "given"
    elif tm.camera.T_body_cam is not None:
        R_body_cam, R_src = np.asarray(tm.camera.T_body_cam)[:3, :3], "topic map"
    elif "vehicle" in tm.control:
        model = model or UamModel.from_file(tm.control["vehicle"])
        R_body_cam, R_src = model.T_body_cam[:3, :3], "vehicle"
    ref = _reference_signal(p, tm, reference, ts)
    # the camera alone: no other stream can drop a frame, and no offset is applied
    cam_only = dataclasses.replace(tm, imu=None, base_pose=None, joints=None, joint_names=None, command_twist=None,
                                   command_array=None, control_state=None, groundtruth={}, t_offset=0.0)
    times: list[float] = []
    rotations: list[Array] = []
    frames = 0
    estimator = None
    key: bytes | None = None
    options: dict[str, Any] = {"time_source": ts, "t_offset": 0.0}
    if max_pixels is not None:
        options["max_pixels"] = max_pixels
    with open_log(p, cam_only, **options) as src:
        total = src.topics.get(tm.camera.image, ("", None))[1]
        for frame in src.frames():
            frames += 1
            c = frame.camera
            k = np.asarray(c.K).tobytes() + np.asarray(c.D).tobytes()
            if estimator is None or k != key:
                camera = PinholeCamera(K=np.asarray(c.K), distortion=np.asarray(c.D), width=int(c.width),
                                       height=int(c.height), distortion_model=c.distortion_model or "plumb_bob")
                estimator, key = build_estimator(obj, camera), k
            pose = measure(estimator, frame.image).pose
            if pose is None:
                continue
            R = np.asarray(pose.T_cam_obj)[:3, :3]
            if pose.ok or (pose.reason in TRACKED_REASONS and times and frame.t - times[-1] <= TRACK_MAX_AGE
                           and np.degrees(rotation_angle(rotations[-1].T @ R)) < TRACK_GATE_DEG):
                times.append(frame.t)
                rotations.append(R)
            if progress is not None:
                progress(frames, total)
    if frames == 0:
        raise LogError(f"{p}: no camera frame could be read on {tm.camera.image}")
    res = estimate_time_offset(np.asarray(times), np.asarray(rotations).reshape(-1, 3, 3), ref,
                               R_body_cam=R_body_cam, R_body_cam_source=R_src, max_offset=max_offset, step=step,
                               **thresholds)
    res.frames, res.frames_with_pose, res.time_source, res.path = frames, len(times), ts, str(p)
    res.topic_map, res.topic_map_time_source, res.topic_map_t_offset = given_map, tm.time_source, float(tm.t_offset)
    return res
