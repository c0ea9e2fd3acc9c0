"""Reading run directories (docs/design.md "Run directory") for reports, metrics and Rerun.

A run directory holds ``manifest.json`` (``"status": "complete"`` once whole),
``timeseries.parquet``, optionally ``timing.parquet`` and ``poses/{estimate,groundtruth}.tum``.
A multi-run folder (``simulate --stack all``) has a top ``manifest.json`` whose ``runs`` list
names the sub-directories (``[{"path": "stack-1", "status": ...}, ...]``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from uamtool.errors import InputError
from uamtool.io.trajectory import read_tum
from uamtool.metrics.trajectory import Trajectory
from uamtool.model.description import load_description

__all__ = ["RunData", "RunDirError", "expand_runs", "find_config", "load_run", "read_manifest"]

#: The timeseries columns the report needs (the rest of docs/design.md's list is optional here).
NEEDED_COLUMNS = ("t",)


class RunDirError(InputError):
    """A run directory is missing, incomplete, failed or malformed."""


@dataclass
class RunData:
    """One run, read from its directory."""

    path: Path
    label: str
    manifest: dict[str, Any]
    timeseries: pd.DataFrame
    timing: pd.DataFrame | None = None
    estimate: Trajectory | None = None
    groundtruth: Trajectory | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def stack(self) -> str:
        ts = self.timeseries
        if "stack" in ts.columns and len(ts):
            return str(ts["stack"].iloc[0])
        cfg = self.manifest.get("config") or {}
        return str(cfg.get("stack", self.label))

    @property
    def camera_period(self) -> float:
        """The camera period (s), the timing budget per frame.

        From the manifest config (``camera_rate_hz``, at any depth), else the vehicle
        description's camera rate (config ``vehicle``), else the median step of ``t``, else 1/25 s.
        """
        rate = find_config(self.manifest, "camera_rate_hz")
        try:
            if rate is not None and float(rate) > 0:
                return 1.0 / float(rate)
        except (TypeError, ValueError):
            pass
        vehicle = self.vehicle
        if vehicle:
            try:
                return 1.0 / float(load_description(vehicle).camera.rate_hz)
            except Exception:  # noqa: BLE001 - an unknown vehicle only loses this default
                pass
        t = self.timeseries["t"].to_numpy(dtype=float) if "t" in self.timeseries.columns else []
        if len(t) > 2:
            dt = float(np.median(np.diff(t)))
            if dt > 0:
                return dt
        return 1.0 / 25.0

    @property
    def vehicle(self) -> str | None:
        """The vehicle description name or file of the run (config ``vehicle``), if recorded."""
        v = find_config(self.manifest, "vehicle")
        return v if isinstance(v, str) else None


def find_config(doc: Any, key: str) -> Any:
    """The first value of ``key`` in a manifest's ``config`` (searched depth-first), or None."""
    cfg = doc.get("config") if isinstance(doc, dict) else None
    return _find(cfg, key) if cfg is not None else None


def _find(node: Any, key: str) -> Any:
    if isinstance(node, dict):
        if key in node:
            return node[key]
        for v in node.values():
            found = _find(v, key)
            if found is not None:
                return found
    return None


def read_manifest(path: Path) -> dict[str, Any]:
    mp = path / "manifest.json"
    if not path.exists():
        raise RunDirError(f"{path}: no such run directory")
    if not path.is_dir():
        raise RunDirError(f"{path}: not a folder (give a run directory holding manifest.json)")
    if not mp.is_file():
        raise RunDirError(f"{path}: no manifest.json, so this is not a run directory (or the run never started)")
    try:
        doc = json.loads(mp.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise RunDirError(f"{mp}:{exc.lineno}: not valid JSON ({exc.msg}); the run may have been interrupted") from None
    if not isinstance(doc, dict):
        raise RunDirError(f"{mp}: expected a JSON object")
    return doc


def _listed_run(folder: Path, rel: str) -> Path:
    """The run a multi-run manifest lists as ``rel``: relative to the folder (absolute paths as they are).

    Manifests written before the listing was always folder-relative may hold the path the writer
    was given (``runs/grasp-x/stack-1``, relative to its working directory): when the folder-relative
    reading does not exist, the entry is found by its path inside the folder or its last component.
    """
    r = Path(rel)
    if r.is_absolute():
        return r
    sub = folder / r
    if sub.exists():
        return sub
    parts = r.parts
    if folder.name in parts:  # "runs/grasp-x/stack-1" → the part after the folder's own name
        tail = Path(*parts[len(parts) - parts[::-1].index(folder.name):]) if parts[-1] != folder.name else None
        if tail is not None and (folder / tail).exists():
            return folder / tail
    if (folder / r.name).exists():
        return folder / r.name
    return sub


def expand_runs(paths: list[Path] | list[str]) -> list[tuple[Path, str]]:
    """Run directories to read, with labels: a multi-run folder expands to its listed runs.

    Folders may be given by relative or absolute paths, with or without a trailing slash, several
    at once, and single run folders mixed with multi-run ones.
    """
    out: list[tuple[Path, str]] = []
    for p in map(Path, paths):
        doc = read_manifest(p)
        runs = doc.get("runs")
        if isinstance(runs, list) and runs:
            name = p.resolve().name
            for r in runs:
                rel = r.get("path") if isinstance(r, dict) else str(r)
                if not rel:
                    raise RunDirError(f"{p / 'manifest.json'}: an entry of 'runs' has no path")
                sub = _listed_run(p, str(rel))
                out.append((sub, f"{name}/{sub.name}" if len(paths) > 1 else sub.name))
        else:
            out.append((p, p.resolve().name))
    return out


def _check_status(path: Path, doc: dict[str, Any]) -> str | None:
    """Refuse a run that is not readable as a whole; the warning to show for one that stopped early."""
    status = doc.get("status")
    if status == "complete":
        return None
    if status in ("interrupted", "incomplete"):  # what it computed up to the stop is all there
        reason = doc.get("reason") or "no reason recorded"
        return f"the run is {status} ({reason}); its frames up to there are shown"
    if status == "failed":
        reason = doc.get("reason") or doc.get("error") or "no reason recorded"
        raise RunDirError(f"{path}: the run failed ({reason}); nothing to report")
    raise RunDirError(f"{path}: the run is incomplete (manifest status {status!r}, expected 'complete'); "
                      "it may still be running or was interrupted")


def load_run(path: str | Path, label: str | None = None) -> RunData:
    """Read one complete run directory.

    A run that stopped early (``"interrupted"`` by a signal, ``"incomplete"`` on a damaged log)
    is read with a warning in :attr:`RunData.warnings`: its tables hold every frame up to the stop.

    Raises:
        RunDirError: missing folder or manifest, status ``running`` or ``failed``, missing or unreadable
            ``timeseries.parquet``, or no ``t`` column.
    """
    path = Path(path)
    doc = read_manifest(path)
    stopped = _check_status(path, doc)
    ts_path = path / "timeseries.parquet"
    if not ts_path.is_file():
        raise RunDirError(f"{path}: manifest says complete but timeseries.parquet is missing")
    try:
        ts = pd.read_parquet(ts_path)
    except Exception as exc:  # pyarrow raises several types for a damaged file
        raise RunDirError(f"{ts_path}: cannot read ({type(exc).__name__}: {exc})") from None
    missing = [c for c in NEEDED_COLUMNS if c not in ts.columns]
    if missing:
        raise RunDirError(f"{ts_path}: lacks column(s) {', '.join(missing)} (docs/design.md run directory contract)")
    run = RunData(path=path, label=label or path.name, manifest=doc, timeseries=ts)
    if stopped is not None:
        run.warnings.append(stopped)
    tm_path = path / "timing.parquet"
    if tm_path.is_file():
        try:
            run.timing = pd.read_parquet(tm_path)
        except Exception as exc:
            run.warnings.append(f"{tm_path}: cannot read ({exc}); timing skipped")
    for name in ("estimate", "groundtruth"):
        f = path / "poses" / f"{name}.tum"
        if f.is_file():
            try:
                setattr(run, name, read_tum(f))
            except InputError as exc:
                if "no poses found" in str(exc):
                    continue
                raise
    return run
