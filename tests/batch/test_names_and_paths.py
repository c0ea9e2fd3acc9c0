"""Names from a batch file never become paths outside their root; a batch deletes only folders it wrote.

Path traversal in the batch name and in job names is refused (exit 2) before anything is written; a foreign
file or folder placed in the output root survives a batch; two batches on one folder: one runs, one is refused.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from uamtool.batch import load_batch, run_batch
from uamtool.batch.job import job_dir
from uamtool.cli.app import app
from uamtool.errors import InputError

from .helpers import write

SIM = """
[[simulate]]
name = "{job}"
scenario = "grasp"
stack = "4"
vision = "ideal"
record = false
[simulate.set]
duration = {duration}
[simulate.sweep]
seed = "range(2)"
"""


@pytest.mark.parametrize("top", ['name = "../../x"\n', 'name = "/tmp/abs"\n', 'name = "a/b"\n', 'name = ".."\n'])
def test_a_batch_name_that_is_a_path_is_refused_before_anything_is_written(tmp_path: Path, top: str) -> None:
    path = write(tmp_path / "b.toml", top + SIM.format(job="seeds", duration=0.2))
    res = CliRunner().invoke(app, ["-q", "batch", str(path)], catch_exceptions=False)
    assert res.exit_code == 2 and "is not a plain name" in res.output and "b.toml: name" in res.output
    assert not (tmp_path / "x").exists() and not Path("/tmp/abs").exists()


@pytest.mark.parametrize("job", ["../evil", "a/b", "..", ".hidden"])
def test_a_job_name_that_is_a_path_is_refused(tmp_path: Path, job: str) -> None:
    path = write(tmp_path / "b.toml", SIM.format(job=job, duration=0.2))
    with pytest.raises(InputError, match=r"simulate\[0\]\.name: .* is not a plain name"):
        load_batch(path)


@pytest.mark.slow
def test_foreign_files_in_the_output_root_survive_and_block_only_their_own_job(tmp_path: Path) -> None:
    spec = load_batch(write(tmp_path / "b.toml", SIM.format(job="seeds", duration=0.2)))
    out = tmp_path / "out"
    run_batch(spec, out, workers=1)  # a first, complete run
    mine = job_dir(out, spec.jobs[0].id)
    (out / "notes.txt").write_text("keep me")
    (out / "jobs" / "mine").mkdir()
    (out / "jobs" / "mine" / "data.bin").write_bytes(b"\x00\x01")
    foreign = job_dir(out, spec.jobs[1].id)
    for p in foreign.iterdir():  # replace the second job's folder by one the batch did not write
        if p.is_file():
            p.unlink()
        else:
            shutil.rmtree(p)
    (foreign / "thesis.tex").write_text("not yours")
    res = run_batch(spec, out, workers=1, force=True)
    assert (out / "notes.txt").read_text() == "keep me"
    assert (out / "jobs" / "mine" / "data.bin").read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in foreign.iterdir()) == ["thesis.tex"]  # left alone, job failed saying why
    bad = res.results[spec.jobs[1].id]
    assert bad["status"] == "failed" and "was not written by a uamtool batch" in bad["reason"]
    assert res.results[spec.jobs[0].id]["status"] == "complete"
    assert json.loads((mine / "manifest.json").read_text())["status"] == "complete"
    assert not [p.name for p in out.rglob("*") if p.name.startswith(".")]


@pytest.mark.slow
def test_two_batches_on_one_folder_one_runs_and_one_is_refused(tmp_path: Path) -> None:
    path = write(tmp_path / "b.toml", SIM.format(job="seeds", duration=3.0))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "uamtool", "-q", "batch", str(path), "--out", str(out), "--workers", "1"]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "batch.json").exists() and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert second.returncode == 2 and "another uamtool process" in second.stderr and "Traceback" not in second.stderr
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
