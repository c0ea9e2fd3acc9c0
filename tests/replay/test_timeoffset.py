"""``uamtool calib timeoffset``: the camera-to-IMU/mocap time offset recovered from the log alone.

Fast: the estimator on synthetic signals with a known offset, against an independent oracle (the
body rate by central differences of a closed-form attitude). Slow: simulated rendered-vision logs
whose camera header stamps are shifted by ``[faults] camera_time_offset = d``, which must give
``t_offset = -d`` within 3 ms; a hover log is refused.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from uamtool.cli import app
from uamtool.errors import CheckFailed
from uamtool.replay.timeoffset import (
    camera_rates,
    estimate_time_offset,
    gyro_signal,
    pose_signal,
    time_offset_from_log,
)
from uamtool.sim.run import simulate
from uamtool.sim.scenario import load_scenario

TOLERANCE = 0.003  # s, the bound


# ---------------------------------------------------------------------------------------- synthetic
class Motion:
    """A closed-form attitude R_world_body(t) = exp(theta(t)), theta a sum of sines (rad)."""

    def __init__(self, rng: np.random.Generator, amplitude: float = 0.3) -> None:
        self.A = rng.uniform(0.3, 1.0, (3, 3)) * amplitude / 2
        self.f = rng.uniform(0.3, 1.5, (3, 3))
        self.phi = rng.uniform(0, 2 * np.pi, (3, 3))

    def R(self, t: np.ndarray) -> np.ndarray:
        arg = 2 * np.pi * self.f[None] * np.asarray(t)[:, None, None] + self.phi[None]
        theta = np.sum(self.A[None] * np.sin(arg), axis=2)
        return Rotation.from_rotvec(theta).as_matrix()

    def omega_body(self, t: np.ndarray, h: float = 1e-6) -> np.ndarray:
        """The oracle: log(R(t-h)^T R(t+h)) / 2h."""
        Rm, Rp = self.R(t - h), self.R(t + h)
        return Rotation.from_matrix(np.einsum("nji,njk->nik", Rm, Rp)).as_rotvec() / (2 * h)


def synthetic(seed: int, d: float, *, duration: float = 8.0, amplitude: float = 0.3, pose_noise_deg: float = 0.05,
              gyro_noise: float = 0.003, gyro_bias: float = 0.01):
    """Camera frames (25 Hz) stamped ``capture + d``, the object's attitude in them with noise, a 250 Hz gyro."""
    rng = np.random.default_rng(seed)
    motion = Motion(rng, amplitude)
    R_body_cam = Rotation.random(random_state=seed).as_matrix()
    R_world_obj = Rotation.random(random_state=seed + 1).as_matrix()
    t_true = np.arange(0.3, duration - 0.3, 0.04)
    R_world_cam = np.einsum("nij,jk->nik", motion.R(t_true), R_body_cam)
    noise = Rotation.from_rotvec(rng.normal(0, np.radians(pose_noise_deg), (t_true.size, 3))).as_matrix()
    R_cam_obj = np.einsum("nji,jk,nkl->nil", R_world_cam, R_world_obj, noise)
    t_gyro = np.arange(0.0, duration, 0.004)
    gyro = motion.omega_body(t_gyro) + rng.normal(0, gyro_noise, (t_gyro.size, 3)) + gyro_bias
    return t_true + d, R_cam_obj, t_gyro, gyro, R_body_cam, motion


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(d=st.floats(-0.15, 0.15), seed=st.integers(0, 10_000), known_rotation=st.booleans())
def test_the_offset_of_synthetic_signals_is_recovered(d: float, seed: int, known_rotation: bool) -> None:
    t_cam, R_cam_obj, t_gyro, gyro, R_body_cam, _ = synthetic(seed, d)
    res = estimate_time_offset(t_cam, R_cam_obj, gyro_signal(t_gyro, gyro),
                               R_body_cam=R_body_cam if known_rotation else None)
    assert abs(res.t_offset + d) < 0.001, (res.t_offset, d, res.uncertainty)
    assert res.correlation > 0.95 and res.uncertainty < 0.002  # the reported 1-sigma, well inside the 5 ms refusal
    if not known_rotation:  # the rotation solved from the rates is the camera's
        assert np.degrees(Rotation.from_matrix(res.R_body_cam @ R_body_cam.T).magnitude()) < 1.0


def test_the_mocap_attitude_gives_the_same_offset() -> None:
    d = 0.037
    t_cam, R_cam_obj, _, _, R_body_cam, motion = synthetic(3, d)
    t_mocap = np.arange(0.0, 8.0, 0.01)
    res = estimate_time_offset(t_cam, R_cam_obj, pose_signal(t_mocap, motion.R(t_mocap)), R_body_cam=R_body_cam)
    assert abs(res.t_offset + d) < 0.001 and res.reference == "mocap"


def test_camera_rates_match_the_body_rate_oracle() -> None:
    """The rate from two successive poses is the mean body rate over the interval, in the camera frame
    (to second order in the rotation over the interval: here < 0.06 rad, so within 5e-3 rad/s at ~1.5 rad/s)."""
    t_cam, R_cam_obj, _, _, R_body_cam, motion = synthetic(5, 0.0, pose_noise_deg=0.0)
    t0, t1, w = camera_rates(t_cam, R_cam_obj)
    fine = np.linspace(0, 1, 201)
    for a, b, wk in list(zip(t0, t1, w, strict=True))[::20]:
        mean = motion.omega_body(a + (b - a) * fine).mean(axis=0)
        np.testing.assert_allclose(R_body_cam @ wk, mean, atol=5e-3)


def test_a_frame_without_a_pose_breaks_the_chain() -> None:
    t_cam, R_cam_obj, *_ = synthetic(6, 0.0)
    keep = np.ones(t_cam.size, dtype=bool)
    keep[10] = False
    t0, t1, _ = camera_rates(t_cam[keep], R_cam_obj[keep])
    assert t0.size == keep.sum() - 2 and np.all(t1 - t0 < 0.05)


def test_a_static_camera_is_refused() -> None:
    t_cam, R_cam_obj, t_gyro, gyro, R_body_cam, _ = synthetic(7, 0.02, amplitude=0.0)
    with pytest.raises(CheckFailed, match="too little angular motion"):
        estimate_time_offset(t_cam, R_cam_obj, gyro_signal(t_gyro, gyro), R_body_cam=R_body_cam)


def test_a_constant_rate_is_refused() -> None:
    """A steady yaw rate has no timing information: the rates do not vary (a gyro bias is taken out)."""
    t_gyro = np.arange(0.0, 8.0, 0.004)
    gyro = np.tile([0.0, 0.0, 0.8], (t_gyro.size, 1))
    t_cam = np.arange(0.3, 7.7, 0.04)
    R_cam_obj = Rotation.from_rotvec(np.outer(-0.8 * t_cam, [0, 0, 1])).as_matrix()
    with pytest.raises(CheckFailed, match="too little angular motion"):
        estimate_time_offset(t_cam, R_cam_obj, gyro_signal(t_gyro, gyro), R_body_cam=np.eye(3))


def test_an_offset_beyond_the_window_is_refused() -> None:
    t_cam, R_cam_obj, t_gyro, gyro, R_body_cam, _ = synthetic(8, 0.3)
    with pytest.raises(CheckFailed, match="edge of the search window"):
        estimate_time_offset(t_cam, R_cam_obj, gyro_signal(t_gyro, gyro), R_body_cam=R_body_cam, max_offset=0.2)


def test_unrelated_rates_are_refused() -> None:
    """A camera rate that is not the gyro's (the wrong topic, a moving object) does not correlate."""
    t_cam, R_cam_obj, *_ = synthetic(9, 0.0)
    _, _, t_gyro, gyro, R_body_cam, _ = synthetic(10, 0.0)
    with pytest.raises(CheckFailed, match="do not agree|ambiguous|poorly determined"):
        estimate_time_offset(t_cam, R_cam_obj, gyro_signal(t_gyro, gyro), R_body_cam=R_body_cam)


def test_too_few_frames_are_refused() -> None:
    t_cam, R_cam_obj, t_gyro, gyro, R_body_cam, _ = synthetic(11, 0.0)
    with pytest.raises(CheckFailed, match="only 9 pairs"):
        estimate_time_offset(t_cam[50:60], R_cam_obj[50:60], gyro_signal(t_gyro, gyro), R_body_cam=R_body_cam)


# ---------------------------------------------------------------------------------------- simulated
#: The grasp start flown hard: a large yaw error and fast gains make the base roll, pitch and yaw.
STRONG = {"duration": 4.0, "controller.v_cruise": 1.0, "controller.tau": 0.2, "controller.gain_position": 4.0,
          "controller.gain_orientation": 4.0, "controller.max_base_speed": 1.0, "controller.max_yaw_rate": 1.5,
          "start.orientation_error_rotvec": [0.2, -0.2, 0.6]}
#: The vehicle starting at the pre-grasp pose with no orientation error: a hover.
HOVER = {"duration": 3.0, "start.gripper_offset": [0.0, 0.0, 0.0], "start.orientation_error_rotvec": [0.0, 0.0, 0.0]}


def _simulated(out: Path, overrides: dict, d: float, seed: int) -> Path:
    scenario = load_scenario("grasp").with_overrides({**overrides, "faults.camera_time_offset": d})
    simulate(scenario, ["4"], out, vision="rendered", seed=seed)
    return out / "recording.mcap"


#: (d, seed): the simulator's clock starts at 0 and its first frame is at 0.04 s, so d < -0.04 s would
#: stamp it before 0 (refused by the recorder).
SWEEP = [(d, seed) for seed in (0, 1) for d in (-0.04, -0.015, 0.0, 0.025, 0.06)] + [(0.1, 0)]


@pytest.mark.slow
@pytest.mark.parametrize(("d", "seed"), SWEEP)
def test_a_simulated_camera_offset_is_recovered(tmp_path: Path, d: float, seed: int) -> None:
    log = _simulated(tmp_path / "run", STRONG, d, seed)
    res = time_offset_from_log(log)
    assert abs(res.t_offset + d) < TOLERANCE, res.to_dict()
    assert res.uncertainty < TOLERANCE and res.correlation > 0.9 and res.reference == "imu"
    # in log time (the recording's own topics.toml time base) the camera is on time
    assert abs(time_offset_from_log(log, time_source="log").t_offset) < TOLERANCE


@pytest.fixture(scope="module")
def strong_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _simulated(tmp_path_factory.mktemp("timeoffset") / "run", STRONG, 0.03, 2)


@pytest.mark.slow
def test_the_mocap_reference_agrees(strong_log: Path) -> None:
    """Against the mocap attitude (header stamps: its sample times, not the receive times)."""
    res = time_offset_from_log(strong_log, reference="mocap")
    assert res.reference == "mocap" and abs(res.t_offset + 0.03) < TOLERANCE, res.to_dict()
    est = time_offset_from_log(strong_log, R_body_cam="estimate")
    assert est.R_body_cam_source == "estimated" and abs(est.t_offset + 0.03) < TOLERANCE


@pytest.mark.slow
def test_cli_json_parses_and_the_text_names_the_replay_command(strong_log: Path) -> None:
    runner = CliRunner()
    got = runner.invoke(app, ["-q", "calib", "timeoffset", str(strong_log), "--json"])
    assert got.exit_code == 0, got.output
    doc = json.loads(got.stdout)
    assert abs(doc["t_offset"] + 0.03) < TOLERANCE and doc["pairs_used"] >= 20
    assert doc["command"].endswith(f"--time-source header --t-offset {doc['t_offset']:.4f}")
    text = runner.invoke(app, ["-q", "calib", "timeoffset", str(strong_log)])
    assert text.exit_code == 0 and f"t_offset = {doc['t_offset']:+.4f} s" in text.stdout
    assert doc["command"] in text.stdout


@pytest.mark.slow
def test_a_hover_is_refused(tmp_path: Path) -> None:
    log = _simulated(tmp_path / "hover", HOVER, 0.025, 0)
    with pytest.raises(CheckFailed, match="too little angular motion"):
        time_offset_from_log(log)
    got = CliRunner().invoke(app, ["-q", "calib", "timeoffset", str(log)])
    assert got.exit_code == 3
    assert "too little angular motion" in got.stderr and len(got.stderr.strip().splitlines()) == 1
