"""The closed loop: MuJoCo physics → simulated sensors → the shared Pipeline → flight and arm control.

:class:`Simulation` owns the clock. Physics and the attitude loop run at ``physics_dt`` (1 kHz);
the IMU, motion capture and joint encoders sample at their rates with their noise and latency;
at each camera frame the camera is rendered offscreen (``vision="rendered"``) or the ground-truth
marker corners are projected with pixel noise (``vision="ideal"``), and the frame goes through
:class:`uamtool.pipeline.Pipeline` exactly as ``uamtool replay`` runs it. The law's command goes
to the flight controller (``[ȯ_b, ω_z]``) and the arm servos (``q̇``); roll and pitch come out of
the dynamics and the gyro feeds them back as ϖ.

Calibration faults (``[faults]`` of the scenario, :class:`~uamtool.sim.scenario.CalibrationFaults`):
the world, the renderer and the ideal-vision projection use the vehicle as it really is (camera
mounted at ``T_body_cam @ T_error``, the true intrinsics), the joint encoders read the true
angles plus their offsets, while the pipeline keeps the description's calibration.

Each frame also carries the true task errors (:class:`TrueErrors`): the true gripper pose (or the
pose the true carried object implies, :meth:`Simulation.true_gripper_pose`) against the
controller's own current target placed on the true object pose (docs/design.md, the
``true_e_*`` columns).

Every step is reported to an optional ``sink`` (the recorder, the run writer, the Rerun logger).
Same scenario, stack and seed → the same numbers.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple, Protocol

import cv2
import mujoco
import numpy as np

from uamtool.geometry import Array, invert, make_transform, quat_to_matrix, rotation_angle
from uamtool.model import UamModel
from uamtool.pipeline import CarriedObject, FrameInputs, StepResult, build_pipeline
from uamtool.sim.plant import GroundTruth, Plant
from uamtool.sim.scenario import InitialConditions, Scenario
from uamtool.sim.sensors import DelayedSensor, plan_interval, sample_interval
from uamtool.sim.world import build_world
from uamtool.vision import MarkerDetections
from uamtool.vision.synthetic import project_marker_corners

__all__ = ["FrameRecord", "SimSink", "Simulation", "SimulationSummary", "TrueErrors", "Vision"]

Vision = Literal["rendered", "ideal"]


class TrueErrors(NamedTuple):
    """The main task's error from the simulator's state (NaN while the controller has no target).

    Attributes:
        e_p_norm: m, the true gripper position against the controller's current position target
            placed on the true object pose.
        e_o_deg: deg, the rotation angle between the true gripper orientation and that target's.
    """

    e_p_norm: float
    e_o_deg: float


_NO_TRUE_ERRORS = TrueErrors(math.nan, math.nan)


@dataclass
class FrameRecord:
    """Everything known at one camera frame: the pipeline's result plus the simulator's truth.

    :meth:`Simulation.run` makes one per frame for its sink; without a sink the true errors and the
    carried object's true pose, which only a sink reads, are not computed (NaN and None).
    """

    result: StepResult
    image: Any
    truth: GroundTruth
    T_world_obj_true: Array
    thrust_saturated: bool
    occluded: bool
    wall_s: float
    true_errors: TrueErrors = _NO_TRUE_ERRORS
    T_world_carried_true: Array | None = None  # the carried object's true pose (MuJoCo), when one is carried


class SimSink(Protocol):
    """Receives the simulator's streams (all optional to implement)."""

    def sensor(self, kind: str, t: float, value: Any) -> None: ...
    def frame(self, rec: FrameRecord) -> None: ...


@dataclass
class SimulationSummary:
    """How a run ended."""

    t_end: float
    done: bool
    frames: int
    physics_steps: int
    wall_s: float
    render_s: float
    outcome: dict[str, Any] = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        return self.t_end / self.wall_s if self.wall_s > 0 else math.inf


class Simulation:
    """One scenario, one task stack, one seed.

    Args:
        scenario: the validated scenario.
        stack: a key of ``scenario.stacks`` ("1".."4").
        vision: ``"rendered"`` (MuJoCo offscreen image → ArUco detection) or ``"ideal"``
            (projected ground-truth corners with ``sensors.pixel_noise`` px noise).
        seed: seeds every noise source.
    """

    def __init__(self, scenario: Scenario, stack: str = "1", vision: Vision = "rendered", seed: int = 0) -> None:
        from uamtool.errors import ConfigError
        from uamtool.vision import ObjectModel, PinholeCamera

        if stack not in scenario.stacks:
            raise ConfigError(f"{scenario.source}: stack {stack!r} is not defined (stacks: {', '.join(scenario.stacks)})")
        if vision not in ("rendered", "ideal"):
            raise ConfigError(f"vision must be 'rendered' or 'ideal', got {vision!r}")
        self.scenario, self.stack, self.vision, self.seed = scenario, stack, vision, seed
        self.model: UamModel = scenario.model()
        desc = self.model.description
        self.ic: InitialConditions = scenario.initial_conditions(self.model)
        self.faults = scenario.calibration_faults(self.model.dof)
        #: the vehicle as simulated: the description with the camera where it really is
        self.true_description = self.faults.true_description(desc)
        carried = None
        if scenario.carried:
            T_grasp_carried = invert(desc.objects[scenario.carried].T_obj_grasp)
            carried = {scenario.carried: T_grasp_carried}
        self.world = build_world(self.true_description, {scenario.object: self.ic.T_world_obj},
                                 timestep=scenario.physics_dt, floor_height=scenario.floor_height, carried=carried)
        self.plant = Plant(self.model, self.world)
        self.plant.reset(self.ic.state)
        self._ee_site = self.plant.m.site("ee").id
        self.camera = PinholeCamera.from_description(desc.camera)  # the calibration the estimator uses
        self.true_camera = PinholeCamera.from_description(self.true_description.camera)
        self.T_body_cam_true = self.true_description.camera.T_body_cam
        # the rendered image of the true camera: MuJoCo renders a square-pixel pinhole camera of focal
        # length K_true[1, 1] (its fovy) about the calibrated principal point; the true fx, cx, cy
        # come from one affine resampling K_true K_render^-1 (None without an intrinsics fault)
        self._intrinsics_warp: Array | None = None
        if self.faults.intrinsics_changed:
            K_render = np.array(desc.camera.K, dtype=float)
            K_render[0, 0] = K_render[1, 1] = self.true_description.camera.K[1, 1]
            self._intrinsics_warp = (self.true_description.camera.K @ np.linalg.inv(K_render))[:2]
        self.object_model = ObjectModel.from_description(desc.objects[scenario.object])
        # the carried object's markers are seen too (Section VII): its pose feeds the relative error
        self.carried = CarriedObject.from_description(desc.objects, scenario.carried) if scenario.carried else None
        self.pipeline = build_pipeline(self.model, self.object_model, scenario.controller_config(stack), self.camera,
                                       carried=self.carried)
        self.estimator, self.controller = self.pipeline.estimator, self.pipeline.controller
        self.rng = np.random.default_rng(seed)
        s = scenario.sensors
        self.imu: DelayedSensor[tuple[Array, Array]] = DelayedSensor(s.imu)
        self.mocap: DelayedSensor[Array] = DelayedSensor(s.mocap)
        self.joints: DelayedSensor[Array] = DelayedSensor(s.joints)
        # The first camera frame comes one frame period in; its gyro mean is over (0, period], the
        # window a replay uses too (topics.toml sets t_max_diff to the frame period): no sample at 0.
        self.imu.next_sample = self.imu.period
        self.gyro_bias = self.rng.normal(0.0, s.imu.bias, 3) if s.imu.bias > 0 else np.zeros(3)
        self.frame_period = 1.0 / desc.camera.rate_hz
        # the buffers of the sensor plan and samples of one camera-frame interval (_plan, _sample_sensors)
        self._periods = np.array([self.imu.period, self.mocap.period, self.joints.period])
        self._next_samples = np.zeros(3)
        n = int(math.ceil(self.frame_period / self.plant.dt)) + 4  # the snapshots of one interval at the most
        self._at = np.zeros(n, dtype=np.int64)
        self._rows = np.zeros((3, n), dtype=np.int64)
        self._times = np.zeros((3, n))
        self._counts = np.zeros(3, dtype=np.int64)
        nq, nv = self.plant.m.nq, self.plant.m.nv
        self._cols = np.array([nq + 3, nq + nv + 3, 0, self.plant.arm_qpos.start], dtype=np.int64)
        self._std = np.array([s.imu.noise, s.accel.noise, s.mocap.noise, s.mocap.angle_noise, s.joints.noise])
        dof = self.model.dof
        self._samples = (np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 4)),
                         np.zeros((n, dof)))
        self._renderer: Any = None
        self._gyro_sum = np.zeros(3)
        self._gyro_n = 0
        # faults (scenario [faults]): occlude = [[t0, t1], ...] hides the markers; weak_motors =
        # [[t0, t1, fraction], ...] caps every rotor's thrust at that fraction of the hover thrust
        self._occlusions = [tuple(map(float, w)) for w in scenario.faults.get("occlude", [])]
        self._weak_motors = [tuple(map(float, w)) for w in scenario.faults.get("weak_motors", [])]
        self._max_thrust = self.plant.flight.max_thrust

    # -- sensors ---------------------------------------------------------------------------
    def _plan(self, t: float, next_frame: float, duration: float) -> tuple[int, Array, bool]:
        """The physics steps from ``t`` to the next camera frame (or the end of the run), and the
        sensor samples in them (:func:`~uamtool.sim.sensors.plan_interval`, into this simulation's
        buffers; the sensors' ``next_sample`` advance past them).

        Returns ``(steps, at, frame_due)``: after ``steps`` physics steps the frame is due (or the
        run ends); ``at`` holds the step offsets of the state snapshots the samples need
        (increasing, ``steps`` last: :meth:`Plant.advance`).
        """
        nexts = self._next_samples
        nexts[:] = self.imu.next_sample, self.mocap.next_sample, self.joints.next_sample
        steps, n_at, frame_due = plan_interval(t, self.plant.dt, duration - 1e-9, next_frame, self._periods, nexts,
                                               self._at, self._rows, self._times, self._counts)
        if steps < 0:
            raise RuntimeError(f"sensor plan: more physics steps to the frame at {next_frame} s than planned for")
        self.imu.next_sample, self.mocap.next_sample, self.joints.next_sample = nexts.tolist()
        return steps, self._at[:n_at], frame_due

    def _sample_sensors(self, snaps: Array, sink: SimSink | None) -> None:
        """The IMU, mocap and joint samples that :meth:`_plan` planned, from the plant's snapshots,
        with their noise (:func:`~uamtool.sim.sensors.sample_interval`).

        The noise of the whole interval is one draw of standard normals, in the order IMU gyro,
        IMU accelerometer, mocap position, mocap attitude, joints (``(samples, axes)`` blocks),
        scaled per block: the same numbers, bit for bit, as ``rng.normal(0, std, block)`` per block.
        """
        ni, nm, nj = self._counts.tolist()
        dof = self.model.dof
        z = self.rng.standard_normal(6 * (ni + nm) + dof * nj)
        g, a, p, rv, qt, qj = self._samples
        sample_interval(snaps, self._rows, self._counts, z, self._cols, self.gyro_bias, self._std,
                        self.faults.joint_offsets, g, a, p, rv, qt, qj, self._gyro_sum)
        self._gyro_n += ni
        rows, times = self._rows, self._times
        if sink is not None and ni:
            for tk, gk, ak in zip(times[0, :ni].tolist(), g[:ni].copy(), a[:ni].copy(), strict=True):
                sink.sensor("imu", tk, (gk, ak))
        if nm:
            ts, pos, rotvecs, quats = times[1, :nm].tolist(), p[:nm].copy(), rv[:nm].tolist(), qt[:nm].tolist()
            # the quaternion is made when it is read (_frame)
            self.mocap.extend(zip(ts, zip(pos, quats, rotvecs, strict=True), strict=True))
            if sink is not None:
                for tk, pk, q_true, rvk, r in zip(ts, pos, quats, rotvecs, rows[1, :nm].tolist(), strict=True):
                    sink.sensor("mocap", tk, (pk, perturbed_quaternion(q_true, rvk)))
                    sink.sensor("groundtruth_base", tk, make_transform(quat_to_matrix(q_true), snaps[r, 0:3]))
        if nj:
            ts, q = times[2, :nj].tolist(), qj[:nj].copy()
            self.joints.extend(zip(ts, q, strict=True))
            if sink is not None:
                nq, arm_v = self.plant.m.nq, self.plant.arm_qvel
                for tk, qk, r in zip(ts, q, rows[2, :nj].tolist(), strict=True):
                    sink.sensor("joints", tk, (qk, snaps[r, nq:][arm_v]))

    def _render(self) -> Any:
        if self._renderer is None:
            cam = self.model.description.camera
            self._renderer = mujoco.Renderer(self.plant.m, cam.height, cam.width)
        r = self._renderer
        self.plant.sync_kinematics()
        r.update_scene(self.plant.d, camera="camera")
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        image = cv2.cvtColor(r.render(), cv2.COLOR_RGB2GRAY)  # mono8: what is detected is what is recorded
        if self._intrinsics_warp is not None:
            image = cv2.warpAffine(image, self._intrinsics_warp, (image.shape[1], image.shape[0]),
                                   flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return image

    def true_gripper_pose(self) -> Array:
        """(4, 4) the true gripper pose in the world at the plant's current state (MuJoCo's kinematics).

        With a carried object, the gripper pose its true pose implies (``T_world_obj T_obj_grasp``):
        the error of the carried object at its grasp point, what the plug is judged by.
        """
        if self.scenario.carried:
            return self.true_carried_pose() @ self.model.description.objects[self.scenario.carried].T_obj_grasp
        d = self.plant.d
        mujoco.mj_kinematics(self.plant.m, d)  # the site's pose at the current qpos (Plant.sync_kinematics)
        return make_transform(d.site_xmat[self._ee_site].reshape(3, 3), d.site_xpos[self._ee_site])

    def true_carried_pose(self) -> Array:
        """(4, 4) the carried object's true pose in the world now (its MuJoCo body); needs ``scenario.carried``."""
        self.plant.sync_kinematics()
        body = self.plant.d.body(f"object_{self.scenario.carried}")
        return make_transform(body.xmat.reshape(3, 3), body.xpos)

    def true_errors(self) -> TrueErrors:
        """The main task's true error now: :meth:`true_gripper_pose` against the controller's current
        target (its phase, its trajectory time, its ``T_obj_grasp``) placed on the true object pose.

        Call it after the frame's pipeline step, once the controller has a target.
        """
        ctl = self.controller
        return _true_errors(self.true_gripper_pose(), self.ic.T_world_obj @ ctl.T_obj_grasp, ctl.phases)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- the loop --------------------------------------------------------------------------
    def run(self, sink: SimSink | None = None, progress: Callable[[float, float], None] | None = None) -> SimulationSummary:
        """Run until the mission is done or ``scenario.duration``; returns the summary."""
        wall0 = time.perf_counter()
        render_s = 0.0
        plant = self.plant
        duration = self.scenario.duration
        next_frame = self.frame_period  # the first frame once every sensor has delivered a sample
        frames = steps = 0
        done = False
        last_output: Any = None
        done_at: float | None = None
        try:
            while plant.time < duration - 1e-9:
                steps_to, at, frame_due = self._plan(plant.time, next_frame, duration)
                snaps = plant.advance(steps_to, at)
                steps += steps_to
                self._sample_sensors(snaps, sink)
                if not frame_due:
                    break
                t = plant.time
                w0 = time.perf_counter()
                # the pipeline sees the frame time as recorded (integer ns), as a replay will
                rec = self._frame(round(t * 1e9) / 1e9, _truth_of(snaps[-1], plant), truths=sink is not None)
                render_s += rec.wall_s
                plant.command(rec.result.command)
                if rec.result.output.gripper_close and not plant.gripper_closed:
                    plant.close_gripper(True)
                if sink is not None:
                    sink.frame(rec)
                last_output = rec.result.output
                frames += 1
                next_frame += self.frame_period
                if progress is not None:
                    progress(t, time.perf_counter() - w0)
                if last_output.done and done_at is None:
                    done_at = t
                if done_at is not None and t >= done_at + 0.5:  # let the gripper close, then stop
                    done = True
                    break
        finally:
            self.close()
        wall = time.perf_counter() - wall0
        return SimulationSummary(t_end=plant.time, done=done, frames=frames, physics_steps=steps, wall_s=wall,
                                 render_s=render_s, outcome={"done_at": done_at})

    def _frame(self, t: float, truth: GroundTruth, truths: bool = True) -> FrameRecord:
        """One camera frame: the sensors' latest samples, the image or the ideal corners, the pipeline
        step; with ``truths`` also the true errors and the carried object's true pose."""
        w0 = time.perf_counter()
        mocap = self.mocap.latest(t)
        joints = self.joints.latest(t)
        if mocap is not None:  # rebuilt from the quaternion the recording stores, as a replay does
            p, q_true, rv = mocap[1]
            T_world_body = make_transform(quat_to_matrix(perturbed_quaternion(q_true, rv)), p)
        else:
            T_world_body = make_transform(truth.R_world_body, truth.position)
        q = joints[1] if joints is not None else truth.q
        omega = self._gyro_sum / self._gyro_n if self._gyro_n else truth.omega_body
        self._gyro_sum[:] = 0.0
        self._gyro_n = 0
        occluded = any(a <= t < b for a, b in self._occlusions)
        weak = [f for a, b, f in self._weak_motors if a <= t < b]
        self.plant.flight.max_thrust = min(weak) * self.plant.flight.hover_thrust if weak else self._max_thrust
        image = None
        detections = None
        T_world_obj_true = self.ic.T_world_obj
        if self.vision == "rendered":
            image = self._render()
            if occluded:
                image = np.full_like(image, 128)
        elif occluded:
            detections = MarkerDetections.empty()
        else:
            T_world_body_true = make_transform(truth.R_world_body, truth.position)
            T_cam_world = invert(T_world_body_true @ self.T_body_cam_true)
            detections = project_marker_corners(self.true_camera, self.object_model, T_cam_world @ T_world_obj_true,
                                                noise_px=self.scenario.sensors.pixel_noise, rng=self.rng)
            if self.carried is not None:  # the held object's markers, in the same detections
                T_world_ee = T_world_body_true @ self.model.arm(truth.q).T_body_ee
                held = project_marker_corners(self.true_camera, self.carried.model,
                                              T_cam_world @ T_world_ee @ self.carried.T_ee_obj,
                                              noise_px=self.scenario.sensors.pixel_noise, rng=self.rng)
                detections = MarkerDetections(np.concatenate([detections.ids, held.ids]),
                                              np.concatenate([detections.corners, held.corners]))
        inputs = FrameInputs(t=t, T_world_body=T_world_body, q=q, omega_body=omega, image=image, detections=detections)
        result = self.pipeline.step(inputs)
        has_target = truths and result.output is not None and math.isfinite(result.output.e_p_norm)
        true_errors = self.true_errors() if has_target else _NO_TRUE_ERRORS
        saturated = self.plant.saturated_steps > 0  # at any physics step since the previous frame
        self.plant.saturated_steps = 0
        return FrameRecord(result=result, image=image, truth=truth, T_world_obj_true=T_world_obj_true,
                           thrust_saturated=saturated, occluded=occluded, wall_s=time.perf_counter() - w0,
                           true_errors=true_errors,
                           T_world_carried_true=self.true_carried_pose() if truths and self.scenario.carried else None)


def _true_errors(T_world_ee: Array, T_world_final: Array, phases: Any) -> TrueErrors:
    """``T_world_ee`` against the current target of ``phases`` (a :class:`~uamtool.control.phases.MissionPhases`:
    its own :meth:`~uamtool.control.phases.MissionPhases.target`) for the final pose ``T_world_final``."""
    target = phases.target(T_world_final[:3, 3], T_world_final[:3, :3])
    d = T_world_ee[:3, 3] - target.position
    e_p = math.sqrt(float(d @ d))
    e_o = math.degrees(rotation_angle(target.rotation.T @ T_world_ee[:3, :3]))
    return TrueErrors(e_p, e_o)


def _truth_of(snap: Array, plant: Plant) -> GroundTruth:
    """The :class:`GroundTruth` of one snapshot ``[qpos, qvel, sensordata]`` of :meth:`Plant.advance`
    (views of it: :meth:`PhysicsLoop.run` returns fresh snapshots). The attitude is MuJoCo's own
    rotation matrix of its unit quaternion (``mju_quat2Mat``)."""
    nq = plant.m.nq
    qpos, qvel = snap[:nq], snap[nq:nq + plant.m.nv]
    R = np.empty((3, 3))
    mujoco.mju_quat2Mat(R.reshape(9), qpos[3:7])
    return GroundTruth(qpos[0:3], R, qvel[0:3], qvel[3:6], qpos[plant.arm_qpos], qvel[plant.arm_qvel])


def perturbed_quaternion(q_true: list[float], rotvec: list[float]) -> Array:
    """Unit quaternion (w, x, y, z), ``w >= 0``, of ``exp(S(rotvec)) R(q_true)``: a noisy attitude."""
    w, x, y, z = q_true
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    a, b, c = rotvec
    angle = math.sqrt(a * a + b * b + c * c)
    k = math.sin(0.5 * angle) / angle if angle > 1e-15 else 0.5
    dw, a, b, c = math.cos(0.5 * angle), a * k, b * k, c * k
    q = np.array([dw * w - (a * x + b * y + c * z), dw * x + w * a + (b * z - c * y),  # dq (x) q
                  dw * y + w * b + (c * x - a * z), dw * z + w * c + (a * y - b * x)])
    q /= math.sqrt(float(q @ q))
    return -q if q[0] < 0.0 else q
