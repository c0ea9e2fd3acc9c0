"""The per-frame pipeline shared by ``simulate`` and ``replay`` (docs/design.md "The pipeline").

For each camera frame: detect markers → multi-marker PnP (``T_cam_obj``) → compose with the
camera extrinsics and the measured base pose (``T_world_obj``, the markers' 3-D centroid) →
ϖ from the gyro (:func:`varpi_from_gyro`, the one place this conversion is written) → the
task-priority controller → a :class:`StepResult`. Pure: no I/O, no clock other than
``time.perf_counter`` for the stage durations.

With a *carried* object (the bar held in the gripper, Section VII) the same image gives its pose
too (:class:`~uamtool.vision.MultiObjectEstimator`, each object from its own marker ids). With
``ControllerConfig.relative`` the main task's error is then the measured pose of the carried
object in the observed object's frame against the goal (docs/math.md S.4.5): the controller is
given the *effective* object pose ``T_world_ee · T_ee_carried · T_obj_carried_meas^-1``, under which
its kinematic gripper error is that relative error. When the carried object is not seen the error
comes from the kinematics as without it; ``StepResult.error_source`` says which.

Simulate and replay build their :class:`Pipeline` with the same factory, :func:`build_pipeline`,
and feed it the same :class:`FrameInputs`; given the same inputs they produce the same numbers.
The estimator and the controller are typed by what the pipeline calls (:class:`PoseEstimator`,
:class:`FrameController`), which ``uamtool.vision.ObjectPoseEstimator`` and
``uamtool.control.Controller`` provide.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uamtool.control import Controller, ControllerConfig, ControlOutput
from uamtool.errors import InputError
from uamtool.geometry import Array, invert, matrix_to_rpy, rotation_angle
from uamtool.model import UamModel, UamState
from uamtool.vision import (MarkerDetections, MultiObjectEstimator, ObjectModel, ObjectPoseEstimator, PinholeCamera,
                            PoseEstimate)

__all__ = ["CarriedObject", "ERROR_SOURCES", "FrameController", "FrameInputs", "Measurement", "Pipeline",
           "PoseEstimator", "StepResult", "build_estimator", "build_pipeline", "measure", "varpi_from_gyro"]

#: Values of ``StepResult.error_source`` (the ``error_source`` column): where the main task's error
#: came from at that frame.
ERROR_SOURCES = {
    "relative": "the measured pose of the carried object in the observed object's frame (both seen in the image)",
    "kinematic": "the measured object pose composed with the arm kinematics and the camera extrinsics",
}


def varpi_from_gyro(R_world_body: ArrayLike, omega_body: ArrayLike) -> Array:
    """ϖ = [ω_x, ω_y] of ω_world = R_world_body ω_body: the uncontrolled roll/pitch rates (docs/math.md S.1.2).

    The gyro measures ω in the body frame; the law compensates the world-frame rates.
    """
    w = np.asarray(R_world_body, dtype=float) @ np.asarray(omega_body, dtype=float)
    return w[:2].copy()


class PoseEstimator(Protocol):
    """What the pipeline needs of an object pose estimator (``uamtool.vision.ObjectPoseEstimator``)."""

    @property
    def model(self) -> ObjectModel: ...

    def estimate(self, image: NDArray[Any]) -> tuple[MarkerDetections, PoseEstimate]: ...

    def estimate_from_detections(self, detections: MarkerDetections) -> PoseEstimate: ...


class FrameController(Protocol):
    """What the pipeline needs of a controller (``uamtool.control.Controller``)."""

    def step(self, t: float, state: UamState, varpi: ArrayLike, T_world_obj: ArrayLike | None = None,
             p_centroid: ArrayLike | None = None) -> ControlOutput: ...


@dataclass(frozen=True)
class CarriedObject:
    """An object held rigidly in the gripper whose markers the camera sees (the bar of Section VII).

    Attributes:
        model: its markers.
        T_ee_obj: (4, 4) its nominal pose in the end-effector frame (the grasp:
            ``T_obj_grasp^-1`` of its description).
    """

    model: ObjectModel
    T_ee_obj: Array

    @classmethod
    def from_description(cls, objects: Any, name: str) -> CarriedObject:
        """The object ``name`` of a vehicle description's ``objects``, held at its grasp pose."""
        obj = objects[name]
        return cls(ObjectModel.from_description(obj), invert(obj.T_obj_grasp))


@dataclass(frozen=True)
class Measurement:
    """What the stateless half of a frame produced: the detected markers and the object pose.

    It depends on the frame alone (no tracking, no controller state), so worker processes may
    compute it (:func:`measure`) and the main process feed it to :meth:`Pipeline.step` in frame
    order; it pickles.

    Attributes:
        detections: every marker detected in the frame (those of the carried object too).
        pose: the observed object's pose.
        carried_pose: the carried object's pose, when the estimator has one
            (:func:`build_estimator` with ``carried``); None otherwise.
    """

    detections: MarkerDetections | None = None
    pose: PoseEstimate | None = None
    carried_pose: PoseEstimate | None = None


def measure(estimator: PoseEstimator, image: NDArray[Any] | None = None,
            detections: MarkerDetections | None = None) -> Measurement:
    """Detection and pose of one frame: from the image, else from given detections, else nothing.

    With a :class:`~uamtool.vision.MultiObjectEstimator` of two objects (:func:`build_estimator`
    with ``carried``) the second object's pose is ``carried_pose``.
    """
    if isinstance(estimator, MultiObjectEstimator) and len(estimator.names) > 1:
        carried = estimator.names[1]
        if image is not None:
            dets, poses = estimator.estimate_all(image)
        elif detections is not None:
            dets, poses = detections, estimator.estimate_all_from_detections(detections)
        else:
            return Measurement()
        return Measurement(dets, poses[estimator.primary], poses[carried])
    if image is not None:
        return Measurement(*estimator.estimate(image))
    if detections is not None:
        return Measurement(detections, estimator.estimate_from_detections(detections))
    return Measurement()


@dataclass
class FrameInputs:
    """What the pipeline needs for one camera frame.

    Attributes:
        t: frame time (s).
        T_world_body: measured base pose (mocap/odometry), 4x4.
        q: measured arm joint positions (rad).
        omega_body: body angular rate from the IMU gyro, averaged over the frame interval (rad/s, in B).
        image: the camera image (gray or BGR), or None when ``detections`` are given (ideal vision)
            or no image is available (marker lost).
        detections: already-detected markers (``uamtool.vision.MarkerDetections``), instead of an image.
    """

    t: float
    T_world_body: Array
    q: Array
    omega_body: Array
    image: NDArray[Any] | None = None
    detections: MarkerDetections | None = None


@dataclass
class StepResult:
    """What one pipeline step produced; drivers record it, metrics and reports read it."""

    t: float
    state: UamState
    varpi: Array
    pose: PoseEstimate | None
    detections: MarkerDetections | None
    T_world_obj: Array | None
    output: ControlOutput | None  # None for a vision-only step (no vehicle state)
    durations: dict[str, float] = field(default_factory=dict)
    carried_pose: PoseEstimate | None = None  # the carried object's estimate (None without one)
    T_world_carried: Array | None = None  # its accepted world pose (camera extrinsics and base pose)
    error_source: str = "kinematic"  # a key of ERROR_SOURCES

    @property
    def command(self) -> Array:
        """The law's output v* (a vision-only step has none)."""
        if self.output is None:
            raise ValueError("a vision-only step (no vehicle state) has no command")
        return self.output.v

    @property
    def vision_ok(self) -> bool:
        return self.T_world_obj is not None or (self.output is None and self.pose is not None and self.pose.ok)

    def row(self, stack: str) -> dict[str, Any]:
        """One ``timeseries.parquet`` row with docs/design.md's column names (NaN where not computed)."""
        out, nan = self.output, float("nan")
        nu = self.state.q.size
        v = out.v if out is not None else np.full(4 + nu, nan)
        row: dict[str, Any] = {
            "t": self.t,
            "stack": stack,
            "phase": out.phase if out is not None else "vision-only",
            "active_tasks": ",".join(out.active_tasks) if out is not None else "",
            **{k: getattr(out, k) if out is not None else nan
               for k in ("e_p_norm", "e_o_norm", "e_o_deg", "e_s_norm", "e_g_norm", "joint_limit_distance")},
            "cmd_vx": v[0], "cmd_vy": v[1], "cmd_vz": v[2], "cmd_wz": v[3],
            **{f"cmd_dq{i + 1}": v[4 + i] for i in range(nu)},
            "vision_ok": self.vision_ok,
            "n_markers": 0 if self.pose is None else int(self.pose.n_markers),
            "marker_ids": "" if self.detections is None else ",".join(str(int(i)) for i in self.detections.ids),
            "vision_reason": "" if self.pose is None else self.pose.reason,
            "vision_prior": bool(self.vision_ok and self.pose is not None and not self.pose.ok),
            "reprojection_rms_px": nan if self.pose is None else float(self.pose.rms_px),
            "error_source": self.error_source,
            "carried_vision_ok": self.T_world_carried is not None,
            "carried_n_markers": 0 if self.carried_pose is None else int(self.carried_pose.n_markers),
            "varpi_x": self.varpi[0], "varpi_y": self.varpi[1],
            "base_x": self.state.position[0], "base_y": self.state.position[1], "base_z": self.state.position[2],
            "base_roll": self.state.rpy[0], "base_pitch": self.state.rpy[1], "base_yaw": self.state.rpy[2],
            **{f"q{i + 1}": self.state.q[i] for i in range(nu)},
        }
        if out is not None:
            row.update({
                "gripper_close": bool(out.gripper_close), "done": bool(out.done), "holding": bool(out.hold),
                "main_task": out.main_task, "saturated": bool(out.saturated),
                "transition_weight": out.transition_weight,
                "critical_joints": ",".join(str(j + 1) for j in out.critical_joints),
                "target_x": out.target_position[0], "target_y": out.target_position[1],
                "target_z": out.target_position[2],
            })
        return row


class Pipeline:
    """Estimator + controller, called once per camera frame by every driver.

    Build one with :func:`build_pipeline`.

    Args:
        model: the UAM model (camera extrinsics ``T_body_cam`` come from its description unless given).
        estimator: the pose estimator of the observed object (with ``carried``, one that also
            estimates the carried object: :func:`build_estimator` with ``carried``).
        controller: the task-priority controller.
        T_body_cam: camera-to-body extrinsics overriding the description's (e.g. from ``calib``).
        carried: the object held in the gripper whose markers the camera sees, or None.
        relative: with ``carried``, make the main task's error the measured pose of the carried
            object relative to the observed one whenever both are seen (docs/math.md S.4.5);
            :func:`build_pipeline` takes it from ``ControllerConfig.relative``.
    """

    def __init__(self, model: UamModel, estimator: PoseEstimator, controller: FrameController,
                 T_body_cam: ArrayLike | None = None,
                 prior_gate: tuple[float, float] = (0.05, 5.0), prior_max_age: float = 1.0, *,
                 carried: CarriedObject | None = None, relative: bool = False) -> None:
        self.model = model
        self.estimator = estimator
        self.controller = controller
        self.T_body_cam = model.T_body_cam if T_body_cam is None else np.asarray(T_body_cam, dtype=float)
        self.centroid_obj = np.asarray(estimator.model.centroid(), dtype=float)
        self._centroid_h = np.append(self.centroid_obj, 1.0)
        self.prior_gate = prior_gate
        self.prior_max_age = prior_max_age
        if carried is not None and not (isinstance(estimator, MultiObjectEstimator)
                                        and carried.model.name in estimator.names[1:2]):
            raise InputError(f"pipeline: the carried object {carried.model.name!r} needs an estimator of both "
                             "objects (build_estimator(obj, camera, carried=...))")
        self.carried = carried
        self.relative = bool(relative)
        self._last: tuple[float, Array] | None = None  # (t, T_world_obj) of the last accepted pose
        self._last_carried: tuple[float, Array] | None = None  # the same for the carried object

    def with_camera(self, camera: PinholeCamera, T_body_cam: ArrayLike | None = None) -> Pipeline:
        """A pipeline for another camera model (new intrinsics in a log) with the same object and controller.

        The controller, and so its state, is shared; the pose tracking starts afresh.
        """
        carried = None if self.carried is None else self.carried.model
        return Pipeline(self.model, build_estimator(self.estimator.model, camera, carried=carried), self.controller,
                        T_body_cam=T_body_cam, prior_gate=self.prior_gate, prior_max_age=self.prior_max_age,
                        carried=self.carried, relative=self.relative)

    def _accept(self, t: float, pose: PoseEstimate | None, T_world_cam: Array) -> Array | None:
        """:meth:`_track` of the observed object's pose."""
        T, self._last = self._track(t, pose, T_world_cam, self._last)
        return T

    def _track(self, t: float, pose: PoseEstimate | None, T_world_cam: Array,
               last: tuple[float, Array] | None) -> tuple[Array | None, tuple[float, Array] | None]:
        """``T_world_obj`` of a trusted pose, or of an untrusted best guess that agrees with the last
        accepted pose ``last`` (within ``prior_gate`` m / deg, at most ``prior_max_age`` s old); and
        the new last accepted pose.

        The estimator refuses a pose it cannot disambiguate from one frame: a single small marker
        (``ambiguous``, the planar IPPE ambiguity) or two markers that disagree
        (``inconsistent_markers``, typically one partly occluded by the arm). Tracking resolves
        both: the guess consistent with the recent past is taken, anything else is dropped.
        """
        if pose is None:
            return None, last
        T_world_obj = T_world_cam @ pose.T_cam_obj
        if pose.ok:
            return T_world_obj, (t, T_world_obj)
        if (pose.reason not in ("ambiguous", "inconsistent_markers") or last is None
                or t - last[0] > self.prior_max_age):
            return None, last
        T_prev = last[1]
        dp = float(np.linalg.norm(T_world_obj[:3, 3] - T_prev[:3, 3]))
        da = float(np.degrees(rotation_angle(T_prev[:3, :3].T @ T_world_obj[:3, :3])))
        if dp < self.prior_gate[0] and da < self.prior_gate[1]:
            return T_world_obj, (t, T_world_obj)
        return None, last

    def observe(self, t: float, image: NDArray[Any] | None, nu: int,
                measurement: Measurement | None = None) -> StepResult:
        """Vision only (a log without vehicle state): detection and ``T_cam_obj``, no control.

        ``measurement``, when given, is this frame's :func:`measure` result computed elsewhere.
        """
        t0 = time.perf_counter()
        m = measurement if measurement is not None else measure(self.estimator, image)
        detections, pose = m.detections, m.pose
        detect = 0.0 if pose is None else float(pose.t_detect_s)
        nan3 = np.full(3, np.nan)
        return StepResult(t, UamState(nan3, nan3, np.full(nu, np.nan)), np.full(2, np.nan), pose, detections, None,
                          None, {"detect": detect, "pose": max(0.0, time.perf_counter() - t0 - detect), "control": 0.0},
                          m.carried_pose)

    def step(self, inputs: FrameInputs, measurement: Measurement | None = None) -> StepResult:
        """Run detection → pose → control on one frame.

        ``measurement``, when given, is :func:`measure` of this frame computed elsewhere (a worker
        process); the result is then the same as if the pipeline had measured it itself.
        """
        t0 = time.perf_counter()
        if measurement is None:
            measurement = measure(self.estimator, inputs.image, inputs.detections)
        detections, pose = measurement.detections, measurement.pose
        t1 = time.perf_counter()
        T_world_body = np.asarray(inputs.T_world_body, dtype=float)
        R = T_world_body[:3, :3]
        state = UamState(T_world_body[:3, 3], matrix_to_rpy(R), inputs.q)
        varpi = varpi_from_gyro(R, inputs.omega_body)
        T_world_cam = T_world_body @ self.T_body_cam
        T_world_obj = self._accept(inputs.t, pose, T_world_cam)
        p_centroid = None if T_world_obj is None else (T_world_obj @ self._centroid_h)[:3]
        T_world_carried = None
        if self.carried is not None:
            T_world_carried, self._last_carried = self._track(inputs.t, measurement.carried_pose, T_world_cam,
                                                              self._last_carried)
        T_world_target, source = T_world_obj, "kinematic"
        if self.relative and T_world_obj is not None and T_world_carried is not None:
            T_world_target, source = self.effective_object_pose(state, T_world_obj, T_world_carried), "relative"
        output = self.controller.step(inputs.t, state, varpi, T_world_target, p_centroid)
        t2 = time.perf_counter()
        detect = 0.0 if pose is None else float(pose.t_detect_s)
        durations = {"detect": detect, "pose": max(0.0, (t1 - t0) - detect), "control": t2 - t1}
        return StepResult(inputs.t, state, varpi, pose, detections, T_world_obj, output, durations,
                          measurement.carried_pose, T_world_carried, source)

    def effective_object_pose(self, state: UamState, T_world_obj: Array, T_world_carried: Array) -> Array:
        """``T_world_ee(x) · T_ee_carried · T_obj_carried^-1`` (docs/math.md S.4.5).

        ``T_obj_carried = T_world_obj^-1 T_world_carried`` is the carried object's measured pose in
        the observed object's frame; the camera extrinsics and the base pose cancel in it. Placed
        at this pose, the observed object has the carried one where the arm kinematics put it,
        so the controller's gripper error (kinematic gripper against ``T_world_obj_eff · T_obj_grasp``)
        is the measured relative error.
        """
        assert self.carried is not None
        T_obj_carried = invert(T_world_obj) @ T_world_carried
        return self.model.end_effector_pose(state) @ self.carried.T_ee_obj @ invert(T_obj_carried)


def build_estimator(obj: ObjectModel, camera: PinholeCamera, *,
                    carried: ObjectModel | None = None) -> ObjectPoseEstimator | MultiObjectEstimator:
    """The estimator :func:`build_pipeline` gives its pipeline (worker processes build their own here).

    With ``carried``, a :class:`~uamtool.vision.MultiObjectEstimator` of ``obj`` (primary) and
    ``carried``; :func:`measure` then fills ``Measurement.carried_pose``.
    """
    if carried is None:
        return ObjectPoseEstimator(camera, obj)
    return MultiObjectEstimator(camera, [obj, carried])


def build_pipeline(model: UamModel, obj: ObjectModel, config: ControllerConfig, camera: PinholeCamera, *,
                   T_body_cam: ArrayLike | None = None, carried: CarriedObject | None = None) -> Pipeline:
    """The pipeline of one vehicle, one observed object and one controller configuration.

    Both drivers build theirs here: the simulator from the scenario, replay from the log's topic map.

    Args:
        model: the UAM model.
        obj: the marker layout of the observed object.
        config: the controller configuration (stack, gains...); ``config.relative`` turns on the
            relative error when ``carried`` is given (without it the error stays kinematic).
        camera: the camera model the images come from.
        T_body_cam: camera extrinsics overriding the vehicle description's.
        carried: the object held in the gripper whose markers are seen (Section VII), or None.
    """
    estimator = build_estimator(obj, camera, carried=None if carried is None else carried.model)
    return Pipeline(model, estimator, Controller(model, config), T_body_cam=T_body_cam, carried=carried,
                    relative=config.relative)
