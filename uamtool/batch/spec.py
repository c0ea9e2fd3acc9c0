"""Batch files and log globs → a list of :class:`Job` (one run directory each).

A batch file is TOML (read with :mod:`tomllib`, never evaluated). Paths are relative to the
batch file. Each ``[[replay]]``, ``[[simulate]]`` or ``[[calib_check]]`` block gives one or
more jobs::

    name = "lab"                          # optional; the default output folder is runs/<name>

    [[replay]]                            # one job per log matched by the globs
    name = "flights"                      # prefix of the job ids (default "replay")
    logs = ["flights/*.mcap", "datasets/plug-stack4/recording.bag"]
    topics = "topics.toml"                # optional; default: topics.toml next to each log
    time_source = "log"                   # optional: association, t_offset, t_max_diff, start, end

    [[simulate]]                          # one job per combination of the sweep values
    name = "gains"
    scenario = "grasp"                    # built-in name or a scenario TOML file
    stack = "4"                           # a label of the scenario's [stacks]
    vision = "ideal"                      # or "rendered" (default)
    seed = 0
    record = false                        # write recording.mcap (default true)
    [simulate.set]                        # fixed dotted-key overrides of the scenario TOML
    duration = 10.0
    sensors.pixel_noise = 0.5
    [simulate.sweep]                      # the Cartesian product of these lists
    gains.position = [0.5, 1.0, 2.0]      # alias of controller.gain_position
    controller.tau = [0.2, 0.3]
    seed = "range(20)"                    # range(stop), range(start, stop[, step])
    stack = ["1", "2", "3", "4"]
    order = [["main", "fov"], ["fov", "main"]]   # a custom priority order (stack "custom")

    [[calib_check]]                       # one job per log: what `uamtool calib check` does
    logs = "calib/*.mcap"
    expected = "extrinsics.yaml"          # extrinsics YAML (T_body_cam) or camera_info YAML
    object = "plate.toml"                 # or pattern = "chessboard:9x6:0.025"
    topics = "topics.toml"
    tolerance = { rot_deg = 0.5, trans_mm = 3.0 }

Sweep keys: ``seed``, ``stack``, ``order``, ``vision``, the aliases ``gains.<task>``
(``controller.gain_<task>``) and ``tau`` (``controller.tau``), and any dotted key of the scenario
TOML (``controller.*``, ``mission.*``, ``sensors.*``, ``start.*``, ``faults.*``, ``duration``...),
which :meth:`uamtool.sim.scenario.Scenario.with_overrides` applies. Unquoted dotted TOML keys
(``gains.position = [...]``) and quoted ones (``"gains.position" = [...]``) mean the same.

Job ids (and folder names) are stable: the block name, then ``key=value`` for each swept key in
the order given (``gains-gain_position=0.5-seed=03``); replay and calibration jobs add the log's
path relative to the block's common folder (``flights-day1_run3``).
"""

from __future__ import annotations

import glob
import hashlib
import itertools
import json
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uamtool.errors import ConfigError, InputError

__all__ = ["KINDS", "BatchSpec", "Job", "jobs_from_logs", "load_batch", "parse_batch", "parse_range"]

#: Job kinds, as written in batch files and the summary table.
KINDS = ("replay", "simulate", "calib_check")

LOG_SUFFIXES = (".mcap", ".bag", ".db3")

#: Top-level keys of a scenario TOML (what a dotted override may start with).
SCENARIO_KEYS = ("name", "description", "vehicle", "object", "carried", "duration", "physics_dt", "floor_height",
                 "start", "mission", "controller", "sensors", "stacks", "faults")
GAIN_TASKS = ("position", "orientation", "fov", "cog", "joint_limits", "joint_extract")
SIM_SPECIAL = ("seed", "stack", "order", "vision")
REPLAY_OPTIONS = ("topics", "time_source", "association", "t_offset", "t_max_diff", "start", "end")
MAX_ID = 100


@dataclass(frozen=True)
class Job:
    """One unit of work: a replay, a simulation or a calibration check, with its own run directory.

    Attributes:
        id: stable identifier, also the folder name under ``<out>/jobs/``.
        kind: one of :data:`KINDS`.
        params: everything the job function needs (JSON-serialisable; paths absolute).
        swept: the swept values of this job (dotted key → value), for the summary table.
        index: position in the batch (the summary table's order).
    """

    id: str
    kind: str
    params: dict[str, Any]
    swept: dict[str, Any] = field(default_factory=dict)
    index: int = 0

    @property
    def spec_hash(self) -> str:
        """SHA-256 (16 hex digits) of the kind and parameters: a changed job is not skipped."""
        doc = json.dumps({"kind": self.kind, "params": self.params}, sort_keys=True, default=str)
        return hashlib.sha256(doc.encode()).hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "params": self.params, "swept": self.swept, "index": self.index,
                "spec_hash": self.spec_hash}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> Job:
        return cls(doc["id"], doc["kind"], dict(doc["params"]), dict(doc.get("swept", {})), int(doc.get("index", 0)))


@dataclass
class BatchSpec:
    """A parsed batch: its name, its source file (or None for globs) and its jobs."""

    name: str
    jobs: list[Job]
    source: str | None = None


# ------------------------------------------------------------------------------------------ values
_RANGE = re.compile(r"^\s*range\s*\(\s*(-?\d+)\s*(?:,\s*(-?\d+)\s*(?:,\s*(-?\d+)\s*)?)?\)\s*$")


def parse_range(text: str, where: str = "") -> list[int]:
    """``"range(20)"``, ``"range(2, 10)"``, ``"range(0, 20, 5)"`` → a list of ints (parsed, never evaluated).

    Raises:
        ConfigError: any other text, a zero step or an empty range.
    """
    m = _RANGE.match(text)
    if m is None:
        raise ConfigError(f"{where}: {text!r} is not range(stop), range(start, stop) or range(start, stop, step) "
                          "with integers")
    a, b, c = (int(g) if g is not None else None for g in m.groups())
    args = (a,) if b is None else ((a, b) if c is None else (a, b, c))
    if c == 0:
        raise ConfigError(f"{where}: {text!r}: the step must not be 0")
    values = list(range(*args))  # type: ignore[arg-type]
    if not values:
        raise ConfigError(f"{where}: {text!r} is empty")
    return values


def _sweep_values(value: Any, where: str) -> list[Any]:
    if isinstance(value, str):
        return parse_range(value, where)
    if isinstance(value, list):
        if not value:
            raise ConfigError(f"{where}: an empty list sweeps over nothing")
        return list(value)
    raise ConfigError(f"{where}: a sweep value must be a list or \"range(...)\", got {value!r}")


def _flatten(doc: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"gains": {"position": [..]}}`` → ``{"gains.position": [..]}`` (TOML dotted keys back to dots)."""
    out: dict[str, Any] = {}
    for k, v in doc.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def canonical_key(key: str, where: str) -> str:
    """A sweep/set key as the dotted scenario key (aliases resolved), or a special key.

    Raises:
        ConfigError: the key names nothing a scenario or a simulate job has.
    """
    if key in SIM_SPECIAL:
        return key
    if key == "tau":
        return "controller.tau"
    parts = key.split(".")
    if parts[0] == "gains":
        if len(parts) != 2 or parts[1] not in GAIN_TASKS:
            raise ConfigError(f"{where}: {key!r}: use gains.<task> with <task> in {', '.join(GAIN_TASKS)}")
        return f"controller.gain_{parts[1]}"
    if parts[0] not in SCENARIO_KEYS:
        raise ConfigError(f"{where}: {key!r} is neither a scenario key ({', '.join(SCENARIO_KEYS)}) nor one of "
                          f"{', '.join(SIM_SPECIAL)}, tau, gains.<task>")
    return key


def _fmt_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v).replace("+", "")
    if isinstance(v, list):
        return "+".join(_fmt_value(x) for x in v)
    return str(v)


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=+-]", "_", text)


def _job_id(parts: list[str]) -> str:
    full = "-".join(p for p in parts if p)
    safe = _safe(full).strip("._") or "job"
    if len(safe) > MAX_ID:
        safe = safe[:MAX_ID - 9] + "-" + hashlib.sha1(full.encode()).hexdigest()[:8]
    return safe


# ------------------------------------------------------------------------------------------ blocks
def _paths(value: Any, base: Path, where: str) -> list[Path]:
    """Globs (a string or a list) relative to ``base`` → sorted existing paths (files or bag folders)."""
    patterns = [value] if isinstance(value, str) else value
    if not isinstance(patterns, list) or not patterns or not all(isinstance(p, str) for p in patterns):
        raise ConfigError(f"{where}: logs must be a glob or a list of globs, got {value!r}")
    out: list[Path] = []
    for pat in patterns:
        full = pat if Path(pat).is_absolute() else os.path.join(base, pat)  # keeps a trailing "/" (folders only)
        hits = sorted(Path(p) for p in glob.glob(full, recursive=True))
        if glob.has_magic(pat):  # a wildcard picks logs and folders, not the topic maps and notes beside them
            hits = [h for h in hits if h.is_dir() or h.suffix.lower() in LOG_SUFFIXES]
        if not hits:
            raise InputError(f"{where}: {pat!r} matches no log ({', '.join(LOG_SUFFIXES)} file, ROS 2 bag or run "
                             f"folder) relative to {base}")
        for h in hits:
            if h.is_dir() and not (h / "metadata.yaml").is_file():  # a run or dataset folder: its recording
                rec = next((h / n for n in ("recording.mcap", "recording.bag") if (h / n).is_file()), None)
                if rec is None:
                    raise InputError(f"{where}: {h} is a folder without a recording (recording.mcap/.bag) and not "
                                     "a ROS 2 bag (metadata.yaml)")
                h = rec
            if h not in out:
                out.append(h.resolve())
    return out


def _log_labels(logs: list[Path]) -> list[str]:
    """Short unique labels: the paths relative to their common folder, without the suffix."""
    if len(logs) == 1:
        p = logs[0]
        return [p.parent.name if p.stem == "recording" else p.stem]
    parts = [p.parts for p in logs]
    n = 0
    while all(len(pp) > n + 1 and pp[n] == parts[0][n] for pp in parts):
        n += 1
    common = Path(*parts[0][:n]) if n else Path("/")
    same_name = len({p.stem for p in logs}) == 1  # e.g. */recording.mcap: the folders tell them apart
    labels = []
    for p in logs:
        rel = p.relative_to(common)
        if same_name and len(rel.parts) > 1:
            rel = rel.parent
        elif rel.suffix in LOG_SUFFIXES:
            rel = rel.with_suffix("")
        labels.append("_".join(rel.parts))
    return labels


def _opt_path(value: Any, base: Path, where: str) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str):
        raise ConfigError(f"{where}: must be a path string, got {value!r}")
    p = Path(value) if Path(value).is_absolute() else base / value
    if not p.exists():
        raise InputError(f"{where}: {p}: no such file")
    return str(p.resolve())


def _check_keys(block: dict[str, Any], allowed: tuple[str, ...], where: str) -> None:
    unknown = [k for k in block if k not in allowed]
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(allowed)}")


def _replay_jobs(block: dict[str, Any], base: Path, where: str) -> list[Job]:
    _check_keys(block, ("name", "logs", *REPLAY_OPTIONS), where)
    name = str(block.get("name", "replay"))
    logs = _paths(block.get("logs"), base, f"{where}.logs")
    opts: dict[str, Any] = {k: block[k] for k in REPLAY_OPTIONS if k in block and k != "topics"}
    if "time_source" in opts and opts["time_source"] not in ("header", "log"):
        raise ConfigError(f"{where}.time_source: must be 'header' or 'log', got {opts['time_source']!r}")
    topics = _opt_path(block.get("topics"), base, f"{where}.topics")
    return [Job(_job_id([name, label]), "replay", {"log": str(log), "topics": topics, "options": opts})
            for log, label in zip(logs, _log_labels(logs))]


def _calib_jobs(block: dict[str, Any], base: Path, where: str) -> list[Job]:
    _check_keys(block, ("name", "logs", "expected", "object", "pattern", "topics", "camera", "tolerance", "every"),
                where)
    name = str(block.get("name", "calib"))
    if "expected" not in block:
        raise ConfigError(f"{where}: missing 'expected' (the stored calibration YAML)")
    tol = block.get("tolerance", {})
    if not isinstance(tol, dict):
        raise ConfigError(f"{where}.tolerance: must be a table like {{ rot_deg = 0.5, trans_mm = 3 }}")
    from uamtool.vision.calibration import parse_tolerances

    try:
        tolerances = parse_tolerances([f"{k}={v}" for k, v in tol.items()])
    except InputError as exc:
        raise ConfigError(f"{where}.tolerance: {exc}") from None
    every = block.get("every", 1)
    if not isinstance(every, int) or isinstance(every, bool) or every < 1:
        raise ConfigError(f"{where}.every: must be an integer >= 1, got {every!r}")
    params = {"expected": _opt_path(block["expected"], base, f"{where}.expected"),
              "object": _opt_path(block.get("object"), base, f"{where}.object"),
              "pattern": block.get("pattern"), "topics": _opt_path(block.get("topics"), base, f"{where}.topics"),
              "camera": _opt_path(block.get("camera"), base, f"{where}.camera"), "tolerance": tolerances,
              "every": every}
    if params["object"] is None and params["pattern"] is None:
        raise ConfigError(f"{where}: give the target: object = \"layout.toml\" or pattern = \"chessboard:...\"")
    if params["object"] is not None and params["pattern"] is not None:
        raise ConfigError(f"{where}: give one target, object or pattern, not both")
    logs = _paths(block.get("logs"), base, f"{where}.logs")
    return [Job(_job_id([name, label]), "calib_check", {**params, "log": str(log)})
            for log, label in zip(logs, _log_labels(logs))]


def _simulate_jobs(block: dict[str, Any], base: Path, where: str) -> list[Job]:
    _check_keys(block, ("name", "scenario", "stack", "vision", "seed", "record", "set", "sweep"), where)
    name = str(block.get("name", "simulate"))
    scenario = block.get("scenario", "grasp")
    if not isinstance(scenario, str):
        raise ConfigError(f"{where}.scenario: must be a name or a path, got {scenario!r}")
    from uamtool.sim.scenario import BUILTIN_SCENARIOS

    if scenario not in BUILTIN_SCENARIOS:
        scenario = _opt_path(scenario, base, f"{where}.scenario")
    fixed: dict[str, Any] = {"stack": str(block.get("stack", "4")), "vision": block.get("vision", "rendered"),
                             "seed": block.get("seed", 0), "order": None}
    record = block.get("record", True)
    if not isinstance(record, bool):
        raise ConfigError(f"{where}.record: must be true or false")
    overrides: dict[str, Any] = {}
    set_doc = block.get("set", {})
    if not isinstance(set_doc, dict):
        raise ConfigError(f"{where}.set: must be a table of dotted keys")
    for key, value in _flatten(set_doc).items():
        ck = canonical_key(key, f"{where}.set")
        if ck in SIM_SPECIAL:
            fixed[ck] = value
        else:
            overrides[ck] = value
    sweep_doc = block.get("sweep", {})
    if not isinstance(sweep_doc, dict):
        raise ConfigError(f"{where}.sweep: must be a table of dotted keys")
    axes: list[tuple[str, str, list[Any]]] = []  # (as written, canonical, values)
    for key, value in _flatten(sweep_doc).items():
        if key == "order" and isinstance(value, list) and value and all(isinstance(v, str) for v in value):
            value = [value]  # one order is not a sweep over task names
        axes.append((key, canonical_key(key, f"{where}.sweep"), _sweep_values(value, f"{where}.sweep.{key}")))
    seen = {ck for _, ck, _ in axes}
    if len(seen) != len(axes):
        raise ConfigError(f"{where}.sweep: a parameter is given twice (aliases count: gains.position is "
                          "controller.gain_position)")
    jobs = []
    for combo in itertools.product(*(vals for _, _, vals in axes)) if axes else [()]:
        special = dict(fixed)
        ov = dict(overrides)
        swept: dict[str, Any] = {}
        id_parts = [name]
        for (written, ck, vals), v in zip(axes, combo):
            swept[ck] = v
            (special if ck in SIM_SPECIAL else ov)[ck] = v
            label = ck.rsplit(".", 1)[-1]
            text = _fmt_value(v)
            if all(isinstance(x, int) and not isinstance(x, bool) for x in vals) and min(vals) >= 0:
                text = text.zfill(len(str(max(vals))))
            id_parts.append(f"{label}={text}")
        seed = special["seed"]
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise ConfigError(f"{where}: seed must be an integer, got {seed!r}")
        if special["vision"] not in ("rendered", "ideal"):
            raise ConfigError(f"{where}: vision must be 'rendered' or 'ideal', got {special['vision']!r}")
        order = special["order"]
        if order is not None and (not isinstance(order, list) or not all(isinstance(t, str) for t in order)):
            raise ConfigError(f"{where}: order must be a list of task names, got {order!r}")
        params = {"scenario": scenario, "stack": "custom" if order is not None else str(special["stack"]),
                  "order": order, "vision": special["vision"], "seed": seed, "record": record, "overrides": ov}
        jobs.append(Job(_job_id(id_parts), "simulate", params, swept))
    return jobs


_BLOCKS = {"replay": _replay_jobs, "simulate": _simulate_jobs, "calib_check": _calib_jobs}


def parse_batch(doc: dict[str, Any], base: Path, source: str = "<batch>", name: str | None = None) -> BatchSpec:
    """Jobs of a parsed batch document; paths relative to ``base``.

    Raises:
        ConfigError: unknown blocks or keys, bad sweep values, duplicate job ids.
        InputError: a glob that matches nothing, a missing file.
    """
    unknown = [k for k in doc if k not in ("name", *KINDS)]
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {', '.join(map(repr, unknown))}; a batch file has name and "
                          f"[[{']], [['.join(KINDS)}]] blocks")
    jobs: list[Job] = []
    for kind in KINDS:
        blocks = doc.get(kind, [])
        if isinstance(blocks, dict):
            blocks = [blocks]
        if not isinstance(blocks, list):
            raise ConfigError(f"{source}: {kind} must be [[{kind}]] blocks")
        for i, block in enumerate(blocks):
            jobs += _BLOCKS[kind](block, base, f"{source}: {kind}[{i}]")
    if not jobs:
        raise ConfigError(f"{source}: no jobs; add [[replay]], [[simulate]] or [[calib_check]] blocks")
    ids: dict[str, int] = {}
    for j in jobs:
        ids[j.id] = ids.get(j.id, 0) + 1
    dups = [k for k, n in ids.items() if n > 1]
    if dups:
        raise ConfigError(f"{source}: several jobs would be named {', '.join(dups[:5])}; give the blocks different "
                          "'name's")
    jobs = [Job(j.id, j.kind, j.params, j.swept, i) for i, j in enumerate(jobs)]
    return BatchSpec(str(name or doc.get("name") or Path(source).stem), jobs, source)


def load_batch(path: str | Path) -> BatchSpec:
    """Read a batch TOML file (see the module docstring)."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{path}: cannot read the batch file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    return parse_batch(doc, path.resolve().parent, str(path), name=doc.get("name") or path.stem)


def jobs_from_logs(patterns: list[str], *, kind: str = "replay", name: str = "batch",
                   options: dict[str, Any] | None = None) -> BatchSpec:
    """Jobs for log globs given on the command line: replays, or calibration checks (``kind="calib_check"``)."""
    block = {"logs": patterns, **(options or {})}
    block.setdefault("name", kind if kind != "calib_check" else "calib")
    return parse_batch({kind: [block]}, Path.cwd(), "<command line>", name=name)
