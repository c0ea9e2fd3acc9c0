"""uamtool.vision: pinhole camera, marker detection, object pose (Section III), calibration.

Pure core: arrays and strings in, arrays and dataclasses out; file I/O lives in the CLI.
The per-frame entry points are :class:`ObjectPoseEstimator` and, for several objects in one frame,
:class:`MultiObjectEstimator` (see :mod:`uamtool.vision.estimator`).
"""

from uamtool.vision.camera import PinholeCamera
from uamtool.vision.estimator import MultiObjectEstimator, ObjectPoseEstimator
from uamtool.vision.markers import MarkerDetections, MarkerDetector, dictionary_from_yaml, get_dictionary
from uamtool.vision.object_model import MarkerModel, ObjectModel
from uamtool.vision.pose import FAILURE_REASONS, PoseConfig, PoseEstimate, estimate_object_pose, object_pose_from_marker
from uamtool.vision.synthetic import project_marker_corners, render_markers

__all__ = [
    "FAILURE_REASONS",
    "MarkerDetections",
    "MarkerDetector",
    "MarkerModel",
    "MultiObjectEstimator",
    "ObjectModel",
    "ObjectPoseEstimator",
    "PinholeCamera",
    "PoseConfig",
    "PoseEstimate",
    "dictionary_from_yaml",
    "estimate_object_pose",
    "get_dictionary",
    "object_pose_from_marker",
    "project_marker_corners",
    "render_markers",
]
