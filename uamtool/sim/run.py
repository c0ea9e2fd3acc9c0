"""``uamtool simulate`` as a library call: run stacks of a scenario and write their run directories."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from uamtool.errors import InputError
from uamtool.io.files import atomic_write
from uamtool.io.logs import topics as T
from uamtool.io.logs.association import SIMULATOR_ASSOCIATION
from uamtool.io.logs.topicmap import toml_value, topic_map_from_dict
from uamtool.io.rundir import RunWriter, write_group_manifest
from uamtool.sim.recording import SimulationSink
from uamtool.sim.scenario import Scenario
from uamtool.sim.simulation import Simulation, SimulationSummary, Vision
from uamtool.viz import SceneLogger

__all__ = ["replay_topic_map", "simulate"]

Progress = Callable[[str, float, float], None]  # stack label, sim time, scenario duration


def simulate(scenario: Scenario, stacks: Sequence[str], out: str | Path, *, vision: Vision = "rendered", seed: int = 0,
             record: bool = True, rerun: bool = False, progress: Progress | None = None) -> list[tuple[Path, SimulationSummary]]:
    """Run each stack of ``scenario`` and write ``out`` (one run directory, or ``stack-N/`` each).

    With more than one stack, ``out/stack-<label>/`` holds each run and ``out/manifest.json``
    lists them (docs/design.md). Returns each run folder with its summary.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder; choose another --out")
    results: list[tuple[Path, SimulationSummary]] = []
    config = {"scenario": scenario.raw, "scenario_source": scenario.source, "vision": vision, "stacks": list(stacks)}
    for label in stacks:
        run_dir = out / f"stack-{label}" if len(stacks) > 1 else out
        sim = Simulation(scenario, stack=label, vision=vision, seed=seed)
        with RunWriter(run_dir, kind="simulate", config={**config, "stack": label, "tasks": list(scenario.stacks[label])},
                       seed=seed, inputs=[] if scenario.source.startswith("<") else [scenario.source],
                       dof=sim.model.dof) as run:
            rec = run.recorder(metadata={"scenario": scenario.name, "stack": label, "seed": str(seed), "vision": vision}) \
                if record else None
            with contextlib.ExitStack() as scene_stack:
                scene = None
                if rerun:
                    scene = scene_stack.enter_context(SceneLogger(run_dir / "scene.rrd", sim.model, stack=label))
                sink = SimulationSink(sim, run, rec, scene)

                def tick(t: float, _frame_wall_s: float, label: str = label) -> None:
                    if progress is not None:
                        progress(label, t, scenario.duration)

                summary = sim.run(sink, tick)  # on an exception the scene is aborted, the run marked failed
            if record:
                with atomic_write(run_dir / "topics.toml", encoding="utf-8") as f:
                    f.write(replay_topic_map(scenario, label))
            run.close(extra={"summary": _summary_doc(summary, sink)})
        results.append((run_dir, summary))
    if len(stacks) > 1:
        write_group_manifest(out, [p for p, _ in results], kind="simulate", config=config, seed=seed)
    return results


def _summary_doc(s: SimulationSummary, sink: SimulationSink) -> dict[str, Any]:
    return {
        "t_end": s.t_end,
        "done": s.done,
        "done_at": s.outcome.get("done_at"),
        "frames": s.frames,
        "physics_steps": s.physics_steps,
        "wall_s": s.wall_s,
        "real_time_factor": s.real_time_factor,
        "frames_without_pose": sink.sink.frames_without_pose,
        "frames_thrust_saturated": sink.saturated_frames,
        "min_joint_limit_distance": sink.sink.min_joint_limit_distance,
    }


def replay_topic_map(scenario: Scenario, stack: str) -> str:
    """The topic map (TOML) that replays a run's ``recording.mcap`` through the same pipeline.

    Log time and the "latest sample received" association rebuild exactly what the simulator's
    pipeline saw; ``[control]`` names the vehicle, the object and the controller configuration.
    """
    tm = topic_map_from_dict({
        "camera": {"image": T.IMAGE, "info": T.CAMERA_INFO},
        "imu": {"topic": T.IMU},
        "base_pose": {"topic": T.MOCAP_BASE},
        "joints": {"topic": T.JOINT_STATES},
        "command": {"twist": T.CMD_VEL, "array": T.CMD},
        "control_state": {"topic": T.CONTROL_STATE},
        "groundtruth": {"base": T.GROUNDTRUTH_BASE, scenario.object: T.groundtruth_object(scenario.object)},
        # what the simulator's pipeline used: the last mocap and joint samples received, the mean gyro
        "time": {"source": "log", "t_max_diff": 1.0 / scenario.model().description.camera.rate_hz,
                 "association": dict(SIMULATOR_ASSOCIATION)},
    })
    config = dataclasses.asdict(scenario.controller_config(stack))
    lines = [tm.to_toml().rstrip("\n"), "", "[control]",
             f"vehicle = {toml_value(scenario.vehicle)}", f"object = {toml_value(scenario.object)}",
             f"stack = {toml_value(stack)}",
             "", "[control.config]  # uamtool.control.ControllerConfig"]
    lines += [f"{k} = {toml_value(v)}" for k, v in config.items() if v is not None]
    return "\n".join(lines) + "\n"
