"""The Rerun scene of a run: vehicle, arm, gripper, camera, object poses, errors and timing.

:class:`SceneLogger` is what the simulator and replay call once per control step; it writes a
``scene.rrd`` file (or streams to a viewer with ``connect=URL``). :func:`from_run_dir` replays a
finished run directory into a recording (``uamtool report --rerun``). The entity paths and
timelines are listed in ``docs/rerun.md`` and in :data:`ENTITY_PATHS`.

Timelines: ``sim_time`` (duration, s since the start of the run) always; ``log_time``
(timestamp, Unix s) when the caller passes the log's receive time (replay); without it Rerun
stamps rows with its own wall-clock ``log_time``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from uamtool.model.rotors import rotor_layout

__all__ = ["ENTITY_PATHS", "TIMELINES", "SceneLogger", "default_blueprint", "from_run_dir"]

#: Every entity path a full recording has (docs/rerun.md).
ENTITY_PATHS = {
    "world": "ViewCoordinates (z up, right-handed), static",
    "world/ground": "the ground grid, static",
    "world/vehicle": "Transform3D T_world_body",
    "world/vehicle/base": "Boxes3D and rotor points of the multirotor base (body frame), static",
    "world/vehicle/arm": "LineStrips3D through the arm joint origins (body frame)",
    "world/vehicle/arm/joints": "Points3D at the joint origins",
    "world/vehicle/gripper": "Transform3D T_body_ee",
    "world/vehicle/gripper/axes": "Arrows3D of the gripper frame, static",
    "world/vehicle/camera": "Transform3D T_body_cam (optical frame), static",
    "world/vehicle/camera/image": "Pinhole (K, resolution, RDF), static; Image when given",
    "world/vehicle/camera/image/corners": "Points2D of the detected marker corners (px)",
    "world/object/estimate": "Transform3D T_world_obj of the vision estimate",
    "world/object/estimate/box": "Boxes3D of the object, static",
    "world/object/groundtruth": "Transform3D T_world_obj of the ground truth",
    "world/object/groundtruth/box": "Boxes3D of the object, static",
    "status/stack": "TextDocument: active stack, phase, active tasks",
    "plots/errors/<name>": "Scalars: e_p_norm, e_o_deg, e_s_norm, e_g_norm, joint_limit_distance (and any other)",
    "plots/timing/<stage>": "Scalars: stage latency in ms (decode, detect, pose, control, write, total; extra columns such as render)",
}
TIMELINES = ("sim_time", "log_time")

_ERROR_COLORS = {"e_p_norm": [214, 39, 40], "e_o_deg": [31, 119, 180], "e_s_norm": [44, 160, 44],
                 "e_g_norm": [148, 103, 189], "joint_limit_distance": [140, 86, 75]}


def default_blueprint() -> Any:
    """3D view of the world, the camera image, the error and timing plots."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="world", name="world"),
                         rrb.TextDocumentView(origin="status/stack", name="stack"), row_shares=[5, 1]),
            rrb.Vertical(
                rrb.Spatial2DView(origin="world/vehicle/camera/image", name="camera"),
                rrb.TimeSeriesView(origin="plots/errors", name="task errors"),
                rrb.TimeSeriesView(origin="plots/timing", name="timing [ms]"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _transform(T: ArrayLike) -> Any:
    import rerun as rr

    T = np.asarray(T, dtype=float)
    return rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])


class SceneLogger:
    """Logs a UAM scene step by step into a Rerun recording.

    Example::

        with SceneLogger("runs/x/scene.rrd", model) as scene:
            for step in steps:
                scene.log_step(t, state, image=img, corners=corners, T_world_obj_est=T_est,
                               T_world_obj_gt=T_gt, errors={"e_p_norm": 0.1}, stack="4", phase="approach")

    Args:
        path: the ``.rrd`` file to write (written when the logger closes), or None with ``connect``.
        model: a :class:`uamtool.model.UamModel` to draw the arm, gripper and camera (None: base only).
        connect: a gRPC URL of a running viewer (``rerun+http://127.0.0.1:9876/proxy``) instead of a file.
        object_size: the object's box (x, y, z) in m (default: the model's first object).
        recording_id: fixes the recording id (reproducible files); default a random one.
        stack: the stack label shown in ``status/stack`` when a step does not give one.

    Drivers holding a pipeline ``StepResult`` call :meth:`log_result` (replay) or
    :meth:`log_frame` (the simulator's ``FrameRecord``) instead of :meth:`log_step`.
    """

    def __init__(self, path: str | Path | None, model: Any = None, *, connect: str | None = None,
                 object_size: ArrayLike | None = None, recording_id: str | None = None,
                 application_id: str = "uamtool", blueprint: bool = True, stack: str | None = None) -> None:
        import rerun as rr

        if path is None and connect is None:
            raise ValueError("SceneLogger needs a path or connect=URL")
        self.path = Path(path) if path is not None else None
        self.model = model
        self.stack = stack
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self._tmp: Path | None = None
        self._connect = connect
        if connect is not None:
            self.rec.connect_grpc(connect)
        else:
            assert self.path is not None
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp = self.path.with_name(f".{self.path.name}.part")
            self.rec.save(self._tmp)
        if blueprint:
            self.rec.send_blueprint(default_blueprint())
        if object_size is None and model is not None and model.description.objects:
            object_size = next(iter(model.description.objects.values())).size
        self._object_size = np.asarray(object_size if object_size is not None else [0.5, 0.03, 0.03], dtype=float)
        self._closed = False
        self._status: str | None = None
        self._static()

    # -- static part ----------------------------------------------------------------------------
    def _static(self) -> None:
        import rerun as rr

        rec = self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        g = np.linspace(-2, 2, 9)
        lines = [[[x, -2, 0], [x, 2, 0]] for x in g] + [[[-2, y, 0], [2, y, 0]] for y in g]
        rec.log("world/ground", rr.LineStrips3D(lines, colors=[[180, 180, 180]], radii=0.002), static=True)
        base_half = [0.25, 0.25, 0.05]
        rotor_pts = rotor_layout("quad-x", 0.4, np.array(base_half))[0] + [0.0, 0.0, 0.05]
        if self.model is not None:
            d = self.model.description
            rotor_pts = d.rotors.positions + [0.0, 0.0, 0.05]
            base_half = list(np.asarray(d.base.size, dtype=float) / 2)
        rec.log("world/vehicle/base", rr.Boxes3D(half_sizes=[base_half], colors=[[90, 90, 90]]), static=True)
        rec.log("world/vehicle/base/rotors", rr.Points3D(rotor_pts, radii=0.06, colors=[[60, 60, 200]]), static=True)
        rec.log("world/vehicle/gripper/axes",
                rr.Arrows3D(vectors=np.eye(3) * 0.08, colors=[[255, 0, 0], [0, 255, 0], [0, 0, 255]]), static=True)
        half = self._object_size / 2
        rec.log("world/object/estimate/box", rr.Boxes3D(half_sizes=[half], colors=[[255, 140, 0]]), static=True)
        rec.log("world/object/groundtruth/box", rr.Boxes3D(half_sizes=[half], colors=[[0, 200, 0]]), static=True)
        if self.model is not None:
            cam = self.model.description.camera
            rec.log("world/vehicle/camera", _transform(cam.T_body_cam), static=True)
            rec.log("world/vehicle/camera/image",
                    rr.Pinhole(image_from_camera=cam.K, resolution=[cam.width, cam.height],
                               camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.3), static=True)
        for name, color in _ERROR_COLORS.items():
            rec.log(f"plots/errors/{name}", rr.SeriesLines(colors=[color], names=[name]), static=True)

    # -- per step ---------------------------------------------------------------------------------
    def set_time(self, t: float, log_time: float | None = None) -> None:
        """Set ``sim_time`` (s) and, when given, ``log_time`` (Unix s) for what is logged next."""
        self.rec.set_time("sim_time", duration=float(t))
        if log_time is not None and np.isfinite(log_time):
            self.rec.set_time("log_time", timestamp=float(log_time))

    def log_step(self, t: float, state: Any = None, *, image: ArrayLike | None = None,
                 corners: ArrayLike | None = None, T_world_obj_est: ArrayLike | None = None,
                 T_world_obj_gt: ArrayLike | None = None, errors: Mapping[str, float] | None = None,
                 timing: Mapping[str, float] | None = None, stack: str | None = None, phase: str | None = None,
                 active_tasks: str | None = None, log_time: float | None = None) -> None:
        """Log one control step.

        Args:
            t: simulation / replay time in s (``sim_time``).
            state: a :class:`uamtool.model.UamState` (vehicle pose and joint positions), or None.
            image: the camera image (H, W) or (H, W, 3), uint8.
            corners: detected marker corners in px, (N, 4, 2) or (M, 2).
            T_world_obj_est, T_world_obj_gt: object poses (4, 4); None skips.
            errors: task-error norms by name (``e_p_norm`` …).
            timing: stage latencies in s by stage name (logged in ms).
            stack, phase, active_tasks: shown as text in ``status/stack``.
            log_time: the log's receive time in Unix s (replay), for the ``log_time`` timeline.
        """
        import rerun as rr

        rec = self.rec
        self.set_time(t, log_time)
        if state is not None:
            rec.log("world/vehicle", _transform(state.T_world_body))
            if self.model is not None and len(state.q) == self.model.dof:
                links = self.model.link_poses(state.q)
                T_body_ee = self.model.arm(state.q).T_body_ee
                pts = np.array([self.model.description.arm.links[0].T_parent_joint[:3, 3]] + [T[:3, 3] for T in links]
                               + [T_body_ee[:3, 3]])
                rec.log("world/vehicle/arm", rr.LineStrips3D([pts], colors=[[230, 160, 20]], radii=0.012))
                rec.log("world/vehicle/arm/joints", rr.Points3D(pts[1:-1], radii=0.02, colors=[[40, 40, 40]]))
                rec.log("world/vehicle/gripper", _transform(T_body_ee))
        if image is not None:
            rec.log("world/vehicle/camera/image", rr.Image(np.asarray(image)))
        if corners is not None:
            c = np.asarray(corners, dtype=float).reshape(-1, 2)
            rec.log("world/vehicle/camera/image/corners", rr.Points2D(c, radii=3.0, colors=[[255, 0, 255]]))
        if T_world_obj_est is not None:
            rec.log("world/object/estimate", _transform(T_world_obj_est))
        if T_world_obj_gt is not None:
            rec.log("world/object/groundtruth", _transform(T_world_obj_gt))
        if stack is not None or phase is not None or active_tasks is not None:
            text = f"stack: {stack if stack is not None else '-'}\nphase: {phase if phase is not None else '-'}"
            if active_tasks is not None:
                text += f"\nactive tasks: {active_tasks}"
            if text != self._status:  # only changes: the text stays shown until the next one
                rec.log("status/stack", rr.TextDocument(text))
                self._status = text
        for name, value in (errors or {}).items():
            if value is not None and np.isfinite(value):
                rec.log(f"plots/errors/{name}", rr.Scalars(float(value)))
        for name, value in (timing or {}).items():
            if value is not None and np.isfinite(value):
                rec.log(f"plots/timing/{name}", rr.Scalars(float(value) * 1e3))

    def log_result(self, result: Any, *, image: ArrayLike | None = None, T_world_obj_gt: ArrayLike | None = None,
                   stack: str | None = None, log_time: float | None = None) -> None:
        """Log a pipeline ``StepResult`` (``uamtool.pipeline``): state, detections, estimate, errors, timing.

        Duck-typed on the result's ``t``, ``state``, ``detections.corners``, ``T_world_obj``,
        ``durations`` and ``output`` (``phase``, ``active_tasks``, ``e_*_norm``, ``e_o_deg``,
        ``joint_limit_distance``), so replay and simulate log the same way.
        """
        out = getattr(result, "output", None)
        errors = {name: getattr(out, name, None) for name in _ERROR_COLORS} if out is not None else {}
        errors = {k: float(v) for k, v in errors.items() if isinstance(v, (int, float, np.floating)) and v is not None}
        det = getattr(result, "detections", None)
        corners = getattr(det, "corners", None) if det is not None else None
        tasks = getattr(out, "active_tasks", None)
        self.log_step(float(result.t), getattr(result, "state", None), image=image,
                      corners=corners if corners is not None and len(corners) else None,
                      T_world_obj_est=getattr(result, "T_world_obj", None), T_world_obj_gt=T_world_obj_gt,
                      errors=errors, timing=dict(getattr(result, "durations", {}) or {}),
                      stack=stack if stack is not None else self.stack, phase=getattr(out, "phase", None),
                      active_tasks=",".join(tasks) if isinstance(tasks, (list, tuple)) else tasks, log_time=log_time)

    def log_frame(self, rec: Any) -> None:
        """Log a simulator ``FrameRecord`` (``uamtool.sim.simulation``): its result, image and true object pose."""
        self.log_result(rec.result, image=getattr(rec, "image", None),
                        T_world_obj_gt=getattr(rec, "T_world_obj_true", None))

    def log_series(self, entity: str, t: ArrayLike, values: ArrayLike, log_time: ArrayLike | None = None) -> None:
        """Log a whole scalar series at once (``send_columns``) on ``sim_time`` (and ``log_time``)."""
        import rerun as rr

        t = np.asarray(t, dtype=float)
        v = np.asarray(values, dtype=float)
        ok = np.isfinite(v) & np.isfinite(t)
        indexes = [rr.TimeColumn("sim_time", duration=t[ok])]
        if log_time is not None:
            lt = np.asarray(log_time, dtype=float)[ok]
            if np.all(np.isfinite(lt)):
                indexes.append(rr.TimeColumn("log_time", timestamp=lt))
        if ok.any():
            self.rec.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=v[ok]))

    # -- closing ------------------------------------------------------------------------------
    def close(self) -> Path | None:
        """Flush and close; the ``.rrd`` appears under its name only now (atomic rename)."""
        if self._closed:
            return self.path
        self._closed = True
        try:
            self.rec.flush()
        except RuntimeError as exc:  # streaming to a viewer that never answered
            from uamtool.errors import InputError

            self.rec.disconnect()
            raise InputError(f"cannot stream to the Rerun viewer at {self._connect} ({exc}); start it with "
                             "`rerun` first, or write a file instead of --rerun-connect") from None
        self.rec.disconnect()
        if self._tmp is not None and self.path is not None:
            self._tmp.replace(self.path)
        return self.path

    def abort(self) -> None:
        """Close without keeping the file."""
        if self._closed:
            return
        self._closed = True
        self.rec.disconnect()
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> SceneLogger:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def from_run_dir(run_dir: str | Path, path: str | Path | None = None, model: Any = None,
                 recording_id: str | None = None) -> Path:
    """Write the Rerun recording of a finished run directory (default ``<run_dir>/scene.rrd``).

    Uses only the run files: the state columns (``base_*``, ``q1..qN``) pose the vehicle and arm,
    ``poses/*.tum`` the object, the error columns and ``timing.parquet`` the plots.
    """
    from uamtool.model import UamModel, UamState
    from uamtool.metrics.timing import STAGES, normalize_stage_columns
    from uamtool.io.rundir.reader import load_run

    run = load_run(run_dir)
    target = Path(path) if path is not None else run.path / "scene.rrd"
    if model is None:
        vehicle = run.vehicle
        try:
            model = UamModel.from_file(vehicle) if vehicle else UamModel.default()
        except Exception:  # an unknown vehicle name must not stop the recording; draw the default
            model = UamModel.default()
    ts = run.timeseries
    cols = set(ts.columns)
    t = ts["t"].to_numpy(dtype=float)
    log_time = ts["log_time"].to_numpy(dtype=float) if "log_time" in cols else None
    qcols = [f"q{i + 1}" for i in range(model.dof)]
    has_state = {"base_x", "base_y", "base_z"} <= cols
    has_q = all(c in cols for c in qcols)

    def _pose_lookup(traj: Any) -> Any:
        if traj is None or len(traj) == 0:
            return None
        T = traj.matrices
        return lambda tt: T[min(np.searchsorted(traj.stamps, tt + 1e-9, side="right") - 1, len(T) - 1)] \
            if tt >= traj.stamps[0] - 1e-9 else None

    est = _pose_lookup(run.estimate)
    gt = _pose_lookup(run.groundtruth)
    with SceneLogger(target, model, recording_id=recording_id) as scene:
        get = {c: ts[c].to_numpy() for c in cols}
        last_status = None
        for k in range(len(t)):
            state = None
            if has_state:
                rpy = [float(get[c][k]) if c in get else 0.0 for c in ("base_roll", "base_pitch", "base_yaw")]
                q = [float(get[c][k]) for c in qcols] if has_q else []
                state = UamState(position=[get["base_x"][k], get["base_y"][k], get["base_z"][k]], rpy=rpy,
                                 q=q if has_q else np.zeros(0))
            status = tuple(str(get[c][k]) if c in get else None for c in ("stack", "phase", "active_tasks"))
            new_status = status != last_status
            last_status = status
            scene.log_step(float(t[k]), state,
                           T_world_obj_est=est(t[k]) if est else None, T_world_obj_gt=gt(t[k]) if gt else None,
                           stack=status[0] if new_status else None, phase=status[1] if new_status else None,
                           active_tasks=status[2] if new_status else None,
                           log_time=float(log_time[k]) if log_time is not None else None)
        for name in ("e_p_norm", "e_o_deg", "e_s_norm", "e_g_norm", "joint_limit_distance"):
            if name in cols:
                scene.log_series(f"plots/errors/{name}", t, ts[name].to_numpy(dtype=float), log_time)
        if run.timing is not None and "t" in run.timing.columns:
            tm = normalize_stage_columns({c: run.timing[c].to_numpy() for c in run.timing.columns})
            tt = np.asarray(tm.pop("t"), dtype=float)
            total = np.zeros(len(tt))
            for stage, v in tm.items():
                v = np.asarray(v, dtype=float)
                scene.log_series(f"plots/timing/{stage}", tt, v * 1e3)
                if stage in STAGES:  # the pipeline's own stages; a simulator's render is extra
                    total += np.nan_to_num(v)
            if any(s in tm for s in STAGES):
                scene.log_series("plots/timing/total", tt, total * 1e3)
    return target
