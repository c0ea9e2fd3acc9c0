"""Control-step speed: uamtool's full control step against pink and mink on the same arm.

Usage::

    .venv/bin/python benchmarks/bench_control.py [--steps 10000] [--seed 0]

(it needs the ``bench`` extra: ``pip install -e .[bench]`` brings pink, mink and their QP solvers).

Times, per step, over ``--steps`` states (median and 99th percentile, microseconds):

* ``uamtool Controller.step``: the whole per-frame controller (stack 4 of Section VI): the five
  tasks (gripper position and orientation, FoV, CoG, joint limits), the stack state machines,
  the robust hierarchical law with roll/pitch compensation, the (17) transition and the output.
* ``uamtool task classes + solve_priority``: only the five tasks and the robust law (eqs. 13-16),
  as a user composes them: one ``evaluate`` per task class, one ``Level.of(...)`` per priority
  level, :func:`solve_priority`; on a vehicle of its own, so that it never finds the kinematics
  the controller computed for the same state in the vehicle's cache.
* ``pink``: ``Configuration`` (forward kinematics) + ``solve_ik`` with a FrameTask on the
  gripper, a ComTask (horizontal), a PostureTask (mid-range joints) and pink's default
  configuration/velocity limits, QP solver daqp.
* ``mink``: ``Configuration.update`` + ``solve_ik`` with the same three tasks and a
  ConfigurationLimit, daqp, on a MuJoCo model of the same chain.

The peers control the same 10 velocities ``[o_b_dot, omega_z, q_dot]``: the arm of the Section VI
vehicle (the model's DH table, masses, limits) on a base with 3 prismatic joints and a yaw joint.
They have no FoV task and no roll/pitch compensation (their solvers cannot express either), so
they solve a smaller problem. The states come from a kinematic closed-loop run of the reference
grasp (docs/math.md S.6.2) with noise. The methods are timed interleaved (each state through every
method in turn) so that a shared machine's drifting load affects them alike; the garbage
collector is off while timing.
"""

from __future__ import annotations

import argparse
import gc
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uamtool.control import Controller, ControllerConfig, Level, solve_priority, tasks
from uamtool.geometry import make_transform, skew
from uamtool.model import UamModel, UamState
from uamtool.model.kinematics import revolute_joint_model


def reference_states(model: UamModel, steps: int, seed: int) -> tuple[list[UamState], np.ndarray]:
    """States along the S.6.2 grasp (kinematic closed loop at 25 Hz), perturbed, ``steps`` of them."""
    from scipy.linalg import expm

    q0 = model.q_initial
    state = UamState(np.array([0.70, 0.45, 1.05]) - model.arm(q0).T_body_ee[0:3, 3], [0, 0, 0], q0)
    T_grasp = make_transform(expm(skew([0.03, -0.04, 0.08])) @ model.end_effector_pose(state)[0:3, 0:3], np.zeros(3))
    ctl = Controller(model, ControllerConfig.section6(stack=4, T_obj_grasp=np.eye(4)))
    path = []
    for k in range(650):
        out = ctl.step(k * 0.04, state, [0.0, 0.0], T_grasp, np.zeros(3))
        path.append(state)
        if out.done:
            break
        state = state.advanced(out.v, [0.0, 0.0], 0.04)
    rng = np.random.default_rng(seed)
    lo, hi = model.joint_limits
    out_states = []
    for i in range(steps):
        s = path[i % len(path)]
        out_states.append(UamState(s.position + rng.normal(scale=1e-3, size=3),
                                   s.rpy + np.r_[rng.normal(scale=0.02, size=2), 0.0],
                                   np.clip(s.q + rng.normal(scale=1e-3, size=model.dof), lo, hi)))
    return out_states, T_grasp


def timed(fns: dict[str, object], items: list) -> dict[str, tuple[np.ndarray, np.ndarray]]:  # type: ignore[type-arg]
    """Per-call wall time and thread CPU time (us) of every ``fn(item)``, interleaved.

    For each item all methods run one after the other (in a rotating order), so that the load of
    a shared machine, which drifts over seconds, hits every method alike. 200 warm-up items first.
    The CPU time leaves out the time the thread waited for a core (preemption).
    """
    names = list(fns)
    for it in items[:200]:
        for name in names:
            fns[name](it)  # type: ignore[operator]
    wall = {k: np.empty(len(items)) for k in names}
    cpu = {k: np.empty(len(items)) for k in names}
    gc.collect()
    gc.disable()
    try:
        clock, tclock = time.perf_counter_ns, time.thread_time_ns
        for i, it in enumerate(items):
            for j in range(len(names)):
                name = names[(i + j) % len(names)]
                fn = fns[name]
                c0 = tclock()
                t0 = clock()
                fn(it)  # type: ignore[operator]
                wall[name][i] = clock() - t0
                cpu[name][i] = tclock() - c0
    finally:
        gc.enable()
    return {k: (wall[k] / 1e3, cpu[k] / 1e3) for k in names}


def base_and_arm_pinocchio(model: UamModel):  # type: ignore[no-untyped-def]
    """A Pinocchio model: prismatic x, y, z and yaw joints, then the arm (same DH, masses, limits)."""
    import pinocchio as pin

    arm = model.description.arm
    m = pin.Model()
    parent = 0
    big = np.array([1e3])
    for name, jm in (("base_x", pin.JointModelPX()), ("base_y", pin.JointModelPY()), ("base_z", pin.JointModelPZ()),
                     ("base_yaw", pin.JointModelRZ())):
        parent = m.addJoint(parent, jm, pin.SE3.Identity(), name, max_effort=big, max_velocity=big,
                            min_config=np.array([-10.0]), max_config=np.array([10.0]))
    m.appendBodyToJoint(parent, pin.Inertia(model.description.base.mass, np.zeros(3), 0.1 * np.eye(3)),
                        pin.SE3.Identity())
    for link in arm.links:
        M = link.T_parent_joint
        parent = m.addJoint(parent, revolute_joint_model(link.axis), pin.SE3(M[:3, :3], M[:3, 3]),
                            link.joint, max_effort=big, max_velocity=np.array([link.max_rate]),
                            min_config=np.array([link.q_low]), max_config=np.array([link.q_high]))
        m.appendBodyToJoint(parent, pin.Inertia(link.mass, link.com, link.inertia), pin.SE3.Identity())
    T = arm.T_flange_ee
    m.addFrame(pin.Frame("ee", parent, 0, pin.SE3(T[:3, :3], T[:3, 3]), pin.FrameType.OP_FRAME))
    return m


def base_and_arm_mjcf(model: UamModel) -> str:
    """The same chain as MJCF for MuJoCo/mink."""
    from uamtool.geometry import matrix_to_quat

    arm = model.description.arm
    xml = ['<mujoco><compiler angle="radian"/><worldbody><body name="base">',
           '<joint name="base_x" type="slide" axis="1 0 0"/><joint name="base_y" type="slide" axis="0 1 0"/>',
           '<joint name="base_z" type="slide" axis="0 0 1"/><joint name="base_yaw" type="hinge" axis="0 0 1"/>',
           f'<inertial pos="0 0 0" mass="{model.description.base.mass}" diaginertia="0.1 0.1 0.1"/>']
    for i, link in enumerate(arm.links):
        M, c, ax, inertia = link.T_parent_joint, link.com, link.axis, link.inertia
        q = matrix_to_quat(M[:3, :3])
        xml.append(f'<body name="link{i + 1}" pos="{M[0, 3]} {M[1, 3]} {M[2, 3]}" quat="{q[0]} {q[1]} {q[2]} {q[3]}">'
                   f'<joint name="joint{i + 1}" type="hinge" axis="{ax[0]} {ax[1]} {ax[2]}" '
                   f'range="{link.q_low} {link.q_high}" limited="true"/>'
                   f'<inertial pos="{c[0]} {c[1]} {c[2]}" mass="{link.mass}" fullinertia="{inertia[0, 0]} '
                   f'{inertia[1, 1]} {inertia[2, 2]} {inertia[0, 1]} {inertia[0, 2]} {inertia[1, 2]}"/>')
    T = arm.T_flange_ee
    qe = matrix_to_quat(T[:3, :3])
    xml.append(f'<site name="ee" pos="{T[0, 3]} {T[1, 3]} {T[2, 3]}" quat="{qe[0]} {qe[1]} {qe[2]} {qe[3]}"/>')
    xml.append("</body>" * arm.dof + "</body></worldbody></mujoco>")
    return "".join(xml)


def peer_q(state: UamState) -> np.ndarray:
    """Peer configuration ``[x, y, z, yaw, q]`` (roll and pitch are not in the peers' models)."""
    return np.r_[state.position, state.rpy[2], state.q]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    model = UamModel.default()
    states, T_grasp = reference_states(model, args.steps, args.seed)
    rng = np.random.default_rng(args.seed + 1)
    varpi = [rng.normal(scale=0.05, size=2) for _ in states]
    items = list(zip(states, varpi, strict=True))
    fns: dict[str, object] = {}

    # uamtool: the full controller
    ctl = Controller(model, ControllerConfig.section6(stack=4, T_obj_grasp=np.eye(4)))
    clock = iter(np.arange(len(items) + 400) * 0.04)  # one camera frame per call
    centroid = np.zeros(3)
    fns["uamtool Controller.step (stack 4)"] = lambda it: ctl.step(next(clock), it[0], it[1], T_grasp, centroid)

    # uamtool: the five task classes + the law, as a user composes them, on a vehicle of its own: the
    # kinematics of the last state are cached per vehicle, and the methods see the same states
    user = UamModel.default()
    p_t = np.array([0.0, 0.0, 0.1])
    W = np.r_[np.ones(4), np.full(model.dof, 10.0)]
    pos, ori = tasks.GripperPosition(p_t), tasks.GripperOrientation(T_grasp[:3, :3])
    fov, cog, lim = tasks.FieldOfView((0.0, -0.1)), tasks.CenterOfGravity(), tasks.JointLimits()

    def reference(it: tuple[UamState, np.ndarray]) -> np.ndarray:
        s = it[0]
        levels = [Level.of(pos.evaluate(user, s), ori.evaluate(user, s), name="main"),
                  Level.of(fov.evaluate(user, s, p_world_centroid=centroid), name="fov"),
                  Level.of(cog.evaluate(user, s), name="cog"), Level.of(lim.evaluate(user, s), name="joint_limits")]
        return solve_priority(levels, it[1], weights=W).v

    fns["uamtool task classes + solve_priority"] = reference

    # pink
    import pink
    from pink.tasks import ComTask, FrameTask, PostureTask

    pm = base_and_arm_pinocchio(model)
    pdata = pm.createData()
    cfg0 = pink.Configuration(pm, pdata, peer_q(states[0]))
    ee_task = FrameTask("ee", position_cost=1.0, orientation_cost=1.0)
    ee_task.set_target(cfg0.get_transform_frame_to_world("ee").copy())
    com_task = ComTask(cost=[1.0, 1.0, 0.0])
    com_task.set_target(np.zeros(3))
    posture = PostureTask(cost=1e-2)
    posture.set_target(np.r_[np.zeros(4), 0.5 * (model.description.arm.q_low + model.description.arm.q_high)])
    ptasks = [ee_task, com_task, posture]

    def pink_step(it: tuple[UamState, np.ndarray]) -> np.ndarray:
        cfg = pink.Configuration(pm, pdata, peer_q(it[0]), copy_data=False)
        return pink.solve_ik(cfg, ptasks, dt=0.04, solver="daqp", safety_break=False)

    fns["pink solve_ik (3 tasks + limits, daqp)"] = pink_step

    # mink
    import mink
    import mujoco

    mj = mujoco.MjModel.from_xml_string(base_and_arm_mjcf(model))
    mcfg = mink.Configuration(mj, peer_q(states[0]))
    mee = mink.FrameTask("ee", "site", position_cost=1.0, orientation_cost=1.0)
    mee.set_target(mcfg.get_transform_frame_to_world("ee", "site"))
    mcom = mink.ComTask(cost=[1.0, 1.0, 0.0])
    mcom.set_target(np.zeros(3))
    mpost = mink.PostureTask(mj, cost=1e-2)
    mpost.set_target(np.r_[np.zeros(4), 0.5 * (model.description.arm.q_low + model.description.arm.q_high)])
    mtasks = [mee, mcom, mpost]
    mlimits = [mink.ConfigurationLimit(mj)]

    def mink_step(it: tuple[UamState, np.ndarray]) -> np.ndarray:
        mcfg.update(peer_q(it[0]))
        return mink.solve_ik(mcfg, mtasks, dt=0.04, solver="daqp", limits=mlimits)

    fns["mink solve_ik (3 tasks + limits, daqp)"] = mink_step
    results = timed(fns, items)

    # consistency: the peer models are the same arm
    cfg = pink.Configuration(pm, pdata, peer_q(states[5]))
    mcfg.update(peer_q(states[5]))
    s5 = UamState(states[5].position, [0.0, 0.0, states[5].rpy[2]], states[5].q)
    p_ref = model.end_effector_pose(s5)[:3, 3]
    err_pink = np.abs(cfg.get_transform_frame_to_world("ee").translation - p_ref).max()
    err_mink = np.abs(mcfg.get_transform_frame_to_world("ee", "site").translation() - p_ref).max()

    print(f"# {args.steps} steps, seed {args.seed}; python {platform.python_version()}, numpy {np.__version__}, "
          f"pin {__import__('pinocchio').__version__}, mujoco {mujoco.__version__}, "
          f"pink {getattr(pink, '__version__', '?')}; {platform.processor() or platform.machine()}")
    print(f"# peer models agree with uamtool's gripper position to {max(err_pink, err_mink):.1e} m")
    print("| method | wall median (us) | wall p99 (us) | CPU median (us) | CPU p99 (us) |")
    print("|---|---|---|---|---|")
    for name, (wall, cpu) in results.items():
        print(f"| {name} | {np.median(wall):.1f} | {np.percentile(wall, 99):.1f} | {np.median(cpu):.1f} | "
              f"{np.percentile(cpu, 99):.1f} |")
    for col, label in ((0, "wall"), (1, "CPU")):
        ours = float(np.median(results["uamtool Controller.step (stack 4)"][col]))
        core_med = float(np.median(results["uamtool task classes + solve_priority"][col]))
        mink_med = float(np.median(results["mink solve_ik (3 tasks + limits, daqp)"][col]))
        pink_med = float(np.median(results["pink solve_ik (3 tasks + limits, daqp)"][col]))
        print(f"{label}: pink median {pink_med:.1f} us, mink median {mink_med:.1f} us; against mink: "
              f"Controller.step {mink_med / ours:.2f}x faster, task classes + solve_priority "
              f"{mink_med / core_med:.2f}x faster")


if __name__ == "__main__":
    main()
