"""The estimator on MuJoCo-rendered frames of the simulator's world (the bar's marker textures)."""

from __future__ import annotations

import numpy as np
import pytest

from uamtool.model import UamModel, UamState
from uamtool.vision import ObjectModel, ObjectPoseEstimator, PinholeCamera

from .helpers import facing_pose, pose_error

mujoco = pytest.importorskip("mujoco")


@pytest.mark.parametrize("q1_deg, both", [(90.0, True), (0.0, False)], ids=["arm-aside", "arm-in-view"])
def test_mujoco_rendered_bar_gives_the_pose_within_1cm_1deg_at_1m(q1_deg, both):
    """Section VI set-up: camera about 1 m from the bar; the estimate matches the world to 1 cm / 1 deg.

    With the arm in view it hides or cuts a marker in some frames (a corner dragged 8 px onto the
    arm's edge): the other marker alone must then give the pose, not a refusal.
    """
    import cv2

    from uamtool.geometry import matrix_to_quat
    from uamtool.sim.world import build_world

    model = UamModel.from_file("section6-quadrotor")
    desc = model.description
    cam = PinholeCamera.from_description(desc.camera)
    est = ObjectPoseEstimator(cam, ObjectModel.from_description(desc.objects["target"]))
    state = UamState([0.0, 0.0, 2.0], [0.0, 0.0, 0.0], np.radians([q1_deg, 60.0, 0.0, 0.0, 0.0, 0.0]))
    T_world_cam = model.camera_pose(state)
    rng = np.random.default_rng(4)
    errs = []
    try:
        renderer = None
        for _ in range(5):
            T_cam_obj = facing_pose(rng, 1.0, 25, 0.08)
            mm = build_world(desc, {"target": T_world_cam @ T_cam_obj}).compile()
            d = mujoco.MjData(mm)
            d.qpos[:3] = state.position
            d.qpos[3:7] = matrix_to_quat(state.R_world_body)
            d.qpos[7:7 + state.q.size] = state.q
            mujoco.mj_forward(mm, d)
            renderer = mujoco.Renderer(mm, desc.camera.height, desc.camera.width)
            renderer.update_scene(d, camera="camera")
            gray = cv2.cvtColor(renderer.render(), cv2.COLOR_RGB2GRAY)
            renderer.close()
            renderer = None
            dets, pose = est.estimate(gray)
            assert pose.ok, (pose.reason, dets.ids)
            if both:
                assert pose.markers_used == (1, 2)
            errs.append(pose_error(T_cam_obj, pose.T_cam_obj))
    except mujoco.FatalError as exc:  # no OpenGL (EGL/OSMesa) on this machine
        pytest.skip(f"MuJoCo cannot render here: {exc}")
    finally:
        if renderer is not None:
            renderer.close()
    errs = np.array(errs)
    assert errs[:, 0].max() < 0.01 and errs[:, 1].max() < 1.0, errs
