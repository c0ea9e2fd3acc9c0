"""Simulated sensors: rate, noise, bias and latency, all seeded.

Each sensor samples the physics at its own rate and delivers the sample ``latency`` s later,
as a real driver would. The numbers come from the scenario's ``[sensors]`` table.

The simulator plans each camera-frame interval's samples and draws their noise with
:func:`plan_interval` and :func:`sample_interval`, scalar loops compiled by numba (``cache=True``;
``.py_func`` is the interpreted original).
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from numba import njit

from uamtool import config
from uamtool.geometry import Array

__all__ = ["UNREAD", "DelayedSensor", "SensorConfig", "SensorSpec", "plan_interval", "sample_interval"]

T = TypeVar("T")


@dataclass(frozen=True)
class SensorSpec:
    """Rate (Hz), white noise (std, sensor units), constant bias (sensor units, per axis), latency (s)."""

    rate_hz: float
    noise: float = 0.0
    bias: float = 0.0
    latency: float = 0.0
    angle_noise: float = 0.0  # rad, mocap attitude noise


@dataclass(frozen=True)
class SensorConfig:
    """The sensor suite of Sections VI-VII: IMU >= 200 Hz, mocap 100 Hz, joints 50 Hz, camera."""

    imu: SensorSpec = SensorSpec(250.0, noise=0.003, bias=0.002)
    accel: SensorSpec = SensorSpec(250.0, noise=0.05)
    mocap: SensorSpec = SensorSpec(100.0, noise=0.0005, angle_noise=0.0005, latency=0.005)
    joints: SensorSpec = SensorSpec(50.0, noise=0.0005, latency=0.0)
    camera_latency: float = 0.0
    pixel_noise: float = 0.3  # px, ideal-vision corner noise

    @classmethod
    def schema(cls) -> config.Table:
        """The ``[sensors]`` table: a sub-table per :class:`SensorSpec` field (``rate_hz`` > 0, the
        noises, bias and latency >= 0) and the other fields, all >= 0, less what the simulator
        does not read (:data:`UNREAD`): such a key is refused, never silently ignored."""
        rate, other = config.Number(gt=0.0), config.Number(ge=0.0)

        def spec(sensor: str) -> config.Table:
            return config.Table({f.name: config.optional(rate if f.name == "rate_hz" else other)
                                 for f in dataclasses.fields(SensorSpec) if f.name not in UNREAD.get(sensor, ())})

        return config.Table({f.name: config.optional(spec(f.name) if isinstance(f.default, SensorSpec) else other)
                             for f in dataclasses.fields(cls) if f.name not in UNREAD.get("", ())})

    @classmethod
    def from_dict(cls, doc: dict[str, Any], ctx: config.Context | str = "<memory>", key: str = "sensors"
                  ) -> SensorConfig:
        """The suite of a ``[sensors]`` table over the defaults; :class:`~uamtool.errors.ConfigError`
        naming ``key`` (``sensors.imu.noize: unknown key (did you mean 'noise'?)``)."""
        values = config.validate(cls.schema(), doc, ctx, key)
        default = cls()
        fields = {k: SensorSpec(**{**getattr(default, k).__dict__, **v}) if isinstance(v, dict) else v
                  for k, v in values.items()}
        return cls(**fields)


#: What :class:`~uamtool.sim.simulation.Simulation` does not read, per sensor ("" for the top level):
#: the accelerometer is sampled with the gyro (the IMU's rate and latency) with white noise only;
#: motion capture and joints have no bias; no camera latency is simulated.
UNREAD: dict[str, tuple[str, ...]] = {
    "imu": ("angle_noise",), "accel": ("rate_hz", "bias", "latency", "angle_noise"), "mocap": ("bias",),
    "joints": ("bias", "angle_noise"), "": ("camera_latency",),
}


class DelayedSensor(Generic[T]):
    """Samples arrive ``latency`` seconds after they were taken; :meth:`latest` gives the newest arrived."""

    def __init__(self, spec: SensorSpec) -> None:
        self.spec = spec
        self.period = 1.0 / spec.rate_hz
        self.next_sample = 0.0
        self.queue: collections.deque[tuple[float, T]] = collections.deque()
        self.current: tuple[float, T] | None = None

    def extend(self, samples: Iterable[tuple[float, T]]) -> None:
        """Samples ``(t, value)`` taken at ``t``, oldest first (the simulator's loop decides when, from
        :attr:`next_sample`, and advances it)."""
        self.queue.extend(samples)

    def latest(self, t: float) -> tuple[float, T] | None:
        """(stamp, value) of the newest sample that has arrived by time t."""
        while self.queue and self.queue[0][0] + self.spec.latency <= t + 1e-9:
            self.current = self.queue.popleft()
        return self.current


@njit(cache=True)
def plan_interval(t: float, dt: float, end: float, next_frame: float, periods: Array, next_samples: Array,
                  at: Array, rows: Array, times: Array, counts: Array) -> tuple[int, int, bool]:
    """The physics steps from ``t`` to the next camera frame (or ``end``) and the sensor samples in them.

    Times advance by exact float additions of the physics step ``dt``, as MuJoCo's clock does;
    sensor ``s`` (IMU, mocap, joints) is due at ``tk + 1e-9 >= next_samples[s]``, which then
    advances by ``periods[s]``, and the frame at ``tk + 1e-9 >= next_frame``.

    Args:
        periods, next_samples: (3,) per sensor; ``next_samples`` is advanced in place.
        at: out, the step offsets of the state snapshots the samples need (increasing; the
            number of steps last, the state after them): ``at[:n_at]``.
        rows, times: out, (3, n) per sensor the row of ``at`` and the time of each sample, in the
            order they are taken: ``rows[s, :counts[s]]``.
        counts: out, (3,) the samples per sensor.

    Returns:
        ``(steps, n_at, frame_due)``: after ``steps`` physics steps the frame is due (or the run
        ends); ``steps`` is -1 when ``at`` is too short for the interval.
    """
    counts[:] = 0
    n_at = 0
    k, tk = 0, t
    frame_due = False
    while tk < end:
        if k + 2 > at.shape[0]:
            return -1, 0, False
        due = tk + 1e-9
        taken = False
        for s in range(3):
            if due >= next_samples[s]:
                if not taken:
                    at[n_at] = k
                    n_at += 1
                    taken = True
                c = counts[s]
                rows[s, c], times[s, c] = n_at - 1, tk
                counts[s] = c + 1
                next_samples[s] += periods[s]
        if due >= next_frame:
            frame_due = True
            break
        tk += dt
        k += 1
    if n_at == 0 or at[n_at - 1] != k:
        at[n_at] = k
        n_at += 1
    return k, n_at, frame_due


@njit(cache=True)
def sample_interval(snaps: Array, rows: Array, counts: Array, z: Array, cols: Array, bias: Array, std: Array,
                    joint_offsets: Array, gyro: Array, accel: Array, position: Array, rotvec: Array, quat: Array,
                    joints: Array, gyro_sum: Array) -> None:
    """The noisy samples of one interval from the state snapshots ``snaps`` (rows ``[qpos, qvel, sensordata]``).

    Per sample (``rows``, ``counts``: :func:`plan_interval`): the gyro ``x + bias + std_g z`` and the
    accelerometer ``x + std_a z`` (IMU), the position ``x + std_p z``, the attitude noise rotation
    vector ``std_r z`` and the true quaternion (mocap), the joint angles ``x + std_q z + offsets``;
    ``z`` is one block of standard normals in the order IMU gyro, IMU accelerometer, mocap position,
    mocap attitude, joints, ``(samples, axes)`` each. The gyro samples' sum (row after row) is added
    to ``gyro_sum``.

    Args:
        cols: the snapshot columns: ``[gyro, accelerometer, qpos of the free joint, arm qpos]`` (first column of each).
        std: ``[gyro, accelerometer, mocap position, mocap attitude, joints]`` noise (std).
        gyro, accel, position, rotvec, quat, joints: out, a row per sample.
    """
    ni, nm, nj = counts[0], counts[1], counts[2]
    dof = joints.shape[1]
    cg, ca, cb, cq = cols[0], cols[1], cols[2], cols[3]
    for i in range(ni):
        r = rows[0, i]
        for a in range(3):
            gyro[i, a] = (snaps[r, cg + a] + bias[a]) + std[0] * z[3 * i + a]
            accel[i, a] = snaps[r, ca + a] + std[1] * z[3 * (ni + i) + a]
    if ni:
        for a in range(3):
            acc = gyro[0, a]
            for i in range(1, ni):
                acc += gyro[i, a]
            gyro_sum[a] += acc
    o = 6 * ni
    for i in range(nm):
        r = rows[1, i]
        for a in range(3):
            position[i, a] = snaps[r, cb + a] + std[2] * z[o + 3 * i + a]
            rotvec[i, a] = std[3] * z[o + 3 * (nm + i) + a]
        for a in range(4):
            quat[i, a] = snaps[r, cb + 3 + a]
    o += 6 * nm
    for i in range(nj):
        r = rows[2, i]
        for a in range(dof):
            joints[i, a] = (snaps[r, cq + a] + std[4] * z[o + dof * i + a]) + joint_offsets[a]
