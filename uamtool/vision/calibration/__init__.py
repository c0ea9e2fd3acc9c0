"""Camera calibration: intrinsics from patterns, camera-to-body hand-eye against mocap, CI checks."""

from uamtool.vision.calibration.check import (
    DEFAULT_TOLERANCES,
    CheckItem,
    CheckReport,
    check_extrinsics,
    check_intrinsics,
    extrinsics_from_yaml,
    extrinsics_to_yaml,
    parse_tolerances,
)
from uamtool.vision.calibration.handeye import (
    HAND_EYE_METHODS,
    ROBOT_WORLD_METHODS,
    HandEyeResult,
    ax_xb_residuals,
    calibrate_hand_eye,
)
from uamtool.vision.calibration.intrinsics import IntrinsicsResult, ViewResult, calibrate_from_views, calibrate_intrinsics
from uamtool.vision.calibration.patterns import CalibrationPattern, PatternView

__all__ = [
    "DEFAULT_TOLERANCES",
    "HAND_EYE_METHODS",
    "ROBOT_WORLD_METHODS",
    "CalibrationPattern",
    "CheckItem",
    "CheckReport",
    "HandEyeResult",
    "IntrinsicsResult",
    "PatternView",
    "ViewResult",
    "ax_xb_residuals",
    "calibrate_from_views",
    "calibrate_hand_eye",
    "calibrate_intrinsics",
    "check_extrinsics",
    "check_intrinsics",
    "extrinsics_from_yaml",
    "extrinsics_to_yaml",
    "parse_tolerances",
]
