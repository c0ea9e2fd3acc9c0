"""Every configuration file a user writes, through the command that reads it: a misspelled key, a wrong
type, NaN, inf, 0 and a negative value (where those are wrong) each give exit 2 and one line naming the
file and the dotted key, never a traceback; overrides are named as such, not blamed on the file."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from typer.testing import CliRunner

from uamtool.cli import app
from uamtool.io.logs import load_topic_map
from uamtool.sim.scenario import load_scenario
from uamtool.vision.calibration import parse_tolerances

ROOT = Path(__file__).resolve().parents[2]
BATCH = """[[simulate]]
name = "g"
scenario = "grasp"
seed = 1
[simulate.set]
duration = 3.0
sensors.pixel_noise = 0.5
[simulate.sweep]
tau = [0.2, 0.3]

[[calib_check]]
logs = "calib/*.mcap"
expected = "e.yaml"
pattern = "chessboard:9x6:0.025"
tolerance = { rot_deg = 1.0, trans_mm = 10.0 }
every = 2

[[replay]]
logs = "calib/*.mcap"
t_max_diff = 0.04
"""


@dataclass(frozen=True)
class Kind:
    """A configuration file type: a valid text, the command that reads it, and how to load it here."""

    name: str
    text: str
    argv: Callable[[Path, Path], list[str]]  # (the file, the work folder) -> command line
    loads: Callable[[Path, Path], None]  # the valid text loads (in-process, or a command that exits 0)


def _invoke(argv: list[str]):  # noqa: ANN202
    res = CliRunner().invoke(app, ["-q", *argv])  # -q: no progress lines, only the error
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res


def _ok(argv: list[str]) -> None:
    res = _invoke(argv)
    assert res.exit_code == 0, res.stderr


def _setup_batch(work: Path) -> None:
    (work / "calib").mkdir(exist_ok=True)
    (work / "calib" / "a.mcap").write_bytes(b"")
    (work / "e.yaml").write_text("T_body_cam: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n")
    (work / "ok.toml").write_text("[[simulate]]\n[simulate.set]\nduration = 1.0\n")
    if not (work / "x.mcap").exists():  # a real recording: replay opens the log before it reads the topic map
        (work / "x.mcap").symlink_to(ROOT / "datasets" / "grasp-stack4" / "recording.mcap")


KINDS = {
    "scenario": Kind("scenario", (ROOT / "uamtool/sim/scenarios/grasp.toml").read_text(),
                     lambda f, w: ["simulate", "--scenario", str(f), "--out", str(w / "out")],
                     lambda f, w: load_scenario(f) and None),
    "vehicle": Kind("vehicle", (ROOT / "uamtool/model/vehicles/section6_quadrotor.toml").read_text(),
                    lambda f, w: ["model", str(f)], lambda f, w: _ok(["model", str(f)])),
    "topic map": Kind("topic map", (ROOT / "datasets/grasp-stack4/topics.toml").read_text(),
                      lambda f, w: ["replay", str(w / "x.mcap"), "--topics", str(f), "--out", str(w / "out")],
                      lambda f, w: load_topic_map(f) and None),
    "batch": Kind("batch", BATCH, lambda f, w: ["batch", str(f), "--dry-run"],
                  lambda f, w: _ok(["batch", str(f), "--dry-run"])),
    "thresholds": Kind("thresholds", (ROOT / "docs/ci/thresholds.toml").read_text(),
                       lambda f, w: ["batch", str(w / "ok.toml"), "--check", str(f), "--dry-run"],
                       lambda f, w: _ok(["batch", str(w / "ok.toml"), "--check", str(f), "--dry-run"])),
}

CASES = [
    # the scenario (uamtool simulate --scenario F)
    ("scenario", "duration = 45.0", "durration = 45.0", "durration: unknown key (did you mean 'duration'?)"),
    ("scenario", "noise = 0.003, bias", "noize = 0.003, bias",
     "sensors.imu.noize: unknown key (did you mean 'noise'?)"),
    ("scenario", "gain_position = 1.0", 'gain_position = "high"',
     "controller.gain_position: must be a number, got 'high'"),
    ("scenario", "imu = { rate_hz = 250.0", "imu = { rate_hz = nan", "sensors.imu.rate_hz: must be finite, got nan"),
    ("scenario", "duration = 45.0", "duration = inf", "duration: must be finite, got inf"),
    ("scenario", "imu = { rate_hz = 250.0", "imu = { rate_hz = 0", "sensors.imu.rate_hz: must be > 0, got 0"),
    ("scenario", "noise = 0.003, bias", "noise = -0.003, bias", "sensors.imu.noise: must be >= 0, got -0.003"),
    ("scenario", "physics_dt = 0.001", "physics_dt = -0.001", "physics_dt: must be > 0, got -0.001"),
    ("scenario", "trajectory_duration = 10.0", "trajectory_duration = 0.0", "mission.trajectory_duration: must be > 0"),
    ("scenario", "[stacks]", "[faults]\noclude = [[1.0, 2.0]]\n[stacks]", "faults.oclude: unknown key (did you mean "
                                                                          "'occlude'?)"),
    ("scenario", "[stacks]", "[faults]\nocclude = [[2.0, 1.0]]\n[stacks]", "faults.occlude[0]: the window must end"),
    ("scenario", "[stacks]", "[faults]\nweak_motors = [[1.0, 2.0, -0.5]]\n[stacks]",
     "faults.weak_motors[0][2]: must be >= 0, got -0.5"),
    # the calibration faults (uamtool/sim/scenario.py CalibrationFaults), one row per key
    ("scenario", "[stacks]", "[faults]\ncamera_extrinsics_error = { translation = [0.01, 0.0], rpy_deg = [1, 0, 0] }\n"
     "[stacks]", "faults.camera_extrinsics_error.translation: must have 3 entries, got 2"),
    ("scenario", "[stacks]", "[faults]\ncamera_extrinsics_error = { rpy_deg = [nan, 0, 0] }\n[stacks]",
     "faults.camera_extrinsics_error.rpy_deg[0]: must be finite, got nan"),
    ("scenario", "[stacks]", "[faults]\ncamera_extrinsics_error = { rpy_degs = [1, 0, 0] }\n[stacks]",
     "faults.camera_extrinsics_error.rpy_degs: unknown key (did you mean 'rpy_deg'?)"),
    ("scenario", "[stacks]", "[faults]\njoint_offsets_deg = [0.5, 0.5]\n[stacks]",
     "faults.joint_offsets_deg: must have one offset per arm joint (6 for vehicle 'section6-quadrotor'), got 2"),
    ("scenario", "[stacks]", '[faults]\njoint_offsets_deg = [0.5, 0.5, "x", 0, 0, 0]\n[stacks]',
     "faults.joint_offsets_deg[2]: must be a number, got 'x'"),
    ("scenario", "[stacks]", "[faults]\nintrinsics_error = { fx = 0.0 }\n[stacks]",
     "faults.intrinsics_error.fx: must be > 0, got 0.0"),
    ("scenario", "[stacks]", "[faults]\nintrinsics_error = { fx = inf }\n[stacks]",
     "faults.intrinsics_error.fx: must be finite, got inf"),
    ("scenario", "[stacks]", "[faults]\nintrinsic_error = { fx = 1.01 }\n[stacks]",
     "faults.intrinsic_error: unknown key (did you mean 'intrinsics_error'?)"),
    ("scenario", "[stacks]", '[faults]\ncamera_time_offset = "20 ms"\n[stacks]',
     "faults.camera_time_offset: must be a number, got '20 ms'"),
    ("scenario", "[stacks]", "[faults]\ncamera_time_offset = nan\n[stacks]",
     "faults.camera_time_offset: must be finite, got nan"),
    ("scenario", "[stacks]", "[faults]\ncamera_time_offset = -0.05\n[stacks]",
     "faults.camera_time_offset: -0.05 s would stamp the first camera frame (at 0.04 s) before time 0"),
    ("scenario", "[start]", "[strat]", "strat: unknown key (did you mean 'start'?)"),
    ("scenario", "gripper_offset = [0.70, 0.45, 0.95]", "gripper_offset = [0.70, 0.45]",
     "start.gripper_offset: must have 3 entries, got 2"),
    ("scenario", 'vehicle = "section6-quadrotor"', 'vehicle = 6', "vehicle: must be a string, got 6"),
    # the vehicle description (uamtool model F)
    ("vehicle", "time_constant = 0.02", "time_constnt = 0.02",
     "rotors.time_constnt: unknown key (did you mean 'time_constant'?)"),
    ("vehicle", "mass = 3.85", 'mass = "heavy"', "base.mass: must be a number, got 'heavy'"),
    ("vehicle", "mass = 3.85", "mass = nan", "base.mass: must be finite, got nan"),
    ("vehicle", "max_thrust = 30.0", "max_thrust = inf", "rotors.max_thrust: must be finite, got inf"),
    ("vehicle", "mass = 3.85", "mass = 0", "base.mass: must be > 0, got 0"),
    ("vehicle", "rate_hz = 25.0", "rate_hz = -25.0", "camera.rate_hz: must be > 0, got -25.0"),
    ("vehicle", "time_constant = 0.02", "time_constant = -0.02", "rotors.time_constant: must be >= 0, got -0.02"),
    ("vehicle", "width = 640", "width = 640.5", "camera.width: must be an integer, got 640.5"),
    ("vehicle", "masses = [0.15,", "masses = [-0.15,", "arm.masses[0]: must be > 0, got -0.15"),
    ("vehicle", "{ id = 1, size = 0.12", "{ id = 1, sise = 0.12",
     "objects.target.markers[0].sise: unknown key (did you mean 'size'?)"),
    # the topic map (uamtool replay LOG --topics F)
    ("topic map", "[imu]\ntopic", "[imu]\ntopik", "imu.topik: unknown key (did you mean 'topic'?)"),
    ("topic map", "t_max_diff = 0.04", 't_max_diff = "fast"', "time.t_max_diff: must be a number, got 'fast'"),
    ("topic map", "t_max_diff = 0.04", "t_max_diff = nan", "time.t_max_diff: must be finite, got nan"),
    ("topic map", "t_offset = 0.0", "t_offset = inf", "time.t_offset: must be finite, got inf"),
    ("topic map", "t_max_diff = 0.04", "t_max_diff = 0", "time.t_max_diff: must be > 0, got 0"),
    ("topic map", "t_max_diff = 0.04", "t_max_diff = -0.04", "time.t_max_diff: must be > 0, got -0.04"),
    ("topic map", "tau = 0.3", "tau = -0.3", "control.config.tau: must be > 0 and < 1/max(gain)"),
    ("topic map", "gain_cog = 1.0", "gain_cog = nan", "control.config.gain_cog: must be finite, got nan"),
    ("topic map", 'source = "log"', 'source = "wall"', "time.source: must be one of 'header', 'log', got 'wall'"),
    ("topic map", 'base = "/groundtruth/uam/pose"', 'base = { topic = "/g", parnt = "w" }',
     "groundtruth.base.parnt: unknown key (did you mean 'parent'?)"),
    # the batch file (uamtool batch F)
    ("batch", 'scenario = "grasp"', 'scenrio = "grasp"', "simulate[0].scenrio: unknown key (did you mean 'scenario'?)"),
    ("batch", "seed = 1", 'seed = "one"', "simulate[0].seed: must be an integer, got 'one'"),
    ("batch", "seed = 1", "seed = -1", "simulate[0].seed: must be >= 0, got -1"),
    ("batch", "duration = 3.0", "duration = nan", "simulate[0].set.duration: must be finite, got nan"),
    ("batch", "duration = 3.0", "duration = inf", "simulate[0].set.duration: must be finite, got inf"),
    ("batch", "duration = 3.0", "duration = 0", "simulate[0].set.duration: must be > 0, got 0"),
    ("batch", "duration = 3.0", "duration = -1", "simulate[0].set.duration: must be > 0, got -1"),
    ("batch", "tau = [0.2, 0.3]", "tau = [0.2, -0.3]", "simulate[0].sweep.tau: must be > 0 and < 1/max(gain)"),
    ("batch", "sensors.pixel_noise = 0.5", "sensors.pixel_nois = 0.5",
     "simulate[0].set.sensors.pixel_nois: unknown key (did you mean 'pixel_noise'?)"),
    ("batch", "rot_deg = 1.0", "rot_deg = 0", "calib_check[0].tolerance.rot_deg: must be > 0, got 0"),
    ("batch", "rot_deg = 1.0", "rot_dge = 1.0", "calib_check[0].tolerance.rot_dge: unknown key (did you mean "
                                                 "'rot_deg'?)"),
    ("batch", "every = 2", "every = 0", "calib_check[0].every: must be >= 1, got 0"),
    ("batch", "t_max_diff = 0.04", "t_max_diff = -1", "replay[0].t_max_diff: must be > 0, got -1"),
    ("batch", "[[replay]]", "[[replays]]", "replays: unknown key (did you mean 'replay'?)"),
    # the thresholds (uamtool batch B --check F); 0 and negative bounds are bounds
    ("thresholds", "calib_rot_deg = { max", "calib_rot_degs = { max",
     "calib_check.calib_rot_degs: unknown key (did you mean 'calib_rot_deg'?)"),
    ("thresholds", "{ max = 0.5 }", '{ max = "0.5" }', "calib_check.calib_rot_deg.max: must be a number, got '0.5'"),
    ("thresholds", "{ max = 0.5 }", "{ max = nan }", "calib_check.calib_rot_deg.max: must be finite, got nan"),
    ("thresholds", "final_e_p_norm = 0.01", "final_e_p_norm = inf", "simulate.final_e_p_norm: must be finite, got inf"),
    ("thresholds", "done = true", "done = 1", "simulate.done: must be true or false, got 1"),
    ("thresholds", "[replay]", "[replays]", "replays: unknown key (did you mean 'replay'?)"),
]


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_the_shipped_file_of_each_kind_loads(tmp_path, kind):
    _setup_batch(tmp_path)
    path = tmp_path / "f.toml"
    path.write_text(KINDS[kind].text)
    KINDS[kind].loads(path, tmp_path)


@pytest.mark.parametrize(("kind", "old", "new", "expected"), CASES, ids=[f"{c[0]}:{c[2]}" for c in CASES])
def test_a_bad_value_or_key_is_exit_2_with_the_file_and_dotted_key_in_one_line(tmp_path, kind, old, new, expected):
    _setup_batch(tmp_path)
    text = KINDS[kind].text
    assert old in text
    path = tmp_path / "f.toml"
    path.write_text(text.replace(old, new, 1))
    res = _invoke(KINDS[kind].argv(path, tmp_path))
    assert res.exit_code == 2, res.output
    assert res.stderr.startswith(f"uamtool: error: {path}: {expected}"), res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.output
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("spec", "expected"), [
    ("rot_degg=1", "rot_degg: unknown key (did you mean 'rot_deg'?)"),
    ("rot_deg=wide", "rot_deg: must be a number, got 'wide'"),
    ("rot_deg=nan", "rot_deg: must be finite, got nan"),
    ("trans_mm=inf", "trans_mm: must be finite, got inf"),
    ("reproj_px=0", "reproj_px: must be > 0, got 0.0"),
    ("f_px=-1", "f_px: must be > 0, got -1.0"),
])
def test_calib_check_tolerances_are_checked_by_the_same_reader(tmp_path, spec, expected):
    _setup_batch(tmp_path)
    assert parse_tolerances(["rot_deg=0.5,trans_mm=5"])["trans_mm"] == 5.0
    res = _invoke(["calib", "check", str(tmp_path / "x.mcap"), "--expected", str(tmp_path / "e.yaml"),
                   "--pattern", "chessboard:9x6:0.025", "--tolerance", spec])
    assert res.exit_code == 2 and res.stderr == f"uamtool: error: --tolerance: {expected}\n"


@pytest.mark.parametrize(("value", "expected"), [
    ("-1", "--duration: must be > 0, got -1.0"), ("0", "--duration: must be > 0, got 0.0"),
    ("nan", "--duration: must be finite, got nan"), ("inf", "--duration: must be finite, got inf"),
])
def test_a_command_line_override_is_named_not_blamed_on_the_scenario(tmp_path, value, expected):
    res = _invoke(["simulate", "--scenario", "grasp", "--duration", value, "--out", str(tmp_path / "out")])
    assert res.exit_code == 2 and res.stderr == f"uamtool: error: {expected}\n"
    assert not (tmp_path / "out").exists()


def test_a_bad_vehicle_named_by_a_scenario_names_both_files(tmp_path):
    vehicle = tmp_path / "v.toml"
    vehicle.write_text(KINDS["vehicle"].text.replace("time_constant", "time_constnt"))
    scenario = tmp_path / "s.toml"
    scenario.write_text(KINDS["scenario"].text.replace('"section6-quadrotor"', f'"{vehicle}"'))
    res = _invoke(["simulate", "--scenario", str(scenario), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2
    assert res.stderr == (f"uamtool: error: {scenario}: vehicle: {vehicle}: rotors.time_constnt: unknown key "
                          "(did you mean 'time_constant'?)\n")


@pytest.mark.parametrize(("options", "expected"), [
    (["--start", "nan"], "--start: must be finite, got nan"),
    (["--t-max-diff", "-1"], "--t-max-diff: must be > 0, got -1.0"),
    (["--t-offset", "inf"], "--t-offset: must be finite, got inf"),
    (["--time-source", "wall"], "--time-source: must be one of 'header', 'log', got 'wall'"),
    (["--association", "nearest"], "--association: must be one of 'interpolate', 'latest', got 'nearest'"),
    (["--start", "5", "--end", "1"], "--end: must be after start (5), got 1"),
])
def test_replay_options_are_checked_as_a_batch_block_s_and_named_as_options(tmp_path, options, expected):
    _setup_batch(tmp_path)
    res = _invoke(["replay", str(tmp_path / "x.mcap"), "--out", str(tmp_path / "out"), *options])
    assert res.exit_code == 2 and res.stderr == f"uamtool: error: {expected}\n"
    assert not (tmp_path / "out").exists()
