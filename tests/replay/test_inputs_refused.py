"""What replay refuses up front, in one line: a log without camera images, images over the size limit.

Also the default output folder name of a replay of a dataset folder's ``recording.mcap``.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.errors import InputError, LogError
from uamtool.io.inputs import MAX_PIXELS, read_image
from uamtool.replay.run import default_out, replay
from uamtool.sim.run import simulate
from uamtool.sim.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
DATASET = REPO / "datasets" / "grasp-stack4"


def test_an_ideal_vision_run_names_no_camera_topic_and_its_replay_says_what_to_do(tmp_path: Path) -> None:
    sc = load_scenario("grasp").with_overrides({"duration": 0.5})
    [(run, _)] = simulate(sc, ["4"], tmp_path / "ideal", vision="ideal")
    topics = (run / "topics.toml").read_text()
    assert "[camera]" not in topics and "/uam/camera/image_raw" not in topics
    assert "simulate --vision rendered" in topics
    with pytest.raises(LogError) as err:
        replay(run, tmp_path / "out")
    text = str(err.value)
    assert "\n" not in text and "holds no camera images" in text and "`uamtool simulate --vision rendered`" in text
    res = CliRunner().invoke(app, ["-q", "replay", str(run), "--out", str(tmp_path / "cli")])
    assert res.exit_code == 2 and res.output.count("\n") == 1 and "simulate --vision rendered" in res.output
    assert not (tmp_path / "out").exists() and not (tmp_path / "cli").exists()


def test_images_over_the_pixel_limit_are_refused_with_the_size_and_the_limit(tmp_path: Path) -> None:
    assert MAX_PIXELS == 4096 * 4096
    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["-q", "replay", str(DATASET), "--end", "0.5", "--max-pixels", "100000",
                                   "--out", str(out)])
    assert res.exit_code == 2 and "Traceback" not in res.output
    line = res.output.strip()
    assert "recording.mcap: /uam/camera/image_raw at log time" in line
    assert "image is 640x480 = 307,200 pixels, more than the limit of 100,000 (pass --max-pixels" in line
    assert json.loads((out / "manifest.json").read_text())["status"] == "failed"  # the folder says why
    ok = CliRunner().invoke(app, ["-q", "replay", str(DATASET), "--end", "0.5", "--max-pixels", "307200",
                                  "--out", str(tmp_path / "ok")])
    assert ok.exit_code == 0, ok.output


def test_image_files_over_the_limit_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "big.png"
    cv2.imwrite(str(path), np.zeros((60, 80), np.uint8))
    assert read_image(path).shape == (60, 80)
    with pytest.raises(InputError, match=r"big\.png: image is 80x60 = 4,800 pixels, more than the limit of 4,799"):
        read_image(path, max_pixels=4799)


def test_the_default_output_folder_of_a_dataset_replay_is_named_after_the_folder() -> None:
    assert default_out(DATASET, now="T") == Path("runs/replay-grasp-stack4-T")
    assert default_out(DATASET / "recording.mcap", now="T") == Path("runs/replay-grasp-stack4-T")
    assert default_out(Path("logs/flight-03.bag"), now="T") == Path("runs/replay-flight-03-T")
