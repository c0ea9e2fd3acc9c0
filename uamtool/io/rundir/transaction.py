"""Output folders as transactions: written under a hidden sibling, renamed at the end, never silently reused.

Every writer of an output folder (simulate, replay, batch jobs, calibration and report ``--out``)
goes through :func:`output_folder`::

    with output_folder("runs/x", kind="replay", overwrite=False) as work:
        ...                              # write everything under work.path (runs/.x.partial-<pid>)
    # runs/x now holds it: on success, and also after an exception or a signal (the run's
    # manifest then says "failed" or "interrupted"); nothing hidden is left behind

* **Refused reuse.** A target that already holds a run (a ``manifest.json``) is refused with
  :class:`~uamtool.errors.InputError` (exit 2), ``runs/x holds a complete simulate run
  (2026-...); pass --overwrite to replace it``, unless ``overwrite``; then the old folder is
  replaced only once the new one is written (two renames, the old one deleted after). A folder
  holding anything else (files that are not a run) is always refused: uamtool deletes only what
  it wrote. An empty folder is used.
* **One writer.** ``fcntl.flock`` on ``.<name>.lock`` beside the target, taken without waiting:
  a second process writing the same folder is refused (exit 2) while the first runs. The lock
  file is removed when released.
* **Nothing hidden left.** A block that fails before writing anything leaves no folder at all;
  stale ``.<name>.partial-*`` folders of a killed process are removed when the lock is taken.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from uamtool.errors import InputError
from uamtool.io.stop import shield

__all__ = ["FolderLock", "OutputFolder", "describe_existing", "output_folder", "plain_name"]


def plain_name(name: str, what: str) -> str:
    """``name`` if it is a plain file name (no separator, not ``.``/``..``, not absolute, not hidden).

    Raises:
        InputError: otherwise, naming ``what`` it is (e.g. ``"batch.toml: name"``).
    """
    text = str(name)
    bad = (not text or text in (".", "..") or "/" in text or "\\" in text or "\0" in text or text.startswith(".")
           or os.path.isabs(text))
    if bad:
        raise InputError(f"{what}: {text!r} is not a plain name (no '/', '\\', '..' or leading '.'; "
                         "it names a folder inside the output root)")
    return text


def _manifest(folder: Path) -> dict[str, Any] | None:
    try:
        doc = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def describe_existing(folder: Path) -> str | None:
    """What ``folder`` holds, as the refusal says it (``"a complete simulate run (2026-...)"``), or None when
    it is missing or empty."""
    if not folder.exists():
        return None
    if not folder.is_dir():
        return "a file, not a folder"
    if not any(folder.iterdir()):
        return None
    doc = _manifest(folder)
    if doc is None:
        if (folder / "manifest.json").exists():
            return "a run with an unreadable manifest.json"
        names = sorted(p.name for p in folder.iterdir())
        return f"files that are not a uamtool run ({', '.join(names[:3])}{', ...' if len(names) > 3 else ''})"
    when = doc.get("start") or doc.get("end")
    return (f"{'an' if str(doc.get('status', '')).startswith(('i', 'a', 'e')) else 'a'} "
            f"{doc.get('status', 'unknown')} {doc.get('kind', 'uamtool')} run" + (f" ({when})" if when else ""))


class FolderLock:
    """An exclusive, non-blocking ``fcntl.flock`` on ``<parent>/.<name>.lock`` (see the module docstring)."""

    def __init__(self, target: Path) -> None:
        self.target = target
        self.path = target.parent / f".{target.name}.lock"
        self._file: IO[str] | None = None

    def acquire(self) -> None:
        """Take the lock, or raise :class:`InputError` naming the process that holds it."""
        self.target.parent.mkdir(parents=True, exist_ok=True)
        while True:
            f = open(self.path, "a+", encoding="utf-8")  # noqa: SIM115 - held until release()
            try:
                fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                f.seek(0)
                holder = f.read().strip() or "?"
                f.close()
                if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise InputError(f"{self.target}: another uamtool process (pid {holder}) is writing this folder; "
                                     "wait for it to finish or choose another --out") from None
                raise InputError(f"{self.path}: cannot lock the output folder ({exc.strerror})") from None
            try:
                same = os.fstat(f.fileno()).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:  # not a lock file its previous holder removed between our open and flock
                break
            f.close()
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        self._file = f

    def release(self) -> None:
        """Remove the lock file and drop the lock (idempotent)."""
        if self._file is None:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        self._file.close()
        self._file = None

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.release()


@dataclass
class OutputFolder:
    """An output folder being written: ``path`` (the hidden sibling) becomes ``target`` at the end."""

    target: Path
    path: Path
    kind: str

    @property
    def name(self) -> str:
        """The final folder name (what a manifest records)."""
        return self.target.name


def _check_target(target: Path, overwrite: bool, marker: str | None = None) -> None:
    if target.exists() and not target.is_dir():
        raise InputError(f"{target}: exists and is not a folder; choose another --out")
    held = describe_existing(target)
    if held is None:
        return
    if marker is not None and (target / marker).is_file() and not (target / "manifest.json").exists():
        held = f"an earlier output ({marker})"
    elif _manifest(target) is None and not (target / "manifest.json").exists():
        raise InputError(f"{target} holds {held}; uamtool writes only into a new, an empty or a run folder: "
                         "choose another --out")
    if not overwrite:
        raise InputError(f"{target} holds {held}; pass --overwrite to replace it")


def _finish(work: OutputFolder) -> None:
    """Move ``work.path`` to ``work.target`` (replacing the old folder only now)."""
    target, partial = work.target, work.path
    old: Path | None = None
    if target.exists():
        if target.is_dir() and not any(target.iterdir()):
            target.rmdir()
        else:
            old = target.parent / f".{target.name}.old-{os.getpid()}"
            os.replace(target, old)
    os.replace(partial, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


class _Transaction:
    def __init__(self, target: Path, kind: str, overwrite: bool, marker: str | None = None) -> None:
        self.target, self.kind, self.overwrite, self.marker = target, kind, overwrite, marker
        self.lock = FolderLock(target)

    def __enter__(self) -> OutputFolder:
        self.lock.acquire()
        try:
            _check_target(self.target, self.overwrite, self.marker)
            parent = self.target.parent
            for stale in parent.glob(f".{self.target.name}.partial-*"):
                shutil.rmtree(stale, ignore_errors=True)  # a killed writer's (we hold the lock)
            partial = parent / f".{self.target.name}.partial-{os.getpid()}"
            partial.mkdir()
        except BaseException:
            self.lock.release()
            raise
        self.work = OutputFolder(self.target, partial, self.kind)
        return self.work

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        with shield():  # a second signal must not leave the folder half renamed
            try:
                partial = self.work.path
                if exc_type is not None and partial.is_dir() and not any(partial.iterdir()):
                    partial.rmdir()  # failed before writing anything: no folder at all
                elif partial.is_dir():
                    _finish(self.work)
            finally:
                self.lock.release()


def output_folder(target: str | Path, *, kind: str, overwrite: bool = False,
                  marker: str | None = None) -> contextlib.AbstractContextManager[OutputFolder]:
    """Write the output folder ``target`` as a transaction (see the module docstring).

    Args:
        target: the final folder.
        kind: what writes it (``"simulate"``, ``"replay"``, ``"report"``...), for messages.
        overwrite: replace a folder that already holds a run.
        marker: a file that marks a folder without a manifest as an earlier output of this
            writer (``"report.html"`` for a report ``--out``): such a folder is treated as a run
            (refused, or replaced with ``overwrite``) instead of as foreign files.

    Raises:
        InputError: the target holds a run (and not ``overwrite``), holds other files, is a file,
            or another process is writing it.
    """
    return _Transaction(Path(target), kind, overwrite, marker)
