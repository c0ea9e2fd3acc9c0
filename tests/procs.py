"""Child processes of a test's subprocess, from /proc (the parallel replay and simulate tests)."""

from __future__ import annotations

from pathlib import Path


def children(pid: int, *, spawned_only: bool = False) -> set[int]:
    """The live processes whose parent is ``pid``; ``spawned_only``: multiprocessing's spawned workers
    (not its resource tracker, which lives as long as its parent)."""
    kids = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid and fields[0] != "Z" and (not spawned_only or b"spawn_main" in cmdline):
            kids.add(int(stat.parent.name))
    return kids


def alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (not a zombie)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
