"""``calib check``: compare a stored calibration with one recomputed from new data, against tolerances.

The result is a list of :class:`CheckItem` (one per quantity and input), serialisable as a
JUnit-XML test suite (one ``<testcase>`` per item, ``<failure>`` when out of tolerance) or JSON.
Pure: the CLI writes the text.
"""

from __future__ import annotations

import io
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any

import numpy as np

from uamtool import config
from uamtool.errors import ConfigError, InputError
from uamtool.geometry import Array, matrix_to_quat
from uamtool.vision.calibration.handeye import HandEyeResult, transform_difference
from uamtool.vision.calibration.intrinsics import IntrinsicsResult
from uamtool.vision.camera import PinholeCamera

__all__ = [
    "DEFAULT_TOLERANCES",
    "TOLERANCE_TABLE",
    "CheckItem",
    "CheckReport",
    "check_extrinsics",
    "check_intrinsics",
    "extrinsics_from_yaml",
    "extrinsics_to_yaml",
    "parse_tolerances",
    "tolerances",
]

#: Tolerance keys and defaults: reprojection RMS (px), focal length and principal point (px),
#: extrinsic rotation (deg) and translation (mm).
DEFAULT_TOLERANCES = {"reproj_px": 1.0, "f_px": 5.0, "c_px": 5.0, "rot_deg": 1.0, "trans_mm": 10.0}


#: The tolerances as a table (a batch file's ``tolerance = { rot_deg = 0.5 }``): each > 0.
TOLERANCE_TABLE = config.Table({k: config.optional(config.Number(gt=0.0)) for k in DEFAULT_TOLERANCES})


def tolerances(table: dict[str, Any], ctx: config.Context | str, key: str = "") -> dict[str, float]:
    """A tolerance table checked against :data:`TOLERANCE_TABLE`, over the defaults.

    Raises:
        ConfigError: an unknown key (with the nearest valid one) or a value that is not a number > 0.
    """
    return {**DEFAULT_TOLERANCES, **config.validate(TOLERANCE_TABLE, table, ctx, key)}


def parse_tolerances(specs: list[str]) -> dict[str, float]:
    """``["reproj_px=0.5", "rot_deg=0.5,trans_mm=5"]`` (``--tolerance``) -> tolerances over the defaults.

    Raises:
        ConfigError: ``--tolerance: <key>: <problem>`` for an unknown key, a value that is not a
            number > 0, or a part without ``=``.
    """
    table: dict[str, Any] = {}
    for spec in specs:
        for part in filter(None, (p.strip() for p in spec.split(","))):
            key, sep, value = (t.strip() for t in part.partition("="))
            if not sep:
                raise ConfigError(f"--tolerance: {part!r}: use KEY=VALUE with KEY in {', '.join(DEFAULT_TOLERANCES)}")
            try:
                table[key] = float(value)
            except ValueError:
                table[key] = value  # refused as "must be a number, got '...'"
    return tolerances(table, "--tolerance")


@dataclass(frozen=True)
class CheckItem:
    """One compared quantity: ``value`` must be ``<= tolerance``."""

    case: str
    source: str
    value: float
    tolerance: float
    unit: str
    detail: str = ""

    @property
    def passed(self) -> bool:
        return math.isfinite(self.value) and self.value <= self.tolerance

    def to_dict(self) -> dict[str, Any]:
        return {"case": self.case, "source": self.source, "value": None if not math.isfinite(self.value)
                else round(self.value, 6), "tolerance": self.tolerance, "unit": self.unit, "passed": self.passed,
                "detail": self.detail}


@dataclass
class CheckReport:
    """All items of one ``calib check`` run."""

    name: str
    items: list[CheckItem]
    errors: list[tuple[str, str]]  # (source, message) for inputs that could not be evaluated

    @property
    def passed(self) -> bool:
        return not self.errors and all(i.passed for i in self.items)

    @property
    def n_failed(self) -> int:
        return sum(not i.passed for i in self.items)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "passed": self.passed, "n_items": len(self.items), "n_failed": self.n_failed,
                "n_errors": len(self.errors), "items": [i.to_dict() for i in self.items],
                "errors": [{"source": s, "message": m} for s, m in self.errors]}

    def to_junit_xml(self) -> str:
        """A JUnit-XML ``<testsuites>`` document (one suite, one testcase per item and per error)."""
        suites = ET.Element("testsuites", name="uamtool calib check")
        suite = ET.SubElement(suites, "testsuite", name=self.name, tests=str(len(self.items) + len(self.errors)),
                              failures=str(self.n_failed), errors=str(len(self.errors)))
        for it in self.items:
            tc = ET.SubElement(suite, "testcase", classname=f"calib.{self.name}.{it.source}", name=it.case)
            text = f"{it.case} = {it.value:.6g} {it.unit} (tolerance {it.tolerance:g} {it.unit})"
            if it.detail:
                text += f"; {it.detail}"
            if not it.passed:
                ET.SubElement(tc, "failure", message=text, type="OutOfTolerance").text = text
            else:
                ET.SubElement(tc, "system-out").text = text
        for source, message in self.errors:
            tc = ET.SubElement(suite, "testcase", classname=f"calib.{self.name}.{source}", name="evaluate")
            ET.SubElement(tc, "error", message=message, type="CalibrationError").text = message
        buf = io.BytesIO()
        ET.ElementTree(suites).write(buf, encoding="utf-8", xml_declaration=True)
        return buf.getvalue().decode("utf-8") + "\n"


def check_intrinsics(stored: PinholeCamera, recomputed: IntrinsicsResult, source: str,
                     tol: dict[str, float]) -> list[CheckItem]:
    """Reprojection of the new views with the *stored* intrinsics (board poses refitted), and the
    drift of fx, fy, cx, cy between the stored and the recomputed calibration."""
    from uamtool.vision.calibration.intrinsics import view_reprojection

    errs = [view_reprojection(stored, v)[0] for v, r in zip(recomputed.pattern_views, recomputed.views)
            if r.used and v is not None]
    stored_rms = float(np.sqrt(np.mean(np.square(errs)))) if errs else math.nan
    cam = recomputed.camera
    return [
        CheckItem("reprojection_rms_with_stored", source, stored_rms, tol["reproj_px"], "px",
                  f"{len(errs)} views; recalibrated rms {recomputed.rms_px:.4f} px"),
        CheckItem("fx", source, abs(cam.fx - stored.fx), tol["f_px"], "px", f"stored {stored.fx:.3f} new {cam.fx:.3f}"),
        CheckItem("fy", source, abs(cam.fy - stored.fy), tol["f_px"], "px", f"stored {stored.fy:.3f} new {cam.fy:.3f}"),
        CheckItem("cx", source, abs(cam.cx - stored.cx), tol["c_px"], "px", f"stored {stored.cx:.3f} new {cam.cx:.3f}"),
        CheckItem("cy", source, abs(cam.cy - stored.cy), tol["c_px"], "px", f"stored {stored.cy:.3f} new {cam.cy:.3f}"),
    ]


def check_extrinsics(stored_T_body_cam: Array, recomputed: HandEyeResult, source: str,
                     tol: dict[str, float]) -> list[CheckItem]:
    """Rotation (deg) and translation (mm) between stored and recomputed ``T_body_cam``."""
    rot, trans = transform_difference(stored_T_body_cam, recomputed.T_body_cam)
    detail = f"method {recomputed.method}, {recomputed.n_used} views, spread {recomputed.spread_deg:.3f} deg / " \
             f"{recomputed.spread_mm:.2f} mm"
    return [CheckItem("T_body_cam_rotation", source, rot, tol["rot_deg"], "deg", detail),
            CheckItem("T_body_cam_translation", source, trans, tol["trans_mm"], "mm", detail)]


def extrinsics_to_yaml(result: HandEyeResult, comment: str = "") -> str:
    """YAML text of a camera-to-body calibration (``T_body_cam`` 4x4 rows, plus diagnostics)."""
    T = result.T_body_cam
    q = matrix_to_quat(T[:3, :3])
    rows = "\n".join(f"  - [{', '.join(repr(float(v)) for v in row)}]" for row in T)
    res = result.residuals[result.method]
    head = f"# {comment}\n" if comment else ""
    return (f"{head}# uamtool camera-to-body extrinsics: p_body = T_body_cam p_cam (camera optical frame)\n"
            f"T_body_cam:\n{rows}\n"
            f"translation_m: [{', '.join(repr(float(v)) for v in T[:3, 3])}]\n"
            f"quaternion_wxyz: [{', '.join(repr(float(v)) for v in q)}]\n"
            f"method: {result.method}\n"
            f"spread_deg: {result.spread_deg!r}\nspread_mm: {result.spread_mm!r}\n"
            f"residual_rot_deg_rms: {res['rot_deg_rms']!r}\nresidual_trans_mm_rms: {res['trans_mm_rms']!r}\n"
            f"n_views: {result.n_views}\nn_used: {result.n_used}\n")


def extrinsics_from_yaml(text: str, source: str = "<string>") -> Array:
    """``T_body_cam`` from an extrinsics YAML file (ours, or any mapping with a 4x4 ``T_body_cam``).

    Raises:
        InputError: naming ``source`` when the matrix is missing, not 4x4, or not a rigid transform.
    """
    from uamtool.vision.camera import _safe_yaml

    doc = _safe_yaml(text, source)
    if not isinstance(doc, dict) or "T_body_cam" not in doc:
        raise InputError(f"{source}: no T_body_cam matrix (expected a 4x4 list of rows)")
    raw = doc["T_body_cam"]
    if isinstance(raw, dict):
        raw = raw.get("data")
    try:
        T = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{source}: T_body_cam must be numbers") from None
    if T.size == 16 and T.ndim == 1:
        T = T.reshape(4, 4)
    if T.shape != (4, 4):
        raise InputError(f"{source}: T_body_cam is {'x'.join(map(str, T.shape))}, expected 4x4")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputError(f"{source}: T_body_cam is not a rigid transform (rotation not orthonormal or last row "
                         "not [0, 0, 0, 1])")
    return T
