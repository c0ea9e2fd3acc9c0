"""Batch files: sweep expansion into jobs with stable ids, ``range(...)`` parsed (never evaluated), one-line
errors for what cannot run."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from uamtool.batch import jobs_from_logs, load_batch, parse_range
from uamtool.cli import app
from uamtool.errors import ConfigError, InputError

from .helpers import write

SWEEP = """name = "gains"
[[simulate]]
scenario = "grasp"
vision = "ideal"
record = false
[simulate.set]
duration = 3.0
sensors.pixel_noise = 0.5
[simulate.sweep]
gains.position = [0.5, 1.0, 2.0]
"controller.tau" = [0.2, 0.3]
seed = "range(12)"
"""


@given(st.integers(-50, 50), st.integers(-50, 50), st.integers(-7, 7).filter(lambda s: s != 0))
def test_parse_range_is_pythons_range(start, stop, step):
    for text, expected in ((f"range({stop})", range(stop)), (f"range({start}, {stop})", range(start, stop)),
                           (f"range( {start},{stop} , {step} )", range(start, stop, step))):
        if len(expected):
            assert parse_range(text) == list(expected)
        else:
            with pytest.raises(ConfigError, match="is empty"):
                parse_range(text)


@pytest.mark.parametrize("text", ["range(3) + [4]", "__import__('os').system('true')", "range(1.5)", "range(a)",
                                  "range(1, 2, 0)", "list(range(3))", "range()"])
def test_anything_but_integer_range_is_refused(text):
    with pytest.raises(ConfigError):
        parse_range(text, "sweep.seed")


def test_sweep_expands_to_the_cartesian_product_with_stable_sortable_ids(tmp_path):
    spec = load_batch(write(tmp_path / "gains.toml", SWEEP))
    assert len(spec.jobs) == 3 * 2 * 12 and spec.name == "gains"
    first = spec.jobs[0]
    assert first.id == "simulate-gain_position=0.5-tau=0.2-seed=00"
    assert first.params["overrides"] == {"duration": 3.0, "sensors.pixel_noise": 0.5, "controller.gain_position": 0.5,
                                         "controller.tau": 0.2}
    assert first.swept == {"controller.gain_position": 0.5, "controller.tau": 0.2, "seed": 0}
    assert spec.jobs[-1].id == "simulate-gain_position=2.0-tau=0.3-seed=11" and spec.jobs[-1].params["seed"] == 11
    assert [j.id for j in spec.jobs] == sorted(j.id for j in spec.jobs)
    again = load_batch(tmp_path / "gains.toml")
    assert [(j.id, j.spec_hash) for j in again.jobs] == [(j.id, j.spec_hash) for j in spec.jobs]
    changed = load_batch(write(tmp_path / "gains.toml", SWEEP.replace("duration = 3.0", "duration = 4.0")))
    assert [j.id for j in changed.jobs] == [j.id for j in spec.jobs]
    assert all(a.spec_hash != b.spec_hash for a, b in zip(changed.jobs, spec.jobs)), "a changed job is not skipped"


def test_stack_and_order_sweeps(tmp_path):
    spec = load_batch(write(tmp_path / "b.toml", """
[[simulate]]
name = "orders"
[simulate.sweep]
order = [["main", "fov"], ["fov", "main"]]
[[simulate]]
name = "stacks"
[simulate.sweep]
stack = ["1", "2", "3", "4"]
"""))
    assert [j.id for j in spec.jobs] == ["orders-order=main+fov", "orders-order=fov+main", "stacks-stack=1",
                                         "stacks-stack=2", "stacks-stack=3", "stacks-stack=4"]
    assert spec.jobs[1].params["stack"] == "custom" and spec.jobs[1].params["order"] == ["fov", "main"]
    assert spec.jobs[3].params["stack"] == "2" and spec.jobs[3].params["order"] is None


@pytest.mark.parametrize("body, message", [
    ("[[simulate]]\n[simulate.sweep]\ncontrol.gain = [1, 2]\n", "simulate[0].sweep.control.gain: unknown key (did you mean 'controller'?)"),
    ("[[simulate]]\n[simulate.sweep]\ngains.speed = [1, 2]\n", "use gains.<task> with <task> in position"),
    ("[[simulate]]\n[simulate.sweep]\nseed = 3\n", "a sweep value must be a list or \"range(...)\""),
    ("[[simulate]]\n[simulate.sweep]\nseed = []\n", "an empty list sweeps over nothing"),
    ("[[simulate]]\n[simulate.sweep]\ngains.position = [1]\ncontroller.gain_position = [2]\n", "given twice"),
    ("[[simulate]]\nvision = \"fancy\"\n", "simulate[0].vision: must be one of 'rendered', 'ideal', got 'fancy'"),
    ("[[simulate]]\nseeds = 3\n", "simulate[0].seeds: unknown key (did you mean 'seed'?)"),
    ("[[simulate]]\n[[simulate]]\n", "several jobs would be named simulate"),
    ("[[replays]]\n", "replays: unknown key (did you mean 'replay'?)"),
    ("name = \"x\"\n", "no jobs"),
    ("[[simulate]\n", "not valid TOML"),
])
def test_bad_batch_files_are_one_clear_config_error(tmp_path, body, message):
    path = write(tmp_path / "bad.toml", body)
    with pytest.raises(ConfigError) as exc:
        load_batch(path)
    assert message in str(exc.value) and str(path) in str(exc.value) and "\n" not in str(exc.value)


def test_log_globs_give_one_job_per_log_named_by_its_folder(flight_folders):
    logs = flight_folders / "logs"
    spec = jobs_from_logs([str(logs / "flight-0[1-3]"), str(logs / "*" / "recording.mcap")])
    assert [j.id for j in spec.jobs][:4] == ["replay-flight-01", "replay-flight-02", "replay-flight-03",
                                             "replay-corrupt"]
    assert len(spec.jobs) == 9, "a log matched twice is one job"
    every_file = jobs_from_logs([str(logs / "*" / "*")])
    assert len(every_file.jobs) == 9, "a wildcard skips the topics.toml files beside the logs"
    assert [j.id for j in jobs_from_logs([str(logs / "flight-0*") + "/"]).jobs] == [
        f"replay-flight-0{i}" for i in range(1, 9)], "a trailing / matches folders (their recording)"
    with pytest.raises(InputError, match="matches no log"):
        jobs_from_logs([str(flight_folders / "nothing-*.mcap")])


def test_cli_errors_are_one_line_and_no_job_runs(tmp_path):
    bad = write(tmp_path / "bad.toml", "[[simulate]]\n[simulate.sweep]\nseed = \"range(1, 2, 0)\"\n")
    res = CliRunner().invoke(app, ["batch", str(bad), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2
    assert res.stderr == f"uamtool: error: {bad}: simulate[0].sweep.seed: 'range(1, 2, 0)': the step must not be 0\n"
    assert not (tmp_path / "out").exists()
    ok = write(tmp_path / "ok.toml", "[[simulate]]\n")
    res = CliRunner().invoke(app, ["batch", str(ok), "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"])
    assert res.exit_code == 2 and "not both" in res.stderr
    res = CliRunner().invoke(app, ["batch", str(ok), "--scheduler", "127.0.0.1:1"])
    assert res.exit_code == 2 and "give the scheduler address, e.g. tcp://" in res.stderr


def test_unreachable_scheduler_is_an_input_error(tmp_path):
    ok = write(tmp_path / "ok.toml", "[[simulate]]\n")
    res = CliRunner().invoke(app, ["-q", "batch", str(ok), "--out", str(tmp_path / "out"),
                                   "--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "1"])
    assert res.exit_code == 2
    assert res.stderr.startswith("uamtool: error: cannot reach the Dask scheduler at tcp://127.0.0.1:9")


def test_dry_run_lists_the_jobs(tmp_path):
    path = write(tmp_path / "gains.toml", SWEEP)
    res = CliRunner().invoke(app, ["batch", str(path), "--dry-run"])
    assert res.exit_code == 0
    lines = res.stdout.splitlines()
    assert lines[0].split() == ["simulate", "simulate-gain_position=0.5-tau=0.2-seed=00"]
    assert lines[-1] == "72 jobs -> runs/gains"
