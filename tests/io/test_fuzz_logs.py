"""Fuzzing the shipped recordings: truncated and byte-flipped MCAP and ROS 1 bag, through ``info`` and ``replay``.

Hypothesis cuts ``datasets/grasp-stack4/recording.mcap`` and ``datasets/plug-stack4/recording.bag`` at random
offsets and flips random bytes, then runs ``uamtool info`` and ``uamtool replay`` in-process. Whatever the
damage: never a traceback, exit status 0 (intact), 2 (refused, one line) or 3 (salvaged: read up to the
damage), no hidden or partial file left beside the output; and the frames salvaged from a truncated log never
decrease as the cut moves later (a longer prefix holds every frame of a shorter one).
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.io.logs import load_topic_map, open_log

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
LOGS = {"mcap": REPO / "datasets" / "grasp-stack4" / "recording.mcap",
        "bag": REPO / "datasets" / "plug-stack4" / "recording.bag"}
DATA = {k: p.read_bytes() for k, p in LOGS.items()}
#: Replays stop at this log time (s): enough frames to exercise the pipeline, short enough for many examples.
END_S = "1.5"

FUZZ = settings(max_examples=12, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _case(tmp_path: Path, kind: str, data: bytes, tag: str) -> Path:
    """The damaged log in a fresh folder with the dataset's topic map beside it."""
    folder = tmp_path / f"{kind}-{tag}"
    folder.mkdir()
    log = folder / LOGS[kind].name
    log.write_bytes(data)
    (folder / "topics.toml").write_bytes((LOGS[kind].parent / "topics.toml").read_bytes())
    return log


def _check_cli(log: Path, out: Path) -> None:
    runner = CliRunner()
    for args in (["info", str(log)], ["-q", "replay", str(log), "--end", END_S, "--out", str(out)]):
        res = runner.invoke(app, args)
        assert res.exception is None or isinstance(res.exception, SystemExit), (args, res.exception, res.output)
        assert res.exit_code in (0, 2, 3), (args, res.exit_code, res.output)
        assert "Traceback" not in res.output, res.output
        errors = [ln for ln in res.output.splitlines() if ln.startswith("uamtool: error: ")]
        assert len(errors) <= 1 and all(str(log) in e for e in errors), res.output
        assert not any(t in res.output for t in ("('", "',)", "Error:", "Exception")), res.output  # no tuple/bare error
    hidden = [p.name for p in log.parent.parent.rglob("*") if p.name.startswith(".")]
    assert hidden == [], hidden
    if out.exists():
        status = json.loads((out / "manifest.json").read_text())["status"]
        assert status in ("complete", "incomplete", "failed")


def _frames(log: Path) -> int:
    """Camera frames salvaged from ``log`` (0 when it cannot be opened at all)."""
    from uamtool.errors import LogError

    try:
        with open_log(log, load_topic_map(log.parent / "topics.toml"), end=float(END_S) * 4) as src:
            return sum(1 for _ in src.frames(decode=False))
    except LogError:
        return 0


@pytest.mark.parametrize("kind", sorted(LOGS))
@FUZZ
@given(data=st.data())
def test_truncated_logs_are_salvaged_and_more_bytes_never_give_fewer_frames(tmp_path: Path, kind: str,
                                                                            data: st.DataObject) -> None:
    n = len(DATA[kind])
    a = data.draw(st.integers(min_value=0, max_value=n - 1), label="cut")
    b = data.draw(st.integers(min_value=a, max_value=n), label="later cut")
    with tempfile.TemporaryDirectory(dir=tmp_path) as d:
        root = Path(d)
        short = _case(root, kind, DATA[kind][:a], "short")
        _check_cli(short, root / "runs" / "short")
        longer = _case(root, kind, DATA[kind][:b], "longer")
        assert _frames(short) <= _frames(longer)


@pytest.mark.parametrize("kind", sorted(LOGS))
@FUZZ
@given(data=st.data())
def test_byte_flipped_logs_never_raise_a_traceback(tmp_path: Path, kind: str, data: st.DataObject) -> None:
    buf = bytearray(DATA[kind])
    flips = data.draw(st.lists(st.tuples(st.integers(0, len(buf) - 1), st.integers(1, 255)), min_size=1,
                               max_size=8), label="flips")
    for at, mask in flips:
        buf[at] ^= mask
    with tempfile.TemporaryDirectory(dir=tmp_path) as d:
        log = _case(Path(d), kind, bytes(buf), "flipped")
        _check_cli(log, Path(d) / "runs" / "flipped")
