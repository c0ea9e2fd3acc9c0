"""Every configuration file the project ships or documents loads through the strict reader: a key in
one of them that nobody reads would be refused, so none is silently ignored."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from uamtool.batch import load_batch, load_thresholds
from uamtool.io.logs import load_topic_map
from uamtool.model.description import load_description
from uamtool.sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
DOC_BLOCKS = [(md.name, i, block) for md in sorted((ROOT / "docs").glob("*.md"))
              for i, block in enumerate(re.findall(r"```toml\n(.*?)```", md.read_text(encoding="utf-8"), re.S))]


@pytest.mark.parametrize("path", sorted((ROOT / "uamtool/model/vehicles").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_vehicles_load(path):
    assert load_description(path).arm.dof == 6


@pytest.mark.parametrize("path", sorted((ROOT / "uamtool/sim/scenarios").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_scenarios_load(path):
    sc = load_scenario(path)
    assert sc.stacks and all(sc.controller_config(s) for s in sc.stacks)


@pytest.mark.parametrize("path", sorted(ROOT.glob("datasets/*/topics.toml")), ids=lambda p: p.parent.name)
def test_shipped_topic_maps_load(path):
    assert load_topic_map(path).control["config"]


def _touch(folder: Path, *names: str) -> None:
    for name in names:
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(b"")


def test_the_ci_example_files_load(tmp_path):
    assert load_thresholds(ROOT / "docs/ci/thresholds.toml")
    _touch(tmp_path, "logs/calib/a.mcap", "calibration/extrinsics.yaml", "calibration/plate.toml",
           "logs/calib/topics.toml")
    (tmp_path / "ci").mkdir()
    batch = tmp_path / "ci" / "calibration.toml"
    batch.write_text((ROOT / "docs/ci/calibration.toml").read_text())
    spec = load_batch(batch)
    assert [j.kind for j in spec.jobs] == ["calib_check"] and spec.jobs[0].params["tolerance"]["rot_deg"] == 1.0


@pytest.mark.parametrize(("page", "index", "text"), DOC_BLOCKS, ids=[f"{p}-{i}" for p, i, _ in DOC_BLOCKS])
def test_the_toml_examples_of_the_docs_load(tmp_path, page, index, text):
    path = tmp_path / "example.toml"
    path.write_text(text)
    if "[[" in text:  # a batch file: the files its globs and paths name
        _touch(tmp_path, "flights/a.mcap", "old/b.bag", "runs/grasp-1/recording.mcap", "calib/c.mcap",
               "extrinsics.yaml", "plate.toml", "topics.toml")
        assert load_batch(path).jobs
    elif "[camera]" in text:
        assert load_topic_map(path).camera.image
    else:
        assert load_thresholds(path)
