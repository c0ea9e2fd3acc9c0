"""Writing the run directory (docs/design.md "Run directory"): manifest, time series, timing, poses, recording.

::

    runs/<name>/
      manifest.json        config, versions, seed, inputs (paths + sha256), start/end, status
      timeseries.parquet   one row per control step (REQUIRED_COLUMNS and more)
      poses/estimate.tum   object pose estimates (TUM: t x y z qx qy qz qw)
      poses/groundtruth.tum
      poses/estimate_<obj>.tum, groundtruth_<obj>.tum   another object's (the carried bar), when given
      timing.parquet       per-step stage durations
      recording.mcap       (simulate) every stream, see uamtool.io.logs.topics

Example::

    with RunWriter("runs/grasp/stack-4", kind="simulate", config=cfg, seed=7, dof=6) as run:
        rec = run.recorder()                       # McapRecorder on recording.mcap (optional)
        for step in steps:
            run.add_row({"t": t, "stack": "4", ...})          # REQUIRED_COLUMNS + any extra
            run.add_timing({"t": t, "detect_s": 1e-3, ...})
            run.add_estimate(t, T_world_obj_est)
            run.add_groundtruth(t, T_world_obj_true)
    # on success: status "complete"; on an exception: "failed", on a signal: "interrupted",
    # with the reason and the last frame's time; the tables and the recording up to that frame

The manifest is written at once with ``"status": "running"`` and rewritten at the end with
``"complete"``, ``"incomplete"`` (a damaged input read up to the damage), ``"interrupted"`` or
``"failed"`` (+ ``"reason"`` and ``"t_last"``, the last frame's time); ``status`` is always its
last key. A run that stops early keeps what it computed: the tables up to the last frame and a
properly closed ``recording.mcap`` (summary and index written). Every file is written to a
temporary name and renamed (``uamtool.io.files``), so no file looks whole that is not; the
folder itself is written as a transaction by the drivers (:mod:`uamtool.io.rundir.transaction`).
Rows are kept in memory and written at close (a 5-minute run at 25 Hz is 7500 rows).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib.metadata
import json
import platform
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from uamtool import __version__
from uamtool.errors import Interrupted, UamtoolError
from uamtool.geometry import matrix_to_quat
from uamtool.io.files import atomic_path, atomic_write, write_json
from uamtool.io.logs.recorder import McapRecorder
from uamtool.io.stop import shield
from uamtool.io.trajectory import TUM_HEADER, tum_line

__all__ = ["REQUIRED_COLUMNS", "RunWriter", "exception_reason", "file_sha256", "input_record", "write_group_manifest",
           "write_tum"]

#: Columns every ``timeseries.parquet`` has (docs/design.md); ``cmd_dq1..N`` and ``q1..N`` come on top.
REQUIRED_COLUMNS: tuple[str, ...] = (
    "t", "stack", "phase", "active_tasks", "e_p_norm", "e_o_norm", "e_o_deg", "e_s_norm", "e_g_norm",
    "joint_limit_distance", "cmd_vx", "cmd_vy", "cmd_vz", "cmd_wz", "vision_ok", "n_markers",
    "base_x", "base_y", "base_z", "base_roll", "base_pitch", "base_yaw",
)

_VERSION_PACKAGES = ("numpy", "scipy", "pin", "opencv-python-headless", "mujoco", "rosbags", "mcap",
                     "mcap-ros2-support", "pandas", "pyarrow", "rerun-sdk")


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def exception_reason(exc: BaseException) -> str:
    """An exception as a manifest's one-line reason: a uamtool error's own message, else ``Type: message``."""
    lines = str(exc).strip().splitlines()
    msg = lines[0] if lines else ""
    if isinstance(exc, UamtoolError):
        return msg or type(exc).__name__
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def versions() -> dict[str, str]:
    """uamtool, Python and the main libraries' versions (read from metadata, nothing imported)."""
    out = {"uamtool": __version__, "python": platform.python_version()}
    for pkg in _VERSION_PACKAGES:
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            pass
    return out


def file_sha256(path: str | Path, block: int = 1 << 20) -> str:
    """SHA-256 of a file, read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(block):
            h.update(chunk)
    return h.hexdigest()


def input_record(path: str | Path) -> dict[str, Any]:
    """``{"path", "bytes", "sha256"}`` of an input file; a folder (ROS 2 bag) lists its files."""
    p = Path(path)
    if p.is_dir():
        files = [f for f in sorted(p.rglob("*")) if f.is_file()]
        return {"path": str(p), "files": [{"path": str(f.relative_to(p)), "bytes": f.stat().st_size,
                                            "sha256": file_sha256(f)} for f in files]}
    return {"path": str(p), "bytes": p.stat().st_size, "sha256": file_sha256(p)}


def _pose_pq(pose: Any) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(pose, tuple) and len(pose) == 2:
        return np.asarray(pose[0], dtype=float).reshape(3), np.asarray(pose[1], dtype=float).reshape(4)
    Tm = np.asarray(pose, dtype=float)
    if Tm.shape != (4, 4):
        raise ValueError(f"pose must be a 4x4 transform or (position, q_wxyz), got shape {Tm.shape}")
    return Tm[:3, 3].copy(), matrix_to_quat(Tm[:3, :3])


def write_tum(path: str | Path, rows: Iterable[tuple[float, Any]]) -> None:
    """Write a TUM trajectory (``t x y z qx qy qz qw``, ROS quaternion order) atomically.

    Each row is ``(t_s, pose)`` with ``pose`` a 4x4 transform or ``(position, q_wxyz)``.
    """
    with atomic_write(path, encoding="utf-8") as f:
        f.write(TUM_HEADER)
        for t, pose in rows:
            f.write(tum_line(t, *_pose_pq(pose)))


def _write_parquet(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    table = pa.Table.from_pylist([dict(r) for r in rows]) if rows else pa.table({})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


class RunWriter:
    """Writes one run directory (docs/design.md "Run directory").

    Args:
        run_dir: The folder (created; existing files in it are replaced).
        name: The run's name in the manifest (default: the folder's name; a transaction's hidden
            folder passes the final one).
        kind: ``"simulate"`` or ``"replay"`` (or another driver's name).
        config: The run's configuration (JSON-serialisable; numpy arrays become lists).
        seed: The random seed, if any.
        inputs: Input files or bag folders; each is recorded with its sha256.
        dof: Number of arm joints N: the time series must then have ``cmd_dq1..N`` and ``q1..N``.
        strict: Check at close that every row has :data:`REQUIRED_COLUMNS` (a failed run is not
            checked).
        extra: More top-level manifest entries (e.g. ``{"command": "uamtool simulate ..."}``).
    """

    def __init__(self, run_dir: str | Path, *, kind: str, config: Mapping[str, Any] | None = None,
                 seed: int | None = None, inputs: Sequence[str | Path] = (), dof: int | None = None,
                 strict: bool = True, extra: Mapping[str, Any] | None = None, name: str | None = None) -> None:
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.dof = dof
        self.strict = strict
        self._rows: list[dict[str, Any]] = []
        self._timing: list[dict[str, Any]] = []
        self._estimate: list[tuple[float, Any]] = []
        self._groundtruth: list[tuple[float, Any]] = []
        self._objects: dict[str, tuple[list[tuple[float, Any]], list[tuple[float, Any]]]] = {}  # name -> (est, gt)
        self._recorder: McapRecorder | None = None
        self._closed = False
        self.manifest: dict[str, Any] = {
            "name": name or self.dir.name,
            "kind": kind,
            "command": " ".join(sys.argv),
            "config": dict(config or {}),
            "seed": seed,
            "versions": versions(),
            "inputs": [input_record(p) for p in inputs],
            "start": _now(),
            "end": None,
            "outputs": [],
        }
        if extra:
            self.manifest.update(extra)
        self._write_manifest("running")

    # -- context manager ----------------------------------------------------------------
    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        elif isinstance(exc, KeyboardInterrupt):
            reason = exc.reason if isinstance(exc, Interrupted) else "interrupted by SIGINT"
            with shield():  # the tables and the recording are written whole even if another signal comes
                self.fail(reason, keep_partial=True, status="interrupted")
        else:
            with shield():
                self.fail(exception_reason(exc) if exc is not None else str(exc_type), keep_partial=True)

    @property
    def manifest_path(self) -> Path:
        return self.dir / "manifest.json"

    def _write_manifest(self, status: str, reason: str | None = None) -> None:
        doc = {k: v for k, v in self.manifest.items() if k not in ("status", "reason")}
        if reason is not None:
            doc["reason"] = reason
        doc["status"] = status  # always last
        write_json(self.manifest_path, doc)

    # -- collecting ---------------------------------------------------------------------
    def add_row(self, row: Mapping[str, Any]) -> None:
        """One control step of ``timeseries.parquet`` (a dict column → value)."""
        self._rows.append(dict(row))

    def add_timing(self, row: Mapping[str, Any]) -> None:
        """One step of ``timing.parquet`` (e.g. ``{"t", "decode_s", "detect_s", "pnp_s", "control_s"}``)."""
        self._timing.append(dict(row))

    def add_estimate(self, t: float, pose: Any, obj: str | None = None) -> None:
        """An object pose estimate (4x4 ``T_world_obj`` or ``(p, q_wxyz)``) for ``poses/estimate.tum``; of
        another object than the observed one (the carried bar) for ``poses/estimate_<obj>.tum``."""
        rows = self._estimate if obj is None else self._objects.setdefault(obj, ([], []))[0]
        rows.append((float(t), _pose_pq(pose)))

    def add_groundtruth(self, t: float, pose: Any, obj: str | None = None) -> None:
        """A ground-truth object pose for ``poses/groundtruth.tum`` (``poses/groundtruth_<obj>.tum``)."""
        rows = self._groundtruth if obj is None else self._objects.setdefault(obj, ([], []))[1]
        rows.append((float(t), _pose_pq(pose)))

    def recorder(self, name: str = "recording.mcap", **kwargs: Any) -> McapRecorder:
        """An :class:`~uamtool.io.logs.McapRecorder` on ``<run_dir>/<name>``, closed with the run."""
        if self._recorder is not None:
            raise RuntimeError("this run already has a recorder")
        self._recorder = McapRecorder(self.dir / name, **kwargs)
        return self._recorder

    # -- finishing ----------------------------------------------------------------------
    def missing_columns(self) -> list[str]:
        """Required columns absent from at least one row (empty when all are there)."""
        need = list(REQUIRED_COLUMNS)
        if self.dof is not None:
            need += [f"cmd_dq{i + 1}" for i in range(self.dof)] + [f"q{i + 1}" for i in range(self.dof)]
        missing: list[str] = []
        for c in need:
            if any(c not in r for r in self._rows):
                missing.append(c)
        return missing

    def _write_outputs(self) -> list[str]:
        outputs: list[str] = []
        _write_parquet(self.dir / "timeseries.parquet", self._rows)
        outputs.append("timeseries.parquet")
        _write_parquet(self.dir / "timing.parquet", self._timing)
        outputs.append("timing.parquet")
        write_tum(self.dir / "poses" / "estimate.tum", self._estimate)
        write_tum(self.dir / "poses" / "groundtruth.tum", self._groundtruth)
        outputs += ["poses/estimate.tum", "poses/groundtruth.tum"]
        for obj, (est, gt) in self._objects.items():
            for kind, rows in (("estimate", est), ("groundtruth", gt)):
                write_tum(self.dir / "poses" / f"{kind}_{obj}.tum", rows)
                outputs.append(f"poses/{kind}_{obj}.tum")
        if self._recorder is not None:
            self._recorder.close()
            outputs.append(str(self._recorder.path.relative_to(self.dir)))
        return outputs

    @property
    def t_last(self) -> float | None:
        """The time ``t`` of the last row (s), or None before the first."""
        if not self._rows or "t" not in self._rows[-1]:
            return None
        try:
            return float(self._rows[-1]["t"])
        except (TypeError, ValueError):
            return None

    def close(self, extra: Mapping[str, Any] | None = None, *, status: str = "complete",
              reason: str | None = None) -> Path:
        """Write every file, then the manifest with ``"status": "complete"``. Returns the run folder.

        ``status="incomplete"`` (with its ``reason``) says that the input was damaged and only its
        readable part was used.

        Raises:
            ValueError: ``strict`` and rows lack required columns (the run is then marked failed).
        """
        if self._closed:
            return self.dir
        if self.strict and self._rows and (missing := self.missing_columns()):
            reason = f"timeseries rows lack required columns: {', '.join(missing)}"
            self.fail(reason)
            raise ValueError(reason)
        if extra:
            self.manifest.update(extra)
        try:
            self.manifest["outputs"] = self._write_outputs()
        except BaseException as exc:
            self.fail(f"writing outputs failed: {type(exc).__name__}: {exc}")
            raise
        self.manifest["end"] = _now()
        self.manifest["rows"] = len(self._rows)
        self.manifest["t_last"] = self.t_last
        self._write_manifest(status, reason)
        self._closed = True
        return self.dir

    def fail(self, reason: str, *, keep_partial: bool = False, status: str = "failed") -> None:
        """Mark the run ``status`` (``"failed"`` or ``"interrupted"``) with ``reason`` (one line: what, where).

        The reason gets the last frame's time (``"... (last frame at t = 3.200 s)"``), also
        recorded as ``"t_last"``. ``keep_partial=True`` (what the context manager does) writes
        the rows collected so far and closes the recording properly; otherwise nothing but the
        manifest is written and the recording is dropped.
        """
        if self._closed:
            return
        self._closed = True
        t_last = self.t_last
        reason += f" (last frame at t = {t_last:.3f} s)" if t_last is not None else " (before the first frame)"
        if keep_partial:
            try:
                self.manifest["outputs"] = self._write_outputs()
            except Exception as exc:  # noqa: BLE001 - the run is failing anyway; say so in the reason
                reason = f"{reason}; writing partial outputs failed too: {exc}"
        elif self._recorder is not None:
            self._recorder.abort()
        self.manifest["end"] = _now()
        self.manifest["rows"] = len(self._rows)
        self.manifest["t_last"] = t_last
        self._write_manifest(status, reason)


def write_group_manifest(run_dir: str | Path, runs: Sequence[str | Path], *, kind: str,
                         config: Mapping[str, Any] | None = None, seed: int | None = None,
                         status: str = "complete", reason: str | None = None,
                         extra: Mapping[str, Any] | None = None) -> Path:
    """The top-level ``manifest.json`` of a multi-run folder (e.g. ``--stack all``): lists the runs.

    Each run is listed relative to ``run_dir`` with its own status read from its manifest. A run
    may be given relative to ``run_dir`` (``"stack-1"``) or as a path (absolute, or relative to the
    working directory) inside it (``run_dir / "stack-1"``).
    """
    root = Path(run_dir)
    listed = []
    for r in runs:
        rp = Path(r)
        if not rp.is_absolute():
            inside = rp.resolve().is_relative_to(root.resolve()) and rp.resolve() != root.resolve()
            rp = rp if inside and not (root / rp).exists() else root / rp
        rp = root / rp.resolve().relative_to(root.resolve()) if rp.resolve().is_relative_to(root.resolve()) else rp
        st = None
        with_manifest = rp / "manifest.json"
        if with_manifest.is_file():
            st = json.loads(with_manifest.read_text(encoding="utf-8")).get("status")
        listed.append({"path": str(rp.relative_to(root)) if rp.is_relative_to(root) else str(rp), "status": st})
    doc: dict[str, Any] = {"name": root.name, "kind": kind, "command": " ".join(sys.argv),
                           "config": dict(config or {}), "seed": seed, "versions": versions(),
                           "runs": listed, "end": _now()}
    if extra:
        doc.update(extra)
    if reason is not None:
        doc["reason"] = reason
    doc["status"] = status
    write_json(root / "manifest.json", doc)
    return root / "manifest.json"
