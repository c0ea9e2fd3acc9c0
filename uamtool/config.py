"""Strict configuration: the one validator of every TOML file a user writes.

Vehicle descriptions (``uamtool.model.description``), scenarios and their ``[sensors]``
(``uamtool.sim``), topic maps (``uamtool.io.logs.topicmap``), batch files and thresholds
(``uamtool.batch``) and calibration tolerances (``uamtool.vision.calibration.check``) each
declare their tables with the specs of this module (a :class:`Table` of typed, ranged
fields) and read a document with :func:`validate`. Every problem is a :class:`~uamtool.errors.ConfigError`
(exit 2) of one form, ``<file>: <dotted.key>: <problem>``::

    grasp.toml: sensors.imu.noize: unknown key (did you mean 'noise'?)
    grasp.toml: sensors.imu.rate_hz: must be finite, got nan
    section6.toml: base.mass: must be > 0, got -1.0
    --duration: must be > 0, got -1.0

A value that came from an override rather than the file (a command-line option, a batch
file's ``[simulate.set]``) is blamed on the override: :class:`Context` carries the origin of
each overridden key. Checks between fields (a low joint limit below the high one, a list as
long as another) are written by the readers and raised through :meth:`Context.fail`, so they
read the same.

Values: every number is finite and within its declared range; booleans are not numbers;
integers are TOML integers; lists have their declared length; tables refuse unknown keys
and name the nearest valid one (:func:`difflib.get_close_matches`).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from uamtool.errors import ConfigError

__all__ = [
    "Array",
    "Bool",
    "Context",
    "Either",
    "Field",
    "Integer",
    "Number",
    "Spec",
    "String",
    "Table",
    "Value",
    "controller_config",
    "controller_table",
    "dataclass_table",
    "describe",
    "matrix",
    "optional",
    "required",
    "validate",
    "vector",
]

_MISSING: Any = object()


def describe(value: Any) -> str:
    """A value as the message shows it: TOML spelling (``true``, ``nan``), strings quoted, tables named."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isfinite(value):
            return repr(value)
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, Mapping):
        return "a table"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def join(key: str, name: str | int) -> str:
    """The dotted key of a table entry (``sensors`` + ``imu``) or a list item (``arm.masses`` + 2)."""
    if isinstance(name, int):
        return f"{key}[{name}]"
    return f"{key}.{name}" if key else str(name)


@dataclass(frozen=True)
class Context:
    """Where a document came from: its file, and the origin of each overridden dotted key.

    Parameters
    ----------
    source : str
        The file name (or ``<memory>``) every message starts with.
    origins : Mapping[str, str]
        Dotted key -> what set it instead of the file (``{"duration": "--duration"}``). A problem
        at that key, or below it, is reported as ``<origin>: <problem>``.
    """

    source: str
    origins: Mapping[str, str] = field(default_factory=dict)

    def message(self, key: str, problem: str) -> str:
        """The one-line message of a problem at ``key``."""
        for over, origin in sorted(self.origins.items(), key=lambda kv: -len(kv[0])):
            if key == over:
                return f"{origin}: {problem}"
            if key.startswith(over + ".") or key.startswith(over + "["):
                return f"{origin}: {key}: {problem}"
            if key and over.startswith(key + "."):  # the override made this table (an unknown key)
                return f"{origin}: {problem}"
        return f"{self.source}: {key}: {problem}" if key else f"{self.source}: {problem}"

    def fail(self, key: str, problem: str) -> ConfigError:
        """The :class:`ConfigError` of a problem at ``key`` (raise it)."""
        return ConfigError(self.message(key, problem))


class Spec:
    """One kind of value. :meth:`check` returns the value as the reader uses it, or raises."""

    #: what a value must be, for "must be ..." messages
    what = "a value"

    def accepts(self, value: Any) -> bool:
        """Whether ``value`` has this spec's TOML type (used by :class:`Either` to pick one)."""
        raise NotImplementedError

    def check(self, value: Any, key: str, ctx: Context) -> Any:
        """Validate ``value`` found at ``key``; the normalised value, or :meth:`Context.fail`."""
        raise NotImplementedError

    def wrong_type(self, value: Any, key: str, ctx: Context) -> ConfigError:
        return ctx.fail(key, f"must be {self.what}, got {describe(value)}")


@dataclass(frozen=True)
class Number(Spec):
    """A finite real number (a TOML integer or float, never a boolean) within optional bounds."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    what = "a number"

    def accepts(self, value: Any) -> bool:
        return isinstance(value, (int, float)) and not isinstance(value, bool)

    def check(self, value: Any, key: str, ctx: Context) -> float:
        if not self.accepts(value):
            raise self.wrong_type(value, key, ctx)
        x = float(value)
        if not math.isfinite(x):
            raise ctx.fail(key, f"must be finite, got {describe(x)}")
        self.check_range(value, key, ctx)
        return x

    def check_range(self, x: float, key: str, ctx: Context) -> None:
        """Raise when ``x`` is outside the bounds (``must be > 0, got -1``)."""
        for bad, op, b in ((self.gt is not None and not x > self.gt, ">", self.gt),
                           (self.ge is not None and not x >= self.ge, ">=", self.ge),
                           (self.lt is not None and not x < self.lt, "<", self.lt),
                           (self.le is not None and not x <= self.le, "<=", self.le)):
            if bad:
                raise ctx.fail(key, f"must be {op} {b:g}, got {describe(x)}")


@dataclass(frozen=True)
class Integer(Number):
    """A TOML integer (not a float, not a boolean) within optional bounds."""

    what = "an integer"

    def accepts(self, value: Any) -> bool:
        return isinstance(value, int) and not isinstance(value, bool)

    def check(self, value: Any, key: str, ctx: Context) -> int:
        if not self.accepts(value):
            raise self.wrong_type(value, key, ctx)
        self.check_range(value, key, ctx)
        return int(value)


@dataclass(frozen=True)
class Bool(Spec):
    """``true`` or ``false``."""

    what = "true or false"

    def accepts(self, value: Any) -> bool:
        return isinstance(value, bool)

    def check(self, value: Any, key: str, ctx: Context) -> bool:
        if not self.accepts(value):
            raise self.wrong_type(value, key, ctx)
        return value


@dataclass(frozen=True)
class String(Spec):
    """A string; non-empty unless ``empty``; one of ``choices`` when given."""

    choices: tuple[str, ...] | None = None
    empty: bool = False
    what = "a string"

    def accepts(self, value: Any) -> bool:
        return isinstance(value, str)

    def check(self, value: Any, key: str, ctx: Context) -> str:
        if not self.accepts(value):
            raise self.wrong_type(value, key, ctx)
        if self.choices is not None and value not in self.choices:
            raise ctx.fail(key, f"must be one of {', '.join(map(repr, self.choices))}, got {describe(value)}"
                           + _did_you_mean(value, self.choices))
        if not value and not self.empty:
            raise ctx.fail(key, "must not be empty")
        return value


@dataclass(frozen=True)
class Array(Spec):
    """A list of ``item`` values: exactly ``length`` of them, or at least ``min_length``."""

    item: Spec
    length: int | None = None
    min_length: int = 0

    @property
    def what(self) -> str:  # type: ignore[override]
        if self.length is not None:
            return f"a list of {self.length} {_plural(self.item.what)}"
        return f"a {'non-empty ' if self.min_length else ''}list of {_plural(self.item.what)}"

    def accepts(self, value: Any) -> bool:
        return isinstance(value, list)

    def check(self, value: Any, key: str, ctx: Context) -> list[Any]:
        if not self.accepts(value):
            raise self.wrong_type(value, key, ctx)
        if self.length is not None and len(value) != self.length:
            raise ctx.fail(key, f"must have {self.length} entries, got {len(value)}")
        if len(value) < self.min_length:
            raise ctx.fail(key, f"must have at least {self.min_length} entries, got {len(value)}")
        return [self.item.check(v, join(key, i), ctx) for i, v in enumerate(value)]


def _plural(what: str) -> str:
    for article in ("a ", "an "):
        if what.startswith(article):
            head, _, tail = what[len(article):].partition(" ")
            return f"{head}s {tail}".strip()
    return what


@dataclass(frozen=True)
class Value(Spec):
    """Any TOML value, for trees whose keys another table checks (a batch's dotted overrides)."""

    what = "a value"

    def accepts(self, value: Any) -> bool:
        return True

    def check(self, value: Any, key: str, ctx: Context) -> Any:
        return value


@dataclass(frozen=True)
class Field:
    """A table entry: its spec, and whether it is required or its default."""

    spec: Spec
    required: bool = False
    default: Any = _MISSING


def required(spec: Spec) -> Field:
    """A key the table must have."""
    return Field(spec, required=True)


def optional(spec: Spec, default: Any = _MISSING) -> Field:
    """A key the table may have; absent, it takes ``default`` (or stays absent without one)."""
    return Field(spec, default=default)


@dataclass(frozen=True)
class Table(Spec):
    """A TOML table with the keys of ``fields``; ``extra`` is the spec of any other key (free names).

    Unknown keys are refused (with the nearest valid key) unless ``extra`` is given.
    """

    fields: Mapping[str, Field] = field(default_factory=dict)
    extra: Spec | None = None
    what = "a table"

    def accepts(self, value: Any) -> bool:
        return isinstance(value, Mapping)

    def check(self, value: Any, key: str, ctx: Context) -> dict[str, Any]:
        if not self.accepts(value):
            raise self.wrong_type(value, key, ctx)
        out: dict[str, Any] = {}
        for name, v in value.items():
            name = str(name)
            sub = join(key, name)
            if name in self.fields:
                out[name] = self.fields[name].spec.check(v, sub, ctx)
            elif self.extra is not None:
                out[name] = self.extra.check(v, sub, ctx)
            else:
                raise ctx.fail(sub, "unknown key" + (_did_you_mean(name, tuple(self.fields))
                                                     or f" (valid keys: {', '.join(self.fields)})"))
        for name, f in self.fields.items():
            if name in out:
                continue
            if f.required:
                raise ctx.fail(join(key, name), "missing required field")
            if f.default is not _MISSING:  # checked too: a table's default fills its own defaults
                out[name] = f.spec.check(_copy(f.default), join(key, name), ctx)
        return out


def _copy(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return value


@dataclass(frozen=True)
class Either(Spec):
    """One of several specs of different TOML types (a topic name or a ``{topic, parent}`` table)."""

    options: tuple[Spec, ...]

    @property
    def what(self) -> str:  # type: ignore[override]
        return " or ".join(o.what for o in self.options)

    def accepts(self, value: Any) -> bool:
        return any(o.accepts(value) for o in self.options)

    def check(self, value: Any, key: str, ctx: Context) -> Any:
        for o in self.options:
            if o.accepts(value):
                return o.check(value, key, ctx)
        raise self.wrong_type(value, key, ctx)


def _did_you_mean(name: str, valid: tuple[str, ...]) -> str:
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.7)
    return f" (did you mean {close[0]!r}?)" if close else ""


def vector(n: int, **bounds: float) -> Array:
    """A list of ``n`` finite numbers within ``bounds`` (``gt``, ``ge``, ``lt``, ``le``)."""
    return Array(Number(**bounds), length=n)


def matrix(rows: int, cols: int) -> Array:
    """A ``rows`` x ``cols`` matrix as a list of rows of finite numbers."""
    return Array(vector(cols), length=rows)


def validate(spec: Table, doc: Any, ctx: Context | str, key: str = "") -> dict[str, Any]:
    """Check a parsed TOML document (or one of its tables, at ``key``) against ``spec``.

    Parameters
    ----------
    spec : Table
        The document's declaration.
    doc : Any
        What :func:`tomllib.loads` returned (or a table of it).
    ctx : Context or str
        The file name, or a :class:`Context` with the origins of overridden keys.
    key : str
        The dotted key of ``doc`` inside its file (``""`` for the whole document).

    Returns
    -------
    dict
        The document with defaults filled in and integers of float fields as floats.

    Raises
    ------
    ConfigError
        The first problem found, as ``<file>: <dotted.key>: <problem>``.
    """
    return spec.check(doc, key, ctx if isinstance(ctx, Context) else Context(ctx))


def dataclass_table(cls: type, *, exclude: tuple[str, ...] = (), specs: Mapping[str, Spec] | None = None) -> Table:
    """The table of a dataclass's fields, each spec read from its type annotation.

    ``float`` is a :class:`Number`, ``int`` an :class:`Integer`, ``bool``, ``str``,
    ``tuple[float, float]`` a list of two numbers, ``tuple[str, ...]`` a list of strings;
    ``X | None`` is ``X`` (TOML has no null: leave the key out for the default). ``specs``
    replaces the derived spec of some fields (a range, a matrix for an ``Any``); a field whose
    type cannot be derived and has no entry in ``specs`` is an error of the caller.
    """
    specs = dict(specs or {})
    hints = typing.get_type_hints(cls)
    fields: dict[str, Field] = {}
    for f in dataclasses.fields(cls):
        if f.name in exclude:
            continue
        spec = specs.pop(f.name, None) or _spec_of(hints[f.name])
        if spec is None:
            raise TypeError(f"{cls.__name__}.{f.name}: no spec for type {hints[f.name]!r}; pass it in specs")
        fields[f.name] = optional(spec)
    if specs:
        raise TypeError(f"{cls.__name__} has no fields {', '.join(specs)}")
    return Table(fields)


def _spec_of(hint: Any) -> Spec | None:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        return _spec_of(rest[0]) if len(rest) == 1 else None
    simple: dict[Any, Callable[[], Spec]] = {bool: Bool, int: Integer, float: Number, str: String}
    if hint in simple:
        return simple[hint]()
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            item = _spec_of(args[0])
            return Array(item) if item is not None else None
        items = [_spec_of(a) for a in args]
        if items and all(i is not None and i == items[0] for i in items):
            return Array(items[0], length=len(items))  # type: ignore[arg-type]
    return None


#: Specs of the :class:`~uamtool.control.config.ControllerConfig` fields whose annotation does not
#: say enough: ranges its own ``validate`` leaves open (it checks the gains, ``tau``, speeds, the
#: hysteresis order and the modes) and the ``Any`` of ``T_obj_grasp``.
CONTROLLER_SPECS: dict[str, Spec] = {
    "fov_desired": vector(2),
    "fov_on": Number(ge=0), "fov_off": Number(ge=0), "cog_on": Number(ge=0), "cog_off": Number(ge=0),
    "joint_on": Number(ge=0), "joint_off": Number(ge=0), "vector_on": Number(ge=0), "vector_off": Number(ge=0),
    "comp_levels": Integer(ge=0), "clamp": Number(gt=0), "dls_eps": Number(ge=0), "dls_max": Number(ge=0),
    "rank_rtol": Number(gt=0), "dead_zone_position": Number(ge=0), "dead_zone_angle_deg": Number(ge=0),
    "corrector_iterations": Integer(ge=0, le=10), "T_obj_grasp": matrix(4, 4),
    "pre_grasp_offset": Number(ge=0), "switch_position": Number(gt=0), "switch_angle_deg": Number(gt=0),
    "done_position": Number(gt=0), "done_angle_deg": Number(gt=0), "done_hold_time": Number(ge=0),
    "max_joint_rate": Number(gt=0),
}

_CONTROLLER_PROBLEM = re.compile(r"^controller config: (\w+): (.*)$")


def controller_table(*, exclude: tuple[str, ...] = ()) -> Table:
    """The fields of :class:`~uamtool.control.config.ControllerConfig` as a table (its annotations
    and :data:`CONTROLLER_SPECS`), less ``exclude`` (the fields a caller sets itself)."""
    # imported here: uamtool.model imports this module and uamtool.control imports uamtool.model
    from uamtool.control.config import ControllerConfig

    return dataclass_table(ControllerConfig, exclude=exclude,
                           specs={k: v for k, v in CONTROLLER_SPECS.items() if k not in exclude})


def controller_config(values: Mapping[str, Any], ctx: Context, keys: Mapping[str, str]) -> Any:
    """A :class:`~uamtool.control.config.ControllerConfig` of validated ``values`` (lists as tuples).

    Its own checks between fields (``tau < 1/max(gain)``, hysteresis order) are reported at the
    dotted key ``keys[field]`` of the file (or ``field`` when ``keys`` does not name it).
    """
    from uamtool.control.config import ControllerConfig

    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    try:
        return ControllerConfig(**fields)
    except ConfigError as exc:
        m = _CONTROLLER_PROBLEM.match(str(exc))
        if m is None:
            raise ctx.fail("", str(exc)) from None
        raise ctx.fail(keys.get(m.group(1), m.group(1)), m.group(2)) from None
