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

from uamtool import config
from uamtool.errors import ConfigError, InputError
from uamtool.io.logs.topicmap import REPLAY_OPTIONS, check_replay_options
from uamtool.io.rundir.transaction import plain_name
from uamtool.vision.calibration.check import TOLERANCE_TABLE

__all__ = ["KINDS", "BatchSpec", "Job", "jobs_from_logs", "load_batch", "parse_batch", "parse_range"]

#: Job kinds, as written in batch files and the summary table.
KINDS = ("replay", "simulate", "calib_check")

LOG_SUFFIXES = (".mcap", ".bag", ".db3")

GAIN_TASKS = ("position", "orientation", "fov", "cog", "joint_limits", "joint_extract")
SIM_SPECIAL = ("seed", "stack", "order", "vision")
MAX_ID = 100
VISIONS = ("rendered", "ideal")


def _schema() -> config.Table:
    """The batch file's blocks (see the module docstring); ``set``/``sweep`` keys are checked by
    applying them to the scenario (:meth:`uamtool.sim.scenario.Scenario.with_overrides`)."""
    s, opt, req = config.String(), config.optional, config.required
    logs = config.Either((s, config.Array(s, min_length=1)))
    free = config.Table(extra=config.Value())
    replay = config.Table({"name": opt(s, "replay"), "logs": req(logs), "topics": opt(s),
                           **{k: opt(spec) for k, spec in REPLAY_OPTIONS.items()}})
    simulate = config.Table({
        "name": opt(s, "simulate"), "scenario": opt(s, "grasp"), "stack": opt(SIM_SPECS["stack"], "4"),
        "vision": opt(SIM_SPECS["vision"], "rendered"), "seed": opt(SIM_SPECS["seed"], 0),
        "record": opt(config.Bool(), True), "set": opt(free, {}), "sweep": opt(free, {}),
    })
    calib = config.Table({
        "name": opt(s, "calib"), "logs": req(logs), "expected": req(s), "object": opt(s), "pattern": opt(s),
        "topics": opt(s), "camera": opt(s), "tolerance": opt(TOLERANCE_TABLE, {}),
        "every": opt(config.Integer(ge=1), 1),
    })
    blocks = {"replay": replay, "simulate": simulate, "calib_check": calib}
    return config.Table({"name": opt(s),
                         **{k: opt(config.Either((config.Array(b), b)), []) for k, b in blocks.items()}})


#: The keys of a simulate job that are not scenario keys, as a block, ``set`` or ``sweep`` give them.
SIM_SPECS: dict[str, config.Spec] = {
    "seed": config.Integer(ge=0), "stack": config.Either((config.String(), config.Integer())),
    "order": config.Array(config.String(), min_length=1), "vision": config.String(choices=VISIONS),
}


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


def _sweep_values(value: Any, key: str, ctx: config.Context) -> list[Any]:
    if isinstance(value, str):
        return parse_range(value, f"{ctx.source}: {key}")
    if isinstance(value, list):
        if not value:
            raise ctx.fail(key, "an empty list sweeps over nothing")
        return list(value)
    raise ctx.fail(key, f"a sweep value must be a list or \"range(...)\", got {config.describe(value)}")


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

    A scenario key is checked when the overrides are applied to the scenario
    (:meth:`uamtool.sim.scenario.Scenario.with_overrides`, unknown keys refused there).

    Raises:
        ConfigError: a ``gains.<task>`` alias of no task.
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
    p = Path(value) if Path(value).is_absolute() else base / value
    if not p.exists():
        raise InputError(f"{where}: {p}: no such file")
    return str(p.resolve())


def _replay_jobs(block: dict[str, Any], base: Path, key: str, ctx: config.Context) -> list[Job]:
    where = f"{ctx.source}: {key}"
    logs = _paths(block["logs"], base, f"{where}.logs")
    opts = check_replay_options({k: block.get(k) for k in REPLAY_OPTIONS}, ctx, key)
    topics = _opt_path(block.get("topics"), base, f"{where}.topics")
    return [Job(_job_id([block["name"], label]), "replay", {"log": str(log), "topics": topics, "options": opts})
            for log, label in zip(logs, _log_labels(logs))]


def _calib_jobs(block: dict[str, Any], base: Path, key: str, ctx: config.Context) -> list[Job]:
    from uamtool.vision.calibration.check import tolerances

    where = f"{ctx.source}: {key}"
    params = {"expected": _opt_path(block["expected"], base, f"{where}.expected"),
              "object": _opt_path(block.get("object"), base, f"{where}.object"),
              "pattern": block.get("pattern"), "topics": _opt_path(block.get("topics"), base, f"{where}.topics"),
              "camera": _opt_path(block.get("camera"), base, f"{where}.camera"),
              "tolerance": tolerances(block["tolerance"], ctx, f"{key}.tolerance"), "every": block["every"]}
    if params["object"] is None and params["pattern"] is None:
        raise ctx.fail(key, "give the target: object = \"layout.toml\" or pattern = \"chessboard:...\"")
    if params["object"] is not None and params["pattern"] is not None:
        raise ctx.fail(key, "give one target, object or pattern, not both")
    logs = _paths(block["logs"], base, f"{where}.logs")
    return [Job(_job_id([block["name"], label]), "calib_check", {**params, "log": str(log)})
            for log, label in zip(logs, _log_labels(logs))]


def _simulate_jobs(block: dict[str, Any], base: Path, key: str, ctx: config.Context) -> list[Job]:
    """The jobs of a ``[[simulate]]`` block, each job's scenario checked with its overrides applied."""
    from uamtool.sim.scenario import BUILTIN_SCENARIOS, load_scenario

    scenario = block["scenario"]
    if scenario not in BUILTIN_SCENARIOS:
        scenario = _opt_path(scenario, base, f"{ctx.source}: {key}.scenario")
    base_scenario = load_scenario(scenario)
    fixed: dict[str, Any] = {"stack": block["stack"], "vision": block["vision"], "seed": block["seed"], "order": None}
    origins = {k: f"{ctx.source}: {key}.{k}" for k in fixed}
    overrides: dict[str, Any] = {}
    for written, value in _flatten(block["set"]).items():
        ck = canonical_key(written, f"{ctx.source}: {key}.set")
        origins[ck] = f"{ctx.source}: {key}.set.{written}"
        if ck in SIM_SPECIAL:
            fixed[ck] = SIM_SPECS[ck].check(value, f"{key}.set.{written}", ctx)
        else:
            overrides[ck] = value
    axes: list[tuple[str, str, list[Any]]] = []  # (as written, canonical, values)
    for written, value in _flatten(block["sweep"]).items():
        if written == "order" and isinstance(value, list) and value and all(isinstance(v, str) for v in value):
            value = [value]  # one order is not a sweep over task names
        ck = canonical_key(written, f"{ctx.source}: {key}.sweep")
        values = _sweep_values(value, f"{key}.sweep.{written}", ctx)
        if ck in SIM_SPECIAL:
            values = [SIM_SPECS[ck].check(v, f"{key}.sweep.{written}[{i}]", ctx) for i, v in enumerate(values)]
        axes.append((written, ck, values))
        origins[ck] = f"{ctx.source}: {key}.sweep.{written}"
    seen = {ck for _, ck, _ in axes}
    if len(seen) != len(axes):
        raise ctx.fail(f"{key}.sweep", "a parameter is given twice (aliases count: gains.position is "
                       "controller.gain_position)")
    jobs = []
    for combo in itertools.product(*(vals for _, _, vals in axes)) if axes else [()]:
        special = dict(fixed)
        ov = dict(overrides)
        swept: dict[str, Any] = {}
        id_parts = [block["name"]]
        for (written, ck, vals), v in zip(axes, combo):
            swept[ck] = v
            (special if ck in SIM_SPECIAL else ov)[ck] = v
            label = ck.rsplit(".", 1)[-1]
            text = _fmt_value(v)
            if all(isinstance(x, int) and not isinstance(x, bool) for x in vals) and min(vals) >= 0:
                text = text.zfill(len(str(max(vals))))
            id_parts.append(f"{label}={text}")
        order = special["order"]
        stack = "custom" if order is not None else str(special["stack"])
        checked = dict(ov) if order is None else {**ov, "stacks": {"custom": list(order)}}
        sc = base_scenario.with_overrides(checked, {**origins, **({"stacks": origins["order"]} if order else {})})
        if stack not in sc.stacks:
            raise ctx.fail(f"{key}.stack", f"scenario {sc.name!r} defines stacks {', '.join(sc.stacks)}, got {stack!r}")
        params = {"scenario": scenario, "stack": stack, "order": order, "vision": special["vision"],
                  "seed": special["seed"], "record": block["record"], "overrides": ov}
        jobs.append(Job(_job_id(id_parts), "simulate", params, swept))
    return jobs


_BLOCKS = {"replay": _replay_jobs, "simulate": _simulate_jobs, "calib_check": _calib_jobs}


def parse_batch(doc: dict[str, Any], base: Path, source: str = "<batch>", name: str | None = None) -> BatchSpec:
    """Jobs of a parsed batch document; paths relative to ``base``.

    Raises:
        ConfigError: unknown blocks or keys (with the nearest valid one), bad values, bad sweep values,
            an override the scenario refuses (named as the batch file's key), duplicate job ids.
        InputError: a glob that matches nothing, a missing file.
    """
    ctx = config.Context(source)
    v = config.validate(_schema(), doc, ctx)
    jobs: list[Job] = []
    for kind in KINDS:
        blocks = v[kind] if isinstance(v[kind], list) else [v[kind]]
        for i, block in enumerate(blocks):
            if block.get("name") is not None:  # a job name becomes a folder name under <out>/jobs/
                plain_name(str(block["name"]), f"{source}: {kind}[{i}].name")
            jobs += _BLOCKS[kind](block, base, f"{kind}[{i}]", ctx)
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
    batch_name = str(name or v.get("name") or Path(source).stem)
    plain_name(batch_name, f"{source}: name")  # the default output folder is runs/<name>
    return BatchSpec(batch_name, jobs, source)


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
