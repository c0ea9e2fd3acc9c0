"""What the controller returns for one camera frame."""

from __future__ import annotations

from typing import NamedTuple

from uamtool.control.law import LevelDiagnostics, PriorityResult
from uamtool.geometry import Array

__all__ = ["ControlOutput"]


class ControlOutput(NamedTuple):
    """One control step. Error fields are NaN when they cannot be computed (no object yet, no
    marker centroid). Names of the error fields are the ``timeseries.parquet`` columns of docs/design.md.

    Attributes:
        t: time of the step (s).
        v: (n,) the command ``v* = [o_b_dot (m/s, world), omega_z (rad/s, world), q_dot (rad/s)]``
            to apply until the next step (zero-order hold). Convert omega_z for the autopilot
            with ``omega_body* = R_b^T [varpi; omega_z]`` (docs/conventions.md).
        phase: ``"approach"``, ``"grasp"`` / ``"plug"`` (the timed descent) or ``"done"``.
        stack: the stack label, ``"1"``..``"4"`` or ``"custom"``.
        active_tasks: the tasks in the stack this step, highest priority first, e.g.
            ``("position", "orientation", "fov")``, with promoted joints first
            (``"joint_limit_3"``); empty while holding.
        main_task: ``"scalar"`` or ``"vector"`` (the form of the main task, docs/math.md S.2.6).
        e_p_norm: ``||e_p||`` (m) to the current (moving) target.
        e_o_norm: ``||e_o||`` of the quaternion error (= sin(theta~/2)).
        e_o_deg: rotation angle theta~ (deg).
        e_s_norm: ``||e_c||`` on the normalised image plane (the paper's e_s).
        e_g_norm: ``||e_g||`` (m), horizontal CoG offset.
        joint_limit_distance: ``min_k d_k`` (0 at a limit, 0.5 at mid-range).
        joint_distances: (nu,) the ``d_k``.
        law: the law's :class:`PriorityResult` (None while holding); see :attr:`levels`.
        vision_ok: whether an object pose was given this step.
        hold: True when the controller is holding (no object pose): the command decays to
            hover (zero velocity) through eq. (17) and the trajectory time is paused.
        status: one human-readable line on what the controller is doing.
        gripper_close: True from the step the grasp (plug) is declared done; close the gripper
            (release the plug). Same as ``done``.
        done: the mission is complete.
        transition_weight: ``exp(-(t - t_s)/tau)`` of the running transition (0 when none).
        critical_joints: 0-based joints promoted to the top of the stack.
        saturated: the safety limits scaled the command down.
        target_position: (3,) the main task's position target ``o_e*(t)`` (m, world), NaN if none.
        target_velocity: (3,) its velocity (m/s).
    """

    t: float
    v: Array
    phase: str
    stack: str
    active_tasks: tuple[str, ...]
    main_task: str
    e_p_norm: float
    e_o_norm: float
    e_o_deg: float
    e_s_norm: float
    e_g_norm: float
    joint_limit_distance: float
    joint_distances: Array
    law: PriorityResult | None
    vision_ok: bool
    hold: bool
    status: str
    gripper_close: bool
    done: bool
    transition_weight: float
    critical_joints: tuple[int, ...]
    saturated: bool
    target_position: Array
    target_velocity: Array

    @property
    def levels(self) -> tuple[LevelDiagnostics, ...]:
        """The law's per-level diagnostics (:class:`LevelDiagnostics`), in stack order (the main
        task is one level named ``"main"``); empty while holding. Computed on first access."""
        return () if self.law is None else self.law.levels

    @property
    def active_tasks_label(self) -> str:
        """``active_tasks`` joined with commas, the ``active_tasks`` column of docs/design.md."""
        return ",".join(self.active_tasks)

    def row(self) -> dict[str, object]:
        """This step as the control columns of ``timeseries.parquet`` (docs/design.md).

        Keys: ``t, stack, phase, active_tasks, e_p_norm, e_o_norm, e_o_deg, e_s_norm, e_g_norm,
        joint_limit_distance, cmd_vx, cmd_vy, cmd_vz, cmd_wz, cmd_dq1..cmd_dqN, vision_ok``
        (the driver adds ``n_markers`` and the state columns).
        """
        out: dict[str, object] = {
            "t": self.t, "stack": self.stack, "phase": self.phase, "active_tasks": self.active_tasks_label,
            "e_p_norm": self.e_p_norm, "e_o_norm": self.e_o_norm, "e_o_deg": self.e_o_deg,
            "e_s_norm": self.e_s_norm, "e_g_norm": self.e_g_norm, "joint_limit_distance": self.joint_limit_distance,
            "cmd_vx": float(self.v[0]), "cmd_vy": float(self.v[1]), "cmd_vz": float(self.v[2]),
            "cmd_wz": float(self.v[3]),
        }
        for k in range(4, self.v.shape[0]):
            out[f"cmd_dq{k - 3}"] = float(self.v[k])
        out["vision_ok"] = self.vision_ok
        return out
