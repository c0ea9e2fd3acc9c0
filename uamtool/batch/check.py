"""CI mode: thresholds on the summary table, one verdict per job, JUnit XML.

A thresholds file is TOML (never evaluated). Each table names the job kinds it applies to
(``all``, ``replay``, ``simulate``, ``calib_check``); each key is a column of the summary table
(:mod:`uamtool.batch.summary`) with a bound::

    [all]
    pose_rmse_m = { max = 0.02 }               # object pose RMSE above 2 cm
    timing_deadline_miss_rate = { max = 0.05 } # more than 5 % of the frames over the camera period

    [simulate]
    final_e_p_norm = 0.01                      # a bare number is a max: final grasp error above 1 cm
    vision_ok_fraction = { min = 0.9 }
    done = true                                # a boolean must be equal

    [calib_check]
    calib_rot_deg = { max = 0.5 }              # calibration drift, on top of the job's own tolerances
    calib_trans_mm = { max = 5.0 }

A job breaks the check when it failed (a JUnit ``<error>``), when a calibration check is out of
its own tolerances, or when a column is out of a bound (a ``<failure>``). A value that is
missing (NaN) breaks a bound of its own kind's table; under ``[all]`` it is not evaluated.
"""

from __future__ import annotations

import io
import math
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uamtool.batch.spec import KINDS
from uamtool.batch.summary import BOOL_COLUMNS, NUMERIC_COLUMNS
from uamtool import config
from uamtool.errors import ConfigError, InputError

__all__ = ["JobVerdict", "Threshold", "evaluate", "junit_xml", "load_thresholds"]


@dataclass(frozen=True)
class Threshold:
    """``column`` must be within ``[min, max]`` (or equal ``equal``) for jobs of ``kind``."""

    kind: str
    column: str
    min: float | None = None
    max: float | None = None
    equal: bool | None = None

    def describe(self) -> str:
        if self.equal is not None:
            return f"{self.column} == {str(self.equal).lower()}"
        parts = ([f">= {self.min:g}"] if self.min is not None else []) + ([f"<= {self.max:g}"] if self.max is not None
                                                                          else [])
        return f"{self.column} {' and '.join(parts)}"

    def violation(self, row: dict[str, Any]) -> str | None:
        """Why ``row`` breaks this bound, or None."""
        v = row.get(self.column)
        missing = v is None or (isinstance(v, float) and math.isnan(v)) or _is_na(v)
        if missing:
            return None if self.kind == "all" else f"{self.column} has no value (needs {self.describe()})"
        if self.equal is not None:
            if bool(v) == self.equal:
                return None
            return f"{self.column} = {str(bool(v)).lower()} (needs {self.describe()})"
        x = float(v)
        if (self.min is not None and x < self.min) or (self.max is not None and x > self.max):
            return f"{self.column} = {x:.6g} (needs {self.describe()})"
        return None


def _is_na(v: Any) -> bool:
    try:
        import pandas as pd

        return v is pd.NA
    except ImportError:  # pragma: no cover
        return False


def _schema() -> config.Table:
    """A table per job kind (and ``all``) of summary columns: a bound, ``{ min, max }`` or a boolean."""
    opt = config.optional
    bound = config.Either((config.Number(), config.Table({"min": opt(config.Number()), "max": opt(config.Number())})))
    columns = config.Table({**{c: opt(bound) for c in NUMERIC_COLUMNS},
                            **{c: opt(config.Bool()) for c in BOOL_COLUMNS}})
    return config.Table({k: opt(columns) for k in ("all", *KINDS)})


def load_thresholds(path: str | Path) -> list[Threshold]:
    """Read a thresholds TOML file (see the module docstring).

    Raises:
        InputError: the file cannot be read.
        ConfigError: TOML syntax, an unknown table or column (with the nearest valid one), a bound
            that is not a finite number (:mod:`uamtool.config`).
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{path}: cannot read the thresholds file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    ctx = config.Context(str(path))
    out: list[Threshold] = []
    for kind, table in config.validate(_schema(), doc, ctx).items():
        for col, bound in table.items():
            if isinstance(bound, bool):
                out.append(Threshold(kind, col, equal=bound))
            elif isinstance(bound, dict):
                if not bound:
                    raise ctx.fail(f"{kind}.{col}", "use { max = X }, { min = X } or both")
                lo, hi = bound.get("min"), bound.get("max")
                if lo is not None and hi is not None and lo > hi:
                    raise ctx.fail(f"{kind}.{col}", f"min {lo:g} > max {hi:g}")
                out.append(Threshold(kind, col, lo, hi))
            else:
                out.append(Threshold(kind, col, max=bound))
    return out


@dataclass
class JobVerdict:
    """The check of one job: ``error`` (the job failed) or ``failures`` (bounds broken)."""

    job: str
    kind: str
    error: str | None = None
    failures: list[str] = field(default_factory=list)
    checked: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.error is None and not self.failures


def evaluate(rows: list[dict[str, Any]], thresholds: list[Threshold]) -> list[JobVerdict]:
    """One :class:`JobVerdict` per summary row, in row order."""
    verdicts = []
    for row in rows:
        kind = str(row.get("kind"))
        v = JobVerdict(str(row.get("job")), kind)
        if row.get("status") != "complete":
            v.error = f"{row.get('status')}: {row.get('reason') or 'no reason recorded'}"
            verdicts.append(v)
            continue
        if kind == "calib_check" and (_is_na(row.get("calib_passed")) or not row.get("calib_passed")):
            why = row.get("reason")
            v.failures.append(f"calibration {why}" if isinstance(why, str) and why else
                              "calibration out of tolerance (see the job's manifest.json)")
        for th in thresholds:
            if th.kind not in ("all", kind):
                continue
            v.checked.append(th.describe())
            if (why := th.violation(row)) is not None:
                v.failures.append(why)
        verdicts.append(v)
    return verdicts


def junit_xml(name: str, verdicts: list[JobVerdict], wall_s: dict[str, float] | None = None) -> str:
    """A JUnit-XML ``<testsuites>`` document: one suite, one ``<testcase>`` per job."""
    wall_s = wall_s or {}
    suites = ET.Element("testsuites", name=f"uamtool batch {name}")
    n_fail = sum(bool(v.failures) and v.error is None for v in verdicts)
    n_err = sum(v.error is not None for v in verdicts)
    suite = ET.SubElement(suites, "testsuite", name=name, tests=str(len(verdicts)), failures=str(n_fail),
                          errors=str(n_err), skipped="0")
    for v in verdicts:
        t = wall_s.get(v.job, float("nan"))
        tc = ET.SubElement(suite, "testcase", classname=f"batch.{name}.{v.kind}", name=v.job,
                           time=f"{t:.3f}" if math.isfinite(t) else "0")
        if v.error is not None:
            ET.SubElement(tc, "error", message=v.error, type="JobFailed").text = v.error
        elif v.failures:
            text = "; ".join(v.failures)
            ET.SubElement(tc, "failure", message=text, type="ThresholdExceeded").text = text
        ET.SubElement(tc, "system-out").text = "checked: " + ("; ".join(v.checked) or "job status only")
    buf = io.BytesIO()
    ET.ElementTree(suites).write(buf, encoding="utf-8", xml_declaration=True)
    return buf.getvalue().decode("utf-8") + "\n"
