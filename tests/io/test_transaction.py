"""Output folders as transactions (uamtool.io.rundir.transaction): hidden sibling, rename, lock, no silent reuse."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from uamtool.errors import InputError, Interrupted
from uamtool.io.rundir import RunWriter, output_folder, plain_name


def _hidden(root: Path) -> list[str]:
    return sorted(p.name for p in root.rglob("*") if p.name.startswith("."))


def _write_run(target: Path, marker: str, *, overwrite: bool = False) -> None:
    with output_folder(target, kind="replay", overwrite=overwrite) as work:
        assert work.path != target and work.path.parent == target.parent and work.path.name.startswith(".")
        with RunWriter(work.path, kind="replay", name=work.name, extra={"marker": marker}, strict=False) as run:
            run.add_row({"t": 0.0})
            old = target / "manifest.json"
            assert not old.exists() or json.loads(old.read_text())["marker"] != marker  # the new one is not there yet


def test_the_folder_appears_whole_under_its_final_name_and_nothing_hidden_is_left(tmp_path: Path) -> None:
    target = tmp_path / "runs" / "x"
    _write_run(target, "first")
    m = json.loads((target / "manifest.json").read_text())
    assert m["status"] == "complete" and m["name"] == "x" and m["marker"] == "first"
    assert _hidden(tmp_path) == []


def test_a_folder_holding_a_run_is_refused_unless_overwrite_which_replaces_it(tmp_path: Path) -> None:
    target = tmp_path / "x"
    _write_run(target, "first")
    with pytest.raises(InputError) as err:
        _write_run(target, "second")
    text = str(err.value)
    assert text.startswith(f"{target} holds a complete replay run (20") and text.endswith(
        "pass --overwrite to replace it")
    assert json.loads((target / "manifest.json").read_text())["marker"] == "first"  # untouched
    _write_run(target, "second", overwrite=True)
    assert json.loads((target / "manifest.json").read_text())["marker"] == "second"
    assert _hidden(tmp_path) == []


def test_a_folder_of_foreign_files_is_never_written_nor_deleted_even_with_overwrite(tmp_path: Path) -> None:
    target = tmp_path / "x"
    target.mkdir()
    (target / "notes.txt").write_text("mine")
    for overwrite in (False, True):
        with pytest.raises(InputError, match="files that are not a uamtool run .*notes.txt"):
            _write_run(target, "run", overwrite=overwrite)
    assert (target / "notes.txt").read_text() == "mine" and sorted(p.name for p in target.iterdir()) == ["notes.txt"]


def test_an_empty_folder_is_used_and_an_error_before_any_write_leaves_nothing(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    _write_run(tmp_path / "empty", "run")
    assert (tmp_path / "empty" / "manifest.json").is_file()
    with pytest.raises(RuntimeError), output_folder(tmp_path / "never", kind="replay"):
        raise RuntimeError("before the run started")
    assert not (tmp_path / "never").exists() and _hidden(tmp_path) == []


def test_an_interrupted_run_gets_its_final_name_with_status_and_reason(tmp_path: Path) -> None:
    target = tmp_path / "x"
    with pytest.raises(KeyboardInterrupt), output_folder(target, kind="simulate") as work, \
            RunWriter(work.path, kind="simulate", name=work.name, strict=False) as run:
        run.add_row({"t": 0.04})
        run.add_row({"t": 0.08})
        raise Interrupted(2, "at simulated time 0.080 s")
    m = json.loads((target / "manifest.json").read_text())
    assert m["status"] == "interrupted" and m["reason"].startswith("interrupted by SIGINT at simulated time 0.080 s")
    assert m["t_last"] == 0.08 and (target / "timeseries.parquet").is_file() and _hidden(tmp_path) == []


@pytest.mark.slow  # a rendered closed-loop run
def test_two_concurrent_writers_of_one_folder_give_one_success_and_one_refusal(tmp_path: Path) -> None:
    """Two ``simulate`` processes on one ``--out``, the second started while the first writes: the lock refuses
    it (exit 2, naming the folder and the writer); the first one's run is whole."""
    out = tmp_path / "runs" / "x"
    cmd = [sys.executable, "-m", "uamtool", "-q", "simulate", "--vision", "rendered", "--stack", "4",
           "--duration", "12", "--out", str(out)]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(out.parent.glob(".x.partial-*")) and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert first.poll() is None, first.communicate()
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    _, err1 = first.communicate(timeout=300)
    assert first.returncode == 0, err1
    assert second.returncode == 2 and "Traceback" not in second.stderr
    assert second.stderr.strip() == (f"uamtool: error: {out}: another uamtool process (pid {first.pid}) is writing "
                                     "this folder; wait for it to finish or choose another --out")
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
    assert _hidden(tmp_path) == []


def test_the_lock_is_free_again_after_a_writer_finishes(tmp_path: Path) -> None:
    t0 = time.perf_counter()
    _write_run(tmp_path / "x", "a")
    _write_run(tmp_path / "x", "b", overwrite=True)
    assert time.perf_counter() - t0 < 10 and not (tmp_path / ".x.lock").exists()


@pytest.mark.parametrize("name", ["../../x", "a/b", "/abs", "..", ".", "", ".hidden", "a\\b"])
def test_names_from_files_must_be_plain(name: str) -> None:
    with pytest.raises(InputError, match="is not a plain name"):
        plain_name(name, "batch.toml: name")


def test_plain_names_pass() -> None:
    assert plain_name("grasp-seed=3", "x") == "grasp-seed=3"


def test_a_run_stopped_early_is_read_with_a_warning_a_failed_one_is_refused(tmp_path: Path) -> None:
    from uamtool.io.rundir import RunDirError, load_run

    for status, exc in (("interrupted", Interrupted(15, "at log time 0.080 s")), ("failed", RuntimeError("boom"))):
        target = tmp_path / status
        with pytest.raises((KeyboardInterrupt, RuntimeError)), output_folder(target, kind="replay") as work, \
                RunWriter(work.path, kind="replay", name=work.name, strict=False) as run:
            run.add_row({"t": 0.04})
            run.add_row({"t": 0.08})
            raise exc
    run = load_run(tmp_path / "interrupted")
    assert len(run.timeseries) == 2 and run.warnings[0].startswith("the run is interrupted (interrupted by SIGTERM")
    with pytest.raises(RunDirError, match="the run failed"):
        load_run(tmp_path / "failed")
