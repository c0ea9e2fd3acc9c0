"""Helpers of the batch tests."""

from __future__ import annotations

from pathlib import Path

#: Flights in the replay batch; the corrupt log comes on top.
N_FLIGHTS = 8


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path
