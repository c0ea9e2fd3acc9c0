"""One batch of 8 replays (+ a corrupt log) and an 8-seed simulate sweep, on the local process pool and on a
Dask LocalCluster: the same jobs, the same summary table; a failed job does not stop the others."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from uamtool.batch import comparable, evaluate, load_batch, load_thresholds, run_batch
from uamtool.cli import app

from .helpers import N_FLIGHTS, write

pytestmark = pytest.mark.slow  # batches of replays and simulations on a pool and a Dask cluster

N_SEEDS = 8
LAB = f"""name = "lab"

[[replay]]
name = "flights"
logs = "logs/*/recording.mcap"

[[simulate]]
name = "seeds"
scenario = "grasp"
vision = "ideal"
record = false
[simulate.set]
duration = 1.0
[simulate.sweep]
seed = "range({N_SEEDS})"
"""


@pytest.fixture(scope="module")
def lab(flights, tmp_path_factory):
    from distributed import LocalCluster

    spec = load_batch(write(flights / "lab.toml", LAB))
    root = tmp_path_factory.mktemp("lab")
    local = run_batch(spec, root / "local", workers=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                      processes=True) as cluster:
        dask = run_batch(spec, root / "dask", scheduler=cluster.scheduler_address)
        prefixes = {k: tp.state_counts["memory"] for k, tp in cluster.scheduler.task_prefixes.items()}
    return spec, local, dask, prefixes


def test_the_batch_expands_to_eight_replays_a_corrupt_log_and_eight_seeds(lab):
    spec = lab[0]
    kinds = [j.kind for j in spec.jobs]
    assert kinds.count("replay") == N_FLIGHTS + 1 and kinds.count("simulate") == N_SEEDS
    assert [j.id for j in spec.jobs if j.kind == "replay"] == ["flights-corrupt"] + [
        f"flights-flight-{i:02d}" for i in range(1, N_FLIGHTS + 1)]
    assert [j.id for j in spec.jobs if j.kind == "simulate"] == [f"seeds-seed={s}" for s in range(N_SEEDS)]


def test_local_pool_and_dask_cluster_give_identical_summary_tables(lab):
    _, local, dask, prefixes = lab
    assert sum(n for k, n in prefixes.items() if k.startswith("uamtool-batch")) == len(lab[0].jobs), \
        "every job ran (and finished) as a task of the Dask scheduler"
    a, b = comparable(local.table), comparable(dask.table)
    pd.testing.assert_frame_equal(a, b)
    on_disk = comparable(pd.read_parquet(dask.out / "summary.parquet"))
    pd.testing.assert_frame_equal(a, on_disk)
    # the seeds differ (noise), the copies of one flight replay to the same numbers
    sims = a[a["kind"] == "simulate"]
    assert sims["seed"].tolist() == list(range(N_SEEDS)) and sims["pose_rmse_m"].nunique() == N_SEEDS
    flights = a[a["job"].str.startswith("flights-flight")]
    assert flights["final_e_p_norm"].nunique() == 1 and flights["pose_rmse_m"].iloc[0] < 0.02
    assert (flights["cmd_diff_max"] < 1e-6).all(), "replay recomputes the recorded commands"


@pytest.mark.parametrize("which", ["local", "dask"])
def test_corrupt_log_fails_with_its_reason_while_the_rest_succeed(lab, which):
    res = lab[1] if which == "local" else lab[2]
    df = res.table
    bad = df[df["job"] == "flights-corrupt"].iloc[0]
    assert bad["status"] == "failed"
    assert "logs/corrupt/recording.mcap: cannot read log" in bad["reason"]
    assert (df[df["job"] != "flights-corrupt"]["status"] == "complete").all()
    # the job's run folder keeps what the readable part of the log gave, and says where the damage stopped it
    manifest = json.loads((res.out / "jobs" / "flights-corrupt" / "manifest.json").read_text())
    assert manifest["status"] == "incomplete" and manifest["reason"] in bad["reason"] and list(manifest)[-1] == "status"
    assert (res.out / "jobs" / "flights-corrupt" / "timeseries.parquet").exists()


def test_batch_manifest_lists_every_job_and_the_complete_runs_for_the_report(lab):
    res = lab[1]
    doc = json.loads((res.out / "manifest.json").read_text())
    assert doc["kind"] == "batch" and doc["status"] == "failed" and "1 of 17 jobs failed" in doc["reason"]
    assert len(doc["jobs"]) == 17 and len(doc["runs"]) == 16
    for r in doc["runs"]:
        run = json.loads((res.out / r["path"] / "manifest.json").read_text())
        assert r["status"] == run["status"] == "complete"
        assert (res.out / r["path"] / "timeseries.parquet").is_file()


def test_summary_csv_and_markdown_hold_the_same_jobs_as_the_parquet(lab):
    out = lab[1].out
    pq = pd.read_parquet(out / "summary.parquet")
    csv = pd.read_csv(out / "summary.csv")
    assert csv["job"].tolist() == pq["job"].tolist()
    assert csv["final_e_p_norm"].round(9).equals(pq["final_e_p_norm"].round(9))
    md = (out / "summary.md").read_text().splitlines()
    rows = [line for line in md if line.startswith("| ") and not line.startswith("| job ")]
    assert len(rows) == 17 and "16 complete" in md[2] and "1 failed" in md[2]


def test_rerun_skips_the_complete_jobs_and_retries_the_failed_one(lab):
    spec, local = lab[0], lab[1]
    before = {p: p.stat().st_mtime_ns for p in (local.out / "jobs").glob("*/manifest.json")}
    again = run_batch(spec, local.out, workers=2)
    assert again.skipped == 16
    assert again.results["flights-corrupt"]["this_run"] == "ran"
    assert again.results["flights-corrupt"]["status"] == "failed"
    for p, t in before.items():
        if p.parent.name != "flights-corrupt":
            assert p.stat().st_mtime_ns == t, f"{p} was rewritten"
    pd.testing.assert_frame_equal(comparable(again.table), comparable(local.table))


def test_force_runs_a_complete_job_again(lab, flights):
    from uamtool.batch.spec import BatchSpec

    spec, local = lab[0], lab[1]
    one = BatchSpec("one", [j for j in spec.jobs if j.id == "flights-flight-01"])
    m = local.out / "jobs" / "flights-flight-01" / "manifest.json"
    end = json.loads(m.read_text())["end"]
    res = run_batch(one, local.out, workers=1, force=True)
    assert res.results["flights-flight-01"]["this_run"] == "ran"
    assert json.loads(m.read_text())["end"] != end


def test_check_thresholds_on_the_summary_rows(lab, tmp_path):
    rows = [lab[1].results[j.id]["row"] for j in lab[0].jobs]
    th = load_thresholds(write(tmp_path / "th.toml", "[simulate]\nfinal_e_p_norm = 0.01\n"
                                                       "[replay]\npose_rmse_m = { max = 0.02 }\n"))
    verdicts = {v.job: v for v in evaluate(rows, th)}
    assert verdicts["flights-corrupt"].error.startswith("failed: ")
    assert all(verdicts[f"flights-flight-{i:02d}"].passed for i in range(1, N_FLIGHTS + 1))
    sims = [v for v in verdicts.values() if v.kind == "simulate"]
    assert len(sims) == N_SEEDS and all(v.failures and "final_e_p_norm = 1.2" in v.failures[0] for v in sims), \
        "after 1 s the gripper is still ~1.2 m from the grasp: above the 1 cm bound"


def test_cli_check_on_the_batch_exits_3_with_one_junit_case_per_job(lab, tmp_path):
    th = write(tmp_path / "th.toml", "[replay]\npose_rmse_m = { max = 0.02 }\n")
    junit = tmp_path / "ci" / "junit.xml"
    res = CliRunner().invoke(app, ["-q", "batch", str(lab[0].source), "--out", str(lab[1].out), "--workers", "1",
                                   "--check", str(th), "--junit", str(junit)])
    assert res.exit_code == 3, res.output
    assert res.stderr.strip().splitlines()[-1] == f"uamtool: error: batch check: 1 of 17 jobs break {th} (see {junit})"
    suite = ET.parse(junit).getroot().find("testsuite")
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == [j.id for j in lab[0].jobs]
    assert suite.get("tests") == "17" and suite.get("errors") == "1" and suite.get("failures") == "0"
    (err,) = [c for c in cases if c.find("error") is not None]
    assert err.get("name") == "flights-corrupt" and "cannot read log" in err.find("error").get("message")


SAMPLES = Path(__file__).resolve().parents[2] / "datasets"


@pytest.mark.skipif(not (SAMPLES / "grasp-stack4").is_dir() or not (SAMPLES / "plug-stack4").is_dir(),
                    reason="the sample recordings (datasets/regenerate.sh) are not there")
def test_the_sample_recordings_mcap_and_ros1_bag_replay_in_one_batch(tmp_path):
    from uamtool.batch import jobs_from_logs

    spec = jobs_from_logs([str(SAMPLES / "*") + "/"], name="samples")
    assert [j.id for j in spec.jobs] == ["replay-grasp-stack4", "replay-plug-stack4"]
    res = run_batch(spec, tmp_path / "samples", workers=2)
    df = res.table.set_index("job")
    assert (df["status"] == "complete").all(), df["reason"].to_dict()
    assert (df["final_e_p_norm"] < 0.01).all() and df["done"].all(), "both missions end done within 1 cm"
    assert df.loc["replay-grasp-stack4", "cmd_diff_max"] < 1e-6, "the recorded commands are recomputed (MCAP)"
    assert (df["pose_rmse_m"] < 0.01).all()
