"""Shared set-up for the vision tests: the section-6 camera and target bar, a 2x2 marker plate."""

from __future__ import annotations

import numpy as np

from uamtool.geometry import Array, invert, make_transform, rotation_angle, rpy_to_matrix
from uamtool.model.description import load_description
from uamtool.vision import ObjectModel, PinholeCamera

DESCRIPTION = load_description("section6-quadrotor")
CAMERA = PinholeCamera.from_description(DESCRIPTION.camera)
BAR = ObjectModel.from_description(DESCRIPTION.objects["target"])
PLATE = ObjectModel.from_markers(
    [(i, 0.08, make_transform(np.eye(3), [x, y, 0.0]))
     for i, (x, y) in enumerate([(-0.1, 0.1), (0.1, 0.1), (0.1, -0.1), (-0.1, -0.1)])],
    name="plate", dictionary="DICT_4X4_50")


def facing_pose(rng: np.random.Generator, distance: float = 1.0, tilt_deg: float = 30.0,
                offset: float = 0.1) -> Array:
    """A random T_cam_obj with the object's z axis towards the camera, tilted up to ``tilt_deg``."""
    tilt = np.radians(tilt_deg)
    R = rpy_to_matrix([np.pi + rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt), rng.uniform(-np.pi, np.pi)])
    return make_transform(R, [rng.uniform(-offset, offset), rng.uniform(-offset, offset), distance])


def pose_error(T_true: Array, T_est: Array) -> tuple[float, float]:
    """(translation error in m, rotation error in degrees)."""
    E = invert(T_true) @ T_est
    return float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])), float(np.degrees(rotation_angle(E[:3, :3])))
