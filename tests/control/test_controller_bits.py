"""The controller's outputs over recorded closed-loop runs, and the documented API's, are the bits
of a recording.

The recording (``data/controller_bits.json``) holds one SHA-256 digest per frame of every output
field (the command, the errors, the joint distances, the phase, stack, status and flags, the
targets and every level's diagnostics, as IEEE bits and text) of eight runs: stacks 1-4 of
Section VI, Section VII's plugging, the vector main task, the one-step corrector, and promoted
joints with a saturated command. Together they pass through the approach, the timed descent,
the main-task form switch, joint promotion, saturation and the transitions of eq. (17), each
with a jittering object pose (a new pose every frame, as vision gives it), roll/pitch rates, a
marker loss and frames without a centroid. The runs integrate the commands, so a difference
shows at its first frame. The recording also holds the digests of the documented API (the task
classes, ``Level.of``, ``solve_priority``) at random states.

It was written by the code of commit 66402ef, before the per-frame path was made leaner, so a
refactor of that path must reproduce it to the bit. The digests depend on the pinned numerical
stack (numpy, Pinocchio, numba, the libm): after a change of those, check ``test_controller.py``
and write the recording again with ``.venv/bin/python tests/control/test_controller_bits.py --write``.
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from control_helpers import random_rotation, reference_scenario, states, visible_point

from uamtool.control import Controller, ControllerConfig, Level, solve_priority, tasks
from uamtool.geometry import make_transform, rpy_to_matrix
from uamtool.model import UamModel

RECORDING = Path(__file__).parent / "data" / "controller_bits.json"
FRAMES = 450  # 18 s at 25 Hz

_EYE = np.eye(4)
CONFIGS = {
    "section6-stack1": lambda: ControllerConfig.section6(stack=1, T_obj_grasp=_EYE),
    "section6-stack2": lambda: ControllerConfig.section6(stack=2, T_obj_grasp=_EYE),
    "section6-stack3": lambda: ControllerConfig.section6(stack=3, T_obj_grasp=_EYE),
    "section6-stack4": lambda: ControllerConfig.section6(stack=4, T_obj_grasp=_EYE),
    "section7-stack4": lambda: ControllerConfig.section7(stack=4, T_obj_grasp=_EYE),
    "section6-stack4-vector": lambda: ControllerConfig.section6(stack=4, T_obj_grasp=_EYE, main_task="vector"),
    "section6-stack4-corrector": lambda: ControllerConfig.section6(stack=4, T_obj_grasp=_EYE, corrector_iterations=1),
    "section6-stack4-promoted-saturated": lambda: ControllerConfig.section6(stack=4, T_obj_grasp=_EYE, joint_on=0.3,
                                                                             joint_off=0.35, max_base_speed=0.1),
}


def _floats(h: Any, values: object) -> None:
    """Feed the IEEE bits of ``values`` (float64, little-endian) to the hash ``h``."""
    a = np.asarray(values, dtype=float).reshape(-1)
    h.update(struct.pack(f"<{a.shape[0]}d", *a.tolist()))


def frame_digest(out: object) -> str:
    """SHA-256 of every field of a :class:`ControlOutput` and of its levels' diagnostics."""
    h = hashlib.sha256()
    _floats(h, [out.t, out.e_p_norm, out.e_o_norm, out.e_o_deg, out.e_s_norm, out.e_g_norm,
                out.joint_limit_distance, out.transition_weight])
    for a in (out.v, out.joint_distances, out.target_position, out.target_velocity):
        _floats(h, a)
    h.update(repr((out.phase, out.stack, out.active_tasks, out.main_task, out.vision_ok, out.hold, out.status,
                   out.gripper_close, out.done, out.critical_joints, out.saturated, out.law is None)).encode())
    if out.law is not None:
        _floats(h, out.law.v)
    for d in out.levels:
        h.update(repr((d.name, d.rows, d.rank, d.damped, d.clamped)).encode())
        _floats(h, [d.sigma_min, d.contribution_norm])
        _floats(h, d.requested)
        _floats(h, d.achieved)
    return h.hexdigest()


def run(model: UamModel, name: str) -> list[str]:
    """The per-frame digests of one recorded run (deterministic inputs, the commands integrated)."""
    state, T = reference_scenario(model)
    ctl = Controller(model, CONFIGS[name]())
    rng = np.random.default_rng(24)
    dt = 0.04
    digests = []
    for k in range(FRAMES):
        t = k * dt
        w = np.array([0.05 * math.sin(1.3 * t), -0.04 * math.cos(0.7 * t)])
        lost = 100 <= k < 112
        T_obj = make_transform(rpy_to_matrix(rng.normal(scale=2e-3, size=3)) @ T[0:3, 0:3],
                               T[0:3, 3] + rng.normal(scale=1e-3, size=3))
        centroid = None if lost or k % 17 == 5 else T_obj[0:3, 3] + rng.normal(scale=1e-3, size=3)
        out = ctl.step(t, state, w, None if lost else T_obj, centroid)
        digests.append(frame_digest(out))
        state = state.advanced(out.v, w, dt, substeps=2)
    return digests


def composed(model: UamModel) -> list[str]:
    """The digests of the documented API at 150 random states: the task classes evaluated (with and
    without a measured gripper pose, scalar and vector, one joint extracted), composed with
    :meth:`Level.of` (gains, satisfied rows) and solved by :func:`solve_priority` (robust and exact)."""
    rng = np.random.default_rng(25)
    W = np.r_[np.ones(4), np.full(model.dof, 10.0)]
    digests = []
    for k, state in enumerate(states(model, 150, 26)):
        T_obj = make_transform(random_rotation(rng), rng.normal(scale=0.5, size=3))
        T_ee = model.end_effector_pose(state) if k % 3 == 0 else None
        centroid = visible_point(model, state, rng)
        if k % 2:
            main = [tasks.GripperPosition(T_obj[0:3, 3], rng.normal(scale=0.05, size=3)).evaluate(model, state, T_ee),
                    tasks.GripperOrientation(T_obj[0:3, 0:3]).evaluate(model, state, T_ee)]
        else:
            main = [tasks.GripperPositionVector(T_obj[0:3, 3]).evaluate(model, state, T_ee),
                    tasks.GripperOrientationVector(T_obj[0:3, 0:3]).evaluate(model, state, T_ee)]
        values = [*main, tasks.FieldOfView((0.0, -0.1)).evaluate(model, state, p_world_centroid=centroid),
                  tasks.CenterOfGravity().evaluate(model, state), tasks.JointLimits().evaluate(model, state),
                  tasks.JointLimit(k % model.dof).evaluate(model, state)]
        levels = [Level.of(*main, gain=1.5, name="main", satisfied=[False] * sum(v.rows for v in main)
                           if k % 4 == 1 else None),
                  Level.of(values[2], gain=2.0, name="fov"), Level.of(values[3], name="cog"),
                  Level.of(values[4], values[5], gain=0.5, name="limits")]
        h = hashlib.sha256()
        for tv in values:
            _floats(h, [tv.sigma])
            for a in (tv.jacobian, tv.error, tv.value, tv.dsigma_dt):
                _floats(h, a)
        for mode in ("robust", "exact"):
            res = solve_priority(levels, rng.normal(scale=0.1, size=2), mode=mode,
                                 weights=W if mode == "robust" else None)
            _floats(h, res.v)
            for d in res.levels:
                h.update(repr((d.name, d.rows, d.rank, d.damped, d.clamped)).encode())
                _floats(h, [d.sigma_min, d.contribution_norm])
                _floats(h, d.requested)
                _floats(h, d.achieved)
        digests.append(h.hexdigest())
    return digests


def test_composed_api_is_the_recorded_bits(model: UamModel) -> None:
    recorded = json.loads(RECORDING.read_text())["composed"]
    got = composed(model)
    first = next((k for k, (a, b) in enumerate(zip(got, recorded, strict=True)) if a != b), None)
    assert first is None, f"composed API: state {first} differs from the recording"


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CONFIGS))
def test_outputs_are_the_recorded_bits(model: UamModel, name: str) -> None:
    recorded = json.loads(RECORDING.read_text())[name]
    got = run(model, name)
    first = next((k for k, (a, b) in enumerate(zip(got, recorded, strict=True)) if a != b), None)
    assert first is None, f"{name}: frame {first} (t = {first * 0.04:.2f} s) differs from the recording"


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    m = UamModel.default()
    RECORDING.parent.mkdir(exist_ok=True)
    RECORDING.write_text(json.dumps({"composed": composed(m)} | {name: run(m, name) for name in CONFIGS}, indent=0)
                         + "\n")
    print(f"wrote {RECORDING}")
