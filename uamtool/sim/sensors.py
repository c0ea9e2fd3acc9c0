"""Simulated sensors: rate, noise, bias and latency, all seeded.

Each sensor samples the physics at its own rate and delivers the sample ``latency`` s later,
as a real driver would. The numbers come from the scenario's ``[sensors]`` table.
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from uamtool import config

__all__ = ["UNREAD", "DelayedSensor", "SensorConfig", "SensorSpec"]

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
