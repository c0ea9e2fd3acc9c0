"""``report`` reads a ``--stack all`` folder by any path: relative, absolute, trailing slash, several, mixed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uamtool.io.rundir import RunWriter, expand_runs, write_group_manifest


def _group(root: Path, given_as: str) -> None:
    """A --stack all folder whose runs were handed to the writer as ``given_as`` paths."""
    for i in (1, 2):
        with RunWriter(root / f"stack-{i}", kind="simulate", strict=False) as run:
            run.add_row({"t": 0.0})
    runs = {"relative": [f"stack-{i}" for i in (1, 2)], "cwd": [root / f"stack-{i}" for i in (1, 2)],
            "absolute": [(root / f"stack-{i}").resolve() for i in (1, 2)]}[given_as]
    write_group_manifest(root, runs, kind="simulate")


@pytest.mark.parametrize("given_as", ["relative", "cwd", "absolute"])
def test_the_group_manifest_lists_its_runs_relative_to_itself(tmp_path: Path, monkeypatch, given_as: str) -> None:
    monkeypatch.chdir(tmp_path)
    _group(Path("runs") / "grasp-x", given_as)
    doc = json.loads((tmp_path / "runs" / "grasp-x" / "manifest.json").read_text())
    assert [r["path"] for r in doc["runs"]] == ["stack-1", "stack-2"]


def test_any_path_to_a_group_expands_to_its_runs(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    _group(Path("runs") / "grasp-x", "cwd")
    _group(Path("runs") / "grasp-y", "relative")
    want = [Path("runs/grasp-x/stack-1").resolve(), Path("runs/grasp-x/stack-2").resolve()]
    for given in ("runs/grasp-x", "runs/grasp-x/", str(tmp_path / "runs" / "grasp-x") + "/", "./runs/grasp-x"):
        got = expand_runs([given])
        assert [p.resolve() for p, _ in got] == want and [lab for _, lab in got] == ["stack-1", "stack-2"]
    both = expand_runs(["runs/grasp-x/", "runs/grasp-y", "runs/grasp-y/stack-2"])
    assert [lab for _, lab in both] == ["grasp-x/stack-1", "grasp-x/stack-2", "grasp-y/stack-1", "grasp-y/stack-2",
                                        "stack-2"]
    assert all(p.is_dir() for p, _ in both)


def test_a_manifest_written_with_working_directory_paths_is_still_read(tmp_path: Path, monkeypatch) -> None:
    """Manifests of earlier versions hold ``runs/grasp-x/stack-1`` (the writer's working-directory path)."""
    monkeypatch.chdir(tmp_path)
    _group(Path("runs") / "grasp-x", "relative")
    mp = tmp_path / "runs" / "grasp-x" / "manifest.json"
    doc = json.loads(mp.read_text())
    doc["runs"] = [{"path": f"runs/grasp-x/stack-{i}", "status": "complete"} for i in (1, 2)]
    mp.write_text(json.dumps(doc))
    monkeypatch.chdir(tmp_path / "runs")
    got = expand_runs(["grasp-x/"])
    assert [p for p, _ in got] == [Path("grasp-x/stack-1"), Path("grasp-x/stack-2")]
