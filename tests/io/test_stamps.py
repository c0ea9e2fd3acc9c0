"""Trajectories whose stamps go back or repeat a line are refused naming the file and line; ``--sort`` mends them.

The oracle for ``--sort`` is the same trajectory written in order: its statistics must come back exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from synth import T0_NS
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.io.logs import McapRecorder
from uamtool.io.trajectory import read_bag, read_euroc, read_tum
from uamtool.metrics.trajectory import TrajectoryError


def _rows(n: int = 40, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = 1.0 + 0.1 * np.arange(n)
    p = np.c_[np.cos(t), np.sin(t), 0.1 * t] + rng.normal(0, 0.001, (n, 3))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))  # x y z w
    return np.c_[t, p, q]


def _write(path: Path, rows: np.ndarray) -> Path:
    path.write_text("# t x y z qx qy qz qw\n" + "".join(" ".join(f"{v:.9f}" for v in r) + "\n" for r in rows))
    return path


def test_swapped_tum_lines_are_refused_naming_the_file_and_first_offending_line(tmp_path: Path) -> None:
    rows = _rows()
    rows[[10, 11]] = rows[[11, 10]]
    bad = _write(tmp_path / "est.tum", rows)
    with pytest.raises(TrajectoryError) as err:
        read_tum(bad)
    text = str(err.value)
    # line 1 is the header, so row 11 is on line 13
    assert text.startswith(f"{bad}:13: stamp {rows[11, 0]:.9f} goes back from the previous stamp") and "--sort" in text
    res = CliRunner().invoke(app, ["metrics", "ape", str(_write(tmp_path / "gt.tum", _rows())), str(bad)])
    assert res.exit_code == 2 and f"{bad}:13: stamp" in res.output and "Traceback" not in res.output


def test_a_duplicated_line_is_refused_and_sort_drops_it_with_a_warning(tmp_path: Path, caplog) -> None:
    rows = _rows()
    dup = np.insert(rows, 6, rows[5], axis=0)
    bad = _write(tmp_path / "dup.tum", dup)
    with pytest.raises(TrajectoryError, match=r"dup\.tum:8: stamp .* repeats the previous line"):
        read_tum(bad)
    with caplog.at_level("WARNING"):
        fixed = read_tum(bad, sort=True)
    assert "dropped 1 exact duplicate" in caplog.text
    np.testing.assert_array_equal(fixed.stamps, read_tum(_write(tmp_path / "ok.tum", rows)).stamps)


def test_sort_gives_the_statistics_of_the_trajectory_written_in_order(tmp_path: Path) -> None:
    gt = _write(tmp_path / "gt.tum", _rows(seed=1))
    ordered = _write(tmp_path / "ordered.tum", _rows(seed=2))
    shuffled_rows = _rows(seed=2)[np.random.default_rng(3).permutation(40)]
    shuffled = _write(tmp_path / "shuffled.tum", shuffled_rows)
    runner = CliRunner()
    ref = runner.invoke(app, ["metrics", "ape", str(gt), str(ordered), "--json"])
    got = runner.invoke(app, ["metrics", "ape", str(gt), str(shuffled), "--sort", "--json"])
    refused = runner.invoke(app, ["metrics", "ape", str(gt), str(shuffled)])
    assert ref.exit_code == 0 and got.exit_code == 0 and refused.exit_code == 2
    a = json.loads(ref.stdout[ref.stdout.index("{"):])["stats"]
    b = json.loads(got.stdout[got.stdout.index("{"):])["stats"]
    assert a == b


def test_euroc_stamps_going_back_are_refused(tmp_path: Path) -> None:
    rows = _rows()
    lines = ["#timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z"]
    order = list(range(20)) + [21, 20] + list(range(22, 40))
    for i in order:
        t, x, y, z, qx, qy, qz, qw = rows[i]
        lines.append(f"{int(round(t * 1e9))},{x},{y},{z},{qw},{qx},{qy},{qz}")
    path = tmp_path / "data.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(TrajectoryError, match=r"data\.csv:23: stamp .* goes back"):
        read_euroc(path)
    assert len(read_euroc(path, sort=True).stamps) == 40


def test_bag_header_stamps_going_back_name_the_message(tmp_path: Path) -> None:
    path = tmp_path / "poses.mcap"
    with McapRecorder(path) as rec:
        for i in range(10):
            stamp = T0_NS + (i if i != 5 else 3) * 10_000_000  # message 6 is stamped before message 5
            rec.pose(T0_NS + i * 10_000_000, np.eye(4), topic="/est", stamp_ns=stamp)
    with pytest.raises(TrajectoryError, match=r"poses\.mcap: /est message 6 \(log time 1\.050000 s\): stamp .* goes "
                                              r"back"):
        read_bag(path, "/est")
    # sorted, message 6 (stamp 1.03 s, identity pose) is an exact duplicate of message 4 and is dropped
    np.testing.assert_allclose(read_bag(path, "/est", sort=True).stamps, [1.0, 1.01, 1.02, 1.03, 1.04, 1.06, 1.07,
                                                                          1.08, 1.09])
    assert len(read_bag(path, "/est", time_source="log").stamps) == 10  # receive times are in order
