"""Configuration of the :class:`~uamtool.control.controller.Controller` (one frozen dataclass)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from uamtool.errors import ConfigError

__all__ = ["STACK_PRESETS", "ControllerConfig"]

#: The four stack configurations of Section VI, highest priority first (below any promoted
#: joint-limit component): (1) [p, o]; (2) plus FoV; (3) plus CoG; (4) plus joint limits.
STACK_PRESETS: dict[int, tuple[str, ...]] = {
    1: ("main",),
    2: ("main", "fov"),
    3: ("main", "fov", "cog"),
    4: ("main", "fov", "cog", "joint_limits"),
}


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller needs besides the vehicle model. SI units (m, rad, s).

    Stack and gains:
        stack: Section VI stack preset 1..4 (:data:`STACK_PRESETS`).
        order: a custom priority order of ``"main"``, ``"fov"``, ``"cog"``, ``"joint_limits"``
            that overrides ``stack`` (the label becomes ``"custom"``); change it at run time
            with ``Controller.set_order``.
        gain_position, gain_orientation, gain_fov, gain_cog, gain_joint_limits,
        gain_joint_extract: the gains lambda_i (1/s) of ``sigma_dot = -lambda sigma``.
        tau: time constant (s) of the transitions of eq. (17); must be < 1/max(lambda).
        v_cruise: cruise speed (m/s) of the gripper, a task-space saturation (docs/math.md S.3.8):
            ``d||e_p||/dt = -min(lambda ||e_p||/2, v_cruise)``.

    Tasks and switching (docs/math.md S.4.2-S.4.3):
        fov_desired: ``s_c*`` on the normalised image plane.
        fov_on, fov_off: FoV hysteresis on ``||e_c||`` (0.22/0.18); None = always on.
        cog_on, cog_off: CoG hysteresis on ``||e_g||`` (m); None = always on (Section VI).
        joint_on, joint_off: joint k is promoted to the top when ``d_k < joint_on`` and restored
            when ``d_k > joint_off`` (0.10/0.15); ``joint_on=None`` disables the promotion.

    Law (docs/math.md S.3):
        mode: ``"robust"`` (default) or ``"exact"``; variant: ``"paper"`` or
        ``"siciliano-slotine"``; comp_levels, clamp, dls_eps, dls_max, rank_rtol: see
        :func:`~uamtool.control.law.solve_priority`.
        joint_weight: weight of the joint rates in ``min v^T W v`` (S.3.6); 10 keeps the base
            doing the travelling, 1 is W = I.
        main_task: ``"auto"`` (scalar [sigma_p; sigma_o] of the paper, switched through (17) to
            the 3-D [e_p; e_o] of S.2.6 when ``||e_p|| < vector_on`` and back above
            ``vector_off``), ``"scalar"`` or ``"vector"``.
        dead_zone_position, dead_zone_angle_deg: scalar rows below these errors are dropped
            (S.3.4 item 2).
        corrector_iterations: the one-step corrector of the scalar main task (S.3.5 remedy 3;
            0 = off, 2 in the "scalar_robust" preset of S.6.3): predict the state one frame
            ahead, correct the main rows' requested rates by what the zero-order hold will miss,
            solve again.

    Scenario (docs/math.md S.4.4):
        final_phase: ``"grasp"`` (Section VI) or ``"plug"`` (Section VII).
        object_name: the object of the vehicle description whose ``T_obj_grasp`` is the final
            gripper pose, unless ``T_obj_grasp`` is given.
        T_obj_grasp: (4, 4) as nested tuples/array; None = from the description (identity if
            the object is absent).
        pre_grasp_offset: height (m) of the pre-grasp pose above the final pose (world z).
        trajectory_duration: the timed descent (s).
        switch_position, switch_angle_deg: approach -> final phase thresholds (2 cm, 2 deg).
        done_position, done_angle_deg, done_hold_time: final -> done (1 cm, 1 deg, s).
        fov_off_in_final: force the FoV task off (and reset it) in the final phase (plugging).
        relative: when the pipeline also sees the markers of an object carried in the gripper,
            make the main task's error the measured pose of that object in the observed object's
            frame against its goal (Section VII; docs/math.md S.4.5); the kinematic error is kept
            on frames where either object is not seen. The controller itself does not read it
            (:mod:`uamtool.pipeline` does).

    Safety:
        max_base_speed (m/s), max_yaw_rate (rad/s), max_joint_rate (rad/s; None = the
        description's): if exceeded, the whole command is scaled down uniformly (its direction
        is kept) and ``ControlOutput.saturated`` is set.
    """

    stack: int = 4
    order: tuple[str, ...] | None = None
    gain_position: float = 1.0
    gain_orientation: float = 1.0
    gain_fov: float = 1.0
    gain_cog: float = 1.0
    gain_joint_limits: float = 1.0
    gain_joint_extract: float = 1.0
    tau: float = 0.3
    v_cruise: float = 0.1
    fov_desired: tuple[float, float] = (0.0, -0.1)
    fov_on: float | None = 0.22
    fov_off: float | None = 0.18
    cog_on: float | None = None
    cog_off: float | None = None
    joint_on: float | None = 0.10
    joint_off: float = 0.15
    mode: str = "robust"
    variant: str = "paper"
    comp_levels: int | None = 1
    clamp: float | None = 0.2
    dls_eps: float = 0.05
    dls_max: float = 0.05
    rank_rtol: float = 1e-10
    joint_weight: float = 10.0
    main_task: str = "auto"
    vector_on: float = 0.05
    vector_off: float = 0.08
    dead_zone_position: float = 1e-3
    dead_zone_angle_deg: float = 0.05
    corrector_iterations: int = 0
    final_phase: str = "grasp"
    object_name: str = "target"
    T_obj_grasp: Any = None
    pre_grasp_offset: float = 0.10
    trajectory_duration: float = 10.0
    switch_position: float = 0.02
    switch_angle_deg: float = 2.0
    done_position: float = 0.01
    done_angle_deg: float = 1.0
    done_hold_time: float = 0.0
    fov_off_in_final: bool = False
    relative: bool = False
    max_base_speed: float = 0.5
    max_yaw_rate: float = 1.0
    max_joint_rate: float | None = None

    def __post_init__(self) -> None:
        self.validate()

    @classmethod
    def section6(cls, stack: int = 4, **overrides: Any) -> ControllerConfig:
        """The simulated grasp of Section VI: 10 cm pre-grasp, 10 s descent, CoG always on."""
        return cls(stack=stack, **overrides)

    @classmethod
    def section7(cls, stack: int = 4, **overrides: Any) -> ControllerConfig:
        """The plugging experiment of Section VII: 5 cm pre-plug, 5 s descent, FoV off while
        plugging, CoG hysteresis 0.17/0.13 m ("15 +- 2 cm"), done "stably" (0.5 s)."""
        base: dict[str, Any] = {"stack": stack, "final_phase": "plug", "pre_grasp_offset": 0.05,
                                "trajectory_duration": 5.0, "cog_on": 0.17, "cog_off": 0.13, "fov_off_in_final": True,
                                "done_hold_time": 0.5, "object_name": "base"}
        base.update(overrides)
        return cls(**base)

    def with_(self, **changes: Any) -> ControllerConfig:
        """A copy with some fields changed."""
        return replace(self, **changes)

    @property
    def stack_order(self) -> tuple[str, ...]:
        """The configured priority order (``order`` or the preset of ``stack``)."""
        return self.order if self.order is not None else STACK_PRESETS[self.stack]

    @property
    def stack_label(self) -> str:
        """``"1"``..``"4"``, or ``"custom"``."""
        return "custom" if self.order is not None else str(self.stack)

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the offending field."""
        def fail(name: str, what: str) -> ConfigError:
            return ConfigError(f"controller config: {name}: {what}, got {getattr(self, name)!r}")

        if self.order is None and self.stack not in STACK_PRESETS:
            raise fail("stack", "must be 1, 2, 3 or 4")
        if self.order is not None:
            bad = [o for o in self.order if o not in ("main", "fov", "cog", "joint_limits")]
            if bad or len(set(self.order)) != len(self.order) or "main" not in self.order:
                raise fail("order", "must name 'main' and optionally 'fov', 'cog', 'joint_limits', each once")
        gains = [f.name for f in fields(self) if f.name.startswith("gain_")]
        for g in gains:
            if not getattr(self, g) > 0.0:
                raise fail(g, "must be > 0 (1/s)")
        if not 0.0 < self.tau < 1.0 / max(getattr(self, g) for g in gains):
            raise fail("tau", "must be > 0 and < 1/max(gain) (docs/math.md S.4.1)")
        for name in ("v_cruise", "trajectory_duration", "max_base_speed", "max_yaw_rate", "joint_weight"):
            if not getattr(self, name) > 0.0:
                raise fail(name, "must be > 0")
        for on, off in (("fov_on", "fov_off"), ("cog_on", "cog_off")):
            a, b = getattr(self, on), getattr(self, off)
            if a is not None and (b is None or not a > b):
                raise fail(on, f"must be above {off}")
        if self.joint_on is not None and not self.joint_on < self.joint_off:
            raise fail("joint_on", "must be below joint_off")
        if self.mode not in ("robust", "exact"):
            raise fail("mode", "must be 'robust' or 'exact'")
        if self.variant not in ("paper", "siciliano-slotine"):
            raise fail("variant", "must be 'paper' or 'siciliano-slotine'")
        if self.main_task not in ("auto", "scalar", "vector"):
            raise fail("main_task", "must be 'auto', 'scalar' or 'vector'")
        if not (isinstance(self.corrector_iterations, int) and 0 <= self.corrector_iterations <= 10):
            raise fail("corrector_iterations", "must be an integer from 0 to 10")
        if not self.vector_on < self.vector_off:
            raise fail("vector_on", "must be below vector_off")
        if self.final_phase in ("approach", "done") or not self.final_phase:
            raise fail("final_phase", "must name the final motion, e.g. 'grasp' or 'plug'")
