"""CI mode on calibration checks: ``uamtool batch ... --check thresholds.toml`` exits 0 when every log's
camera-to-body calibration is within tolerance of the stored one, 3 when one has drifted; the JUnit XML
has one test case per job. The logs are synthetic ROS 2 bags with a known T_body_cam (tests/vision)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from uamtool.cli import app
from uamtool.errors import ConfigError
from uamtool.geometry import make_transform

from .helpers import write

THRESHOLDS = """# what CI enforces on top of each check's own tolerances
[calib_check]
calib_rot_deg = { max = 0.5 }
calib_trans_mm = { max = 3.0 }
"""


def _extrinsics(path, T):
    rows = "\n".join(f"  - [{', '.join(repr(float(v)) for v in r)}]" for r in T)
    return write(path, f"T_body_cam:\n{rows}\n")


@pytest.fixture(scope="module")
def calib(tmp_path_factory):
    from vision.bagdata import TOPICS, X_TRUE, write_calibration_log

    root = tmp_path_factory.mktemp("calib")
    for i, name in enumerate(("day1", "day2", "day3")):
        write_calibration_log(root / "logs" / name, seed=i)
    write(root / "topics.toml", TOPICS)
    _extrinsics(root / "good.yaml", X_TRUE)
    _extrinsics(root / "moved.yaml", X_TRUE @ make_transform(np.eye(3), [0.0, 0.006, 0.0]))  # 6 mm off
    write(root / "thresholds.toml", THRESHOLDS)
    block = """[[calib_check]]
name = "{name}"
logs = "{logs}"
expected = "{expected}"
pattern = "chessboard:9x6:0.025"
topics = "topics.toml"
tolerance = {{ rot_deg = 1.0, trans_mm = 10.0 }}
"""
    write(root / "pass.toml", block.format(name="cam", logs="logs/*", expected="good.yaml"))
    write(root / "drift.toml", block.format(name="cam", logs="logs/*", expected="good.yaml")
          + block.format(name="old", logs="logs/day2", expected="moved.yaml"))
    return root


def _run(*args):
    return CliRunner().invoke(app, ["-q", "batch", *map(str, args)])


@pytest.fixture(scope="module")
def checked(calib):
    """The two CI runs into one folder: every calibration in tolerance, then one more job that drifted.

    Each run's result, JUnit suite and summary table are kept, so the tests below read them in any
    order (and on any xdist worker)."""
    out, junit = calib / "out", calib / "junit.xml"
    runs = []
    for spec in ("pass.toml", "drift.toml"):
        res = _run(calib / spec, "--out", out, "--workers", "2", "--check", calib / "thresholds.toml",
                   "--junit", junit)
        runs.append((res, ET.parse(junit).getroot().find("testsuite") if junit.is_file() else None,
                     pd.read_parquet(out / "summary.parquet") if (out / "summary.parquet").is_file() else None))
    return out, runs


@pytest.mark.slow  # runs a batch
def test_check_passes_with_every_calibration_in_tolerance_then_fails_on_the_drifted_one(checked):
    _, [(res, suite, df), (res2, suite2, df2)] = checked
    assert res.exit_code == 0, res.output
    assert [c.get("name") for c in suite.iter("testcase")] == ["cam-day1", "cam-day2", "cam-day3"]
    assert suite.get("failures") == "0" and suite.get("errors") == "0"
    assert (df["calib_mode"] == "extrinsics").all() and df["calib_passed"].all()
    assert (df["calib_rot_deg"] < 0.5).all() and (df["calib_trans_mm"] < 3.0).all()

    # the same folder with one more job: a stored calibration 6 mm off (the three others are skipped)
    res, suite, df = res2, suite2, df2
    assert res.exit_code == 3, res.output
    assert res.stderr.strip().splitlines()[-1].startswith("uamtool: error: batch check: 1 of 4 jobs break ")
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == ["cam-day1", "cam-day2", "cam-day3", "old-day2"]
    assert suite.get("tests") == "4" and suite.get("failures") == "1" and suite.get("errors") == "0"
    failed = [c for c in cases if c.find("failure") is not None]
    assert [c.get("name") for c in failed] == ["old-day2"]
    msg = failed[0].find("failure").get("message")
    assert re.fullmatch(r"calib_trans_mm = [56]\.\d+ \(needs calib_trans_mm <= 3\)", msg), msg
    assert df.set_index("job")["this_run"].to_dict() == {"cam-day1": "skipped", "cam-day2": "skipped",
                                                          "cam-day3": "skipped", "old-day2": "ran"}
    drift = df.set_index("job").loc["old-day2", "calib_trans_mm"]
    assert 5.0 < drift < 7.0 and bool(df.set_index("job").loc["old-day2", "calib_passed"]) is True, \
        "within the job's own 10 mm tolerance: the CI threshold is what fails it"


@pytest.mark.slow  # runs a batch
def test_job_tolerance_out_of_bounds_fails_the_check_without_thresholds(calib, tmp_path):
    res = _run("--calib", calib / "moved.yaml", "--pattern", "chessboard:9x6:0.025", "--topics",
               calib / "topics.toml", "--tolerance", "trans_mm=3", str(calib / "logs" / "day1"),
               "--out", tmp_path / "out", "--workers", "1", "--check", write(tmp_path / "none.toml", ""))
    assert res.exit_code == 3, res.output
    suite = ET.parse(tmp_path / "out" / "junit.xml").getroot().find("testsuite")
    (case,) = suite.findall("testcase")
    assert case.get("name") == "calib-day1"
    msg = case.find("failure").get("message")
    assert re.fullmatch(r"calibration out of tolerance: T_body_cam_translation = [56]\.\d+ mm > 3", msg), msg


@pytest.mark.slow  # runs a batch
def test_report_of_a_calibration_batch_compares_the_jobs(checked):
    out, _ = checked
    res = CliRunner().invoke(app, ["report", str(out)])
    assert res.exit_code == 0, res.output
    page = (out / "report.html").read_text()
    assert "Batch comparison: out" in page and "old-day2" in page
    assert (out / "figures" / "batch_out_distributions.png").is_file()


@pytest.mark.parametrize("text, message", [
    ("[calib_check]\ncalib_rot = 0.5\n", "calib_check.calib_rot: unknown key (did you mean 'calib_rot_deg'?)"),
    ("[simulate]\nfinal_e_p_norm = { max = \"1 cm\" }\n", "simulate.final_e_p_norm.max: must be a number, got '1 cm'"),
    ("[simulate]\nfinal_e_p_norm = { below = 0.01 }\n", "simulate.final_e_p_norm.below: unknown key (valid keys: min, max)"),
    ("[everything]\nwall_s = 1\n", "everything: unknown key (valid keys: all, replay, simulate, calib_check)"),
    ("[simulate]\ndone = 1\n", "simulate.done: must be true or false, got 1"),
])
def test_bad_thresholds_are_a_config_error_before_any_job_runs(tmp_path, text, message):
    from uamtool.batch import load_thresholds

    path = write(tmp_path / "th.toml", text)
    with pytest.raises(ConfigError) as exc:
        load_thresholds(path)
    assert message in str(exc.value) and str(path) in str(exc.value)
    ok = write(tmp_path / "b.toml", "[[simulate]]\n")
    res = _run(ok, "--out", tmp_path / "out", "--check", path)
    assert res.exit_code == 2 and not (tmp_path / "out").exists()
