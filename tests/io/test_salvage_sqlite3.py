"""Damaged ROS 2 sqlite3 bags are salvaged up to the damage, as MCAP and ROS 1 bags are.

A small synthetic recording is converted to a ROS 2 bag folder with sqlite3 storage (``convert_log``), then
its ``.db3`` is cut at several offsets or has a page in the middle overwritten. The oracle for what is
salvaged is ``rosbags``' own reader on the intact copy: every salvaged message is one of the intact log's
messages (same topic, log time and bytes), a longer prefix never gives fewer messages, and the CLI never
shows a traceback: exit status 0 (intact), 2 (refused, one line naming the file) or 3 (salvaged, one line
naming the file, the time and the number of messages readable).
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import struct
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from synth import write_synthetic
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.errors import LogError
from uamtool.io.logs import convert_log, open_log, open_reader
from uamtool.io.logs.reader import read_messages


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[tuple[str, int, bytes]]]:
    """A 2 s ROS 2 sqlite3 bag folder and its messages ``(topic, log_ns, raw)`` as ``rosbags`` reads them."""
    root = tmp_path_factory.mktemp("sqlite3")
    src = root / "recording.mcap"
    write_synthetic(src, 2.0, width=160, height=120)
    folder = convert_log(src, root / "bag", "sqlite3")
    with AnyReader([folder], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        msgs = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    return folder, msgs


def _damaged(bag: Path, tmp_path: Path, tag: str) -> tuple[Path, Path]:
    """A copy of the bag folder and its ``.db3`` to damage."""
    folder = tmp_path / tag
    shutil.copytree(bag, folder)
    [db] = sorted(folder.glob("*.db3"))
    return folder, db


def _page_size(db: Path) -> int:
    (size,) = struct.unpack_from(">H", db.read_bytes()[:100], 16)
    return 65536 if size == 1 else size


def _salvaged(log: Path) -> list[tuple[str, int, bytes]]:
    """``(topic, log_ns, raw)`` of every message read from ``log`` ([] when it is refused)."""
    try:
        reader = open_reader(log)
    except LogError:
        return []
    try:
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    finally:
        reader.close()


def _cli(log: Path, out: Path) -> tuple[int, int, str]:
    """Exit status of ``info`` and ``replay`` on ``log``, and the replay's error line ("" when none)."""
    runner = CliRunner()
    codes = []
    error = ""
    for args in (["info", str(log)], ["-q", "replay", str(log), "--out", str(out)]):
        res = runner.invoke(app, args)
        assert res.exception is None or isinstance(res.exception, SystemExit), (args, res.exception, res.output)
        assert res.exit_code in (0, 2, 3), (args, res.exit_code, res.output)
        assert "Traceback" not in res.output and "Error:" not in res.output, res.output
        errors = [ln for ln in res.output.splitlines() if ln.startswith("uamtool: error: ")]
        assert len(errors) <= 1 and all(str(log) in e for e in errors), res.output
        codes.append(res.exit_code)
        error = errors[0] if errors else ""
    return codes[0], codes[1], error


def test_truncated_sqlite3_bag_is_read_up_to_the_damage(bag: tuple[Path, list], tmp_path: Path) -> None:
    folder, full = bag
    with open_log(folder) as src:
        frames_full = sum(1 for _ in src.frames())
    bad, db = _damaged(folder, tmp_path, "half")
    db.write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    with open_log(bad) as src:
        frames = sum(1 for _ in src.frames())
        assert src.damage is not None, "the damage must be reported"
        text = src.damage.text()
    assert 0 < frames < frames_full
    assert "\n" not in text and text.startswith(f"{db}: truncated at byte ") and "messages readable" in text
    assert "(log time 1." in text  # the recording starts at T0 = 1 s
    got = _salvaged(bad)
    assert 0 < len(got) < len(full) and set(got) <= set(full)  # only messages of the intact log
    assert f": {len(got):,} messages readable" in text
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)
    # decoded with the same typestore as the intact log: every salvaged message decodes
    reader = open_reader(bad)
    try:
        topics = {c.topic for c in reader.connections}
        assert sum(1 for _ in read_messages(reader, topics, bad)) == len(got)
    finally:
        reader.close()
    # the bare .db3 is salvaged the same way
    assert _salvaged(db) == got


def test_more_bytes_never_give_fewer_messages_and_the_cli_never_raises(bag: tuple[Path, list],
                                                                       tmp_path: Path) -> None:
    folder, full = bag
    size = next(folder.glob("*.db3")).stat().st_size
    page = _page_size(next(folder.glob("*.db3")))
    cuts = sorted({50, 2 * page, 5 * page + 17, *(int(size * f) for f in (0.2, 0.45, 0.7, 0.95))})
    counts = []
    for cut in cuts:
        bad, db = _damaged(folder, tmp_path, f"cut{cut}")
        db.write_bytes(db.read_bytes()[:cut])
        got = _salvaged(bad)
        assert set(got) <= set(full)
        counts.append(len(got))
        if cut not in (cuts[0], cuts[len(cuts) // 2], cuts[-1]):
            continue  # the CLI on three of the cuts: refused, about half, nearly all
        info, replay, error = _cli(bad, tmp_path / f"out{cut}")
        if got:
            assert info == 3 and replay == 3, (cut, info, replay, error)
            assert f"{db}: truncated at byte " in error and "messages readable" in error
            manifest = json.loads((tmp_path / f"out{cut}" / "manifest.json").read_text())
            assert manifest["status"] == "incomplete"
        else:
            assert info == 2 and replay == 2, (cut, info, replay, error)
    assert counts == sorted(counts), list(zip(cuts, counts))
    assert counts[0] == 0 and counts[-1] > len(full) // 2


@pytest.mark.parametrize("fill", ["ff", "random"])
def test_a_damaged_page_in_the_middle_keeps_the_messages_before_it(bag: tuple[Path, list], tmp_path: Path,
                                                                   fill: str) -> None:
    folder, full = bag
    bad, db = _damaged(folder, tmp_path, fill)
    page = _page_size(db)
    data = bytearray(db.read_bytes())
    at = (len(data) // page // 2) * page
    junk = b"\xff" * page if fill == "ff" else np.random.default_rng(7).integers(0, 256, page, np.uint8).tobytes()
    data[at:at + page] = junk
    db.write_bytes(bytes(data))
    got = _salvaged(bad)
    assert set(got) <= set(full)
    info, replay, error = _cli(bad, tmp_path / "out")
    if fill == "ff":  # a page of 0xff is no valid b-tree or overflow page: always found
        assert 0 < len(got) < len(full)
        assert info == 3 and replay == 3 and str(bad) in error and "messages readable" in error
        manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
        assert manifest["status"] == "incomplete" and "messages readable" in manifest["reason"]


def test_a_sqlite_file_that_is_no_bag_is_refused_in_one_line(tmp_path: Path) -> None:
    db = tmp_path / "other.db3"
    with sqlite3.connect(db) as con:
        con.execute("CREATE TABLE t (x INTEGER)")
    con.close()
    with pytest.raises(LogError) as err:
        open_reader(db)
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"{db}: cannot read log: ")
