"""``uamtool simulate`` as a library call: run stacks of a scenario and write their run directories.

With several stacks and ``workers`` > 1 that many stacks fly at once, in the main process and in
``workers`` - 1 ``spawn`` processes (docs/design.md "Parallel replay"): each writes its own
``stack-N/`` exactly as when they run one after the other (same scenario, same seed, no state
shared between stacks), and the main process writes the top-level manifest. A signal stops every
running stack at its next frame.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import multiprocessing
import os
import queue
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import cv2

from uamtool.errors import Interrupted
from uamtool.io.files import atomic_write
from uamtool.io.logs import topics as T
from uamtool.io.logs.association import SIMULATOR_ASSOCIATION
from uamtool.io.logs.topicmap import toml_value, topic_map_from_dict
from uamtool.io.rundir import OutputFolder, RunWriter, output_folder, write_group_manifest
from uamtool.io.stop import (check_stop, default_workers, exit_with_parent, frame_loop, sigint_ignored_by_children,
                             signal_guard)
from uamtool.sim.recording import SimulationSink
from uamtool.sim.scenario import Scenario
from uamtool.sim.simulation import Simulation, SimulationSummary, Vision
from uamtool.viz import SceneLogger

__all__ = ["replay_topic_map", "simulate"]

Progress = Callable[[str, float, float], None]  # stack label, sim time, scenario duration


def simulate(scenario: Scenario, stacks: Sequence[str], out: str | Path | OutputFolder, *, vision: Vision = "rendered",
             seed: int = 0, record: bool = True, rerun: bool = False, progress: Progress | None = None,
             overwrite: bool = False, workers: int | None = 1) -> list[tuple[Path, SimulationSummary]]:
    """Run each stack of ``scenario`` and write ``out`` (one run directory, or ``stack-N/`` each).

    With more than one stack, ``out/stack-<label>/`` holds each run and ``out/manifest.json``
    lists them with their status (docs/design.md), written also when a stack fails or is
    interrupted. ``out`` is written as a transaction (:func:`uamtool.io.rundir.output_folder`):
    an ``out`` holding a run is refused unless ``overwrite``; on an exception or a signal the
    run stops at the next frame, keeps every frame up to there and says why in its manifest, and
    the exception goes on. An :class:`~uamtool.io.rundir.OutputFolder` (a batch job's) is written
    into as it is. Returns each run folder (final path) with its summary.

    ``workers`` > 1 flies up to that many stacks at once, this process and spawned ones (the module
    docstring); ``None``: the usable cores (:func:`uamtool.io.stop.default_workers`), one
    process per stack at most. The folders are the same as one after the other, except their
    timing. When a stack fails, the stacks not yet started are not run (the others finish) and the
    first failure in stack order is raised.
    """
    if workers is None:
        workers = default_workers()
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if isinstance(out, OutputFolder):
        return _simulate_into(out, scenario, stacks, vision=vision, seed=seed, record=record, rerun=rerun,
                              progress=progress, workers=workers)
    with output_folder(out, kind="simulate", overwrite=overwrite) as work:
        return _simulate_into(work, scenario, stacks, vision=vision, seed=seed, record=record, rerun=rerun,
                              progress=progress, workers=workers)


def _simulate_into(work: OutputFolder, scenario: Scenario, stacks: Sequence[str], *, vision: Vision, seed: int,
                   record: bool, rerun: bool, progress: Progress | None,
                   workers: int = 1) -> list[tuple[Path, SimulationSummary]]:
    results: list[tuple[Path, SimulationSummary]] = []
    config = {"scenario": scenario.raw, "scenario_source": scenario.source, "vision": vision, "stacks": list(stacks)}
    group = len(stacks) > 1
    started: list[str] = []
    if group and workers > 1:
        try:
            return _simulate_parallel(work, scenario, stacks, config, started, vision=vision, seed=seed, record=record,
                                      rerun=rerun, progress=progress, workers=workers)
        finally:
            _group_manifest(work, sorted(started, key=lambda n: stacks.index(n.removeprefix("stack-"))), config,
                            seed, [f"stack-{s}" for s in stacks])
    try:
        for label in stacks:
            run_dir = work.path / f"stack-{label}" if group else work.path
            started.append(run_dir.name)
            summary = _simulate_stack(scenario, label, run_dir, work.name if not group else run_dir.name, config,
                                      vision=vision, seed=seed, record=record, rerun=rerun, progress=progress)
            results.append((work.target / f"stack-{label}" if group else work.target, summary))
    finally:
        if group:
            _group_manifest(work, started, config, seed, [f"stack-{s}" for s in stacks])
    return results


class _StackWorker:
    """The state of one stack process: where it reports (start, frames) and the main process's requests."""

    events: Any = None
    stop: Any = None  # a signal number: stop at the next frame as that signal would
    no_new: Any = None  # a stack failed: do not start another


def render_threads(processes: int) -> int:
    """Mesa llvmpipe's rasterizer threads (``LP_NUM_THREADS``) for each of ``processes`` stack processes.

    Without a GPU, MuJoCo's offscreen GL is llvmpipe, which starts one rasterizer thread per core in
    every process: N stack processes would run N x cores threads on the cores. Each process gets its
    share of the usable cores instead; with one core or less, 0: it rasterizes in its own thread
    (no hand-over to a rasterizer thread). The image is the same on any number of threads.
    """
    share = default_workers() // processes
    return share if share > 1 else 0


@contextlib.contextmanager
def _environ_default(name: str, value: str) -> Iterator[None]:
    """``os.environ[name] = value`` within the block, unless it is set already (the user's is kept)."""
    if name in os.environ:
        yield
        return
    os.environ[name] = value
    try:
        yield
    finally:
        os.environ.pop(name, None)


@contextlib.contextmanager
def _cv_threads(n: int) -> Iterator[None]:
    """OpenCV's thread count within the block (restored after)."""
    previous = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(previous)


def _stack_worker_init(main_pid: int, events: Any, stop: Any, no_new: Any) -> None:
    exit_with_parent(main_pid)  # a killed main process leaves no stack process behind
    cv2.setNumThreads(1)  # N stacks on N cores (detection gives the same markers on any number of threads)
    _StackWorker.events, _StackWorker.stop, _StackWorker.no_new = events, stop, no_new


def _stack_job(scenario: Scenario, label: str, run_dir: str, name: str, config: dict[str, Any], vision: Vision,
               seed: int, record: bool, rerun: bool, report: bool) -> SimulationSummary | None:
    """One stack in a worker process: :func:`_simulate_stack`, stopped by a signal or by the main process.

    None when it was not to start any more (a stop or a failure came first): the stack is not run.
    """
    events, stop, no_new = _StackWorker.events, _StackWorker.stop, _StackWorker.no_new
    if stop.value or no_new.value:
        return None
    events.put(("start", label, 0.0))

    def tick(lbl: str, t: float, _duration: float) -> None:
        if report:
            events.put(("tick", lbl, t))
        if stop.value:  # the main process received a signal: stop here as it would have
            raise Interrupted(stop.value, f"at simulated time {t:.3f} s (stack {lbl})")

    with signal_guard():
        return _simulate_stack(scenario, label, Path(run_dir), name, config, vision=vision, seed=seed, record=record,
                               rerun=rerun, progress=tick)


def _simulate_parallel(work: OutputFolder, scenario: Scenario, stacks: Sequence[str], config: dict[str, Any],
                       started: list[str], *, vision: Vision, seed: int, record: bool, rerun: bool,
                       progress: Progress | None, workers: int) -> list[tuple[Path, SimulationSummary]]:
    """The stacks on ``workers`` processes: this one and ``workers`` - 1 spawned ones.

    This process flies the first stack itself while the others start (imports, first render), and
    the next one whenever its own is done; a spawned process is handed the next stack whenever it is
    free, so that no stack waits while a process idles. ``started`` gets each stack's folder name as
    it starts. Each process renders on its share of the cores (:func:`render_threads`) and detects
    on one OpenCV thread.
    """
    processes = min(workers, len(stacks))
    ctx = multiprocessing.get_context("spawn")  # MuJoCo's EGL contexts and OpenCV's threads do not survive fork
    events = ctx.Queue()
    stop, no_new = ctx.Value("i", 0), ctx.Value("i", 0)
    pending = list(stacks)
    futures: dict[str, Future[SimulationSummary | None]] = {}
    own: dict[str, SimulationSummary] = {}
    errors: dict[str, BaseException] = {}  # this process's stacks that did not complete

    def hand_out() -> None:
        """The next stacks to the free spawned processes (none once a stack failed or a signal came)."""
        while pending and not no_new.value and sum(not f.done() for f in futures.values()) < processes - 1:
            label = pending.pop(0)
            # a process starts on submit, with SIGINT ignored (kept across exec): a Ctrl-C while it imports leaves
            # no KeyboardInterrupt traceback; this process stops it (a SIGINT in these milliseconds is lost)
            with sigint_ignored_by_children():
                futures[label] = pool.submit(_stack_job, scenario, label, str(work.path / f"stack-{label}"),
                                             f"stack-{label}", config, vision, seed, record, rerun,
                                             progress is not None)

    def drain(timeout: float | None) -> bool:
        try:
            kind, label, t = events.get(timeout=timeout) if timeout else events.get_nowait()
        except queue.Empty:
            return False
        if kind == "start":
            started.append(f"stack-{label}")
        elif progress is not None:
            progress(label, t, scenario.duration)
        return True

    def service() -> None:
        """The other processes' starts and frames; after a failure no new stack; free processes get the next."""
        while drain(None):
            pass
        if any(f.done() and not f.cancelled() and f.exception() is not None for f in futures.values()):
            no_new.value = 1  # a stack failed: the others not started are not run, as one after the other
        hand_out()

    def halt(signum: int) -> None:
        stop.value, no_new.value = signum, 1
        for f in futures.values():
            f.cancel()

    def fly(label: str) -> None:
        """One stack in this process, serving the others between its frames."""
        run_dir = work.path / f"stack-{label}"
        started.append(run_dir.name)

        def tick(lbl: str, t: float, duration: float) -> None:
            if progress is not None:
                progress(lbl, t, duration)
            service()

        try:
            own[label] = _simulate_stack(scenario, label, run_dir, run_dir.name, config, vision=vision, seed=seed,
                                         record=record, rerun=rerun, progress=tick)
        except Interrupted as exc:  # a signal here: every running stack stops at its next frame
            errors[label] = exc
            halt(exc.signum)
        except Exception as exc:  # a failure: the running stacks finish, no other starts
            errors[label] = exc
            no_new.value = 1

    with _environ_default("LP_NUM_THREADS", str(render_threads(processes))):  # read where GL starts: spawned too
        pool = ProcessPoolExecutor(max_workers=processes - 1, mp_context=ctx, initializer=_stack_worker_init,
                                   initargs=(os.getpid(), events, stop, no_new))
        try:
            with frame_loop(), _cv_threads(1):
                first = pending.pop(0)
                hand_out()  # the spawned processes start while this one flies the first stack
                fly(first)
                while True:
                    if pending and not no_new.value:
                        fly(pending.pop(0))
                        continue
                    if all(f.done() for f in futures.values()):
                        break
                    drain(0.05)
                    try:
                        check_stop()
                    except Interrupted as exc:  # every running stack stops at its next frame, with this signal
                        halt(exc.signum)
                    service()
        except BaseException as exc:  # a second signal, or an error here: stop the stacks, wait for their folders
            halt(exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT))
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
            while drain(None):  # the last start events
                pass
    results: list[tuple[Path, SimulationSummary]] = []
    for label in stacks:  # the first failure in stack order is raised
        if label in errors:
            raise errors[label]
        f = futures.get(label)
        if label in own:
            summary: SimulationSummary | None = own[label]
        elif f is None or f.cancelled():  # not run
            continue
        elif f.exception() is not None:
            raise f.exception()  # type: ignore[misc]
        else:
            summary = f.result()
        if summary is not None:
            results.append((work.target / f"stack-{label}", summary))
    if stop.value:  # the signal came when no stack was running any more: the rest are not run
        raise Interrupted(stop.value, "before the remaining stacks started")
    return results


def _group_manifest(work: OutputFolder, started: list[str], config: dict[str, Any], seed: int,
                    planned: list[str]) -> None:
    """The top-level manifest of ``--stack all``: each stack with its status, the group's from theirs."""
    statuses: dict[str, str | None] = {}
    reasons: dict[str, str] = {}
    for name in started:
        path = work.path / name / "manifest.json"
        doc = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
        statuses[name] = doc.get("status")
        reasons[name] = doc.get("reason") or (doc.get("status") or "did not start")
    bad = {n: st for n, st in statuses.items() if st != "complete"}
    not_run = [n for n in planned if n not in statuses]
    if not bad and not not_run:
        status, reason = "complete", None
    else:
        status = "interrupted" if "interrupted" in bad.values() else "failed"
        parts = [f"{n}: {reasons[n]}" for n in bad] + ([f"not run: {', '.join(not_run)}"] if not_run else [])
        reason = "; ".join(parts)
    write_group_manifest(work.path, [work.path / n for n in started], kind="simulate", config=config, seed=seed,
                         status=status, reason=reason, extra={"name": work.name})


def _simulate_stack(scenario: Scenario, label: str, run_dir: Path, name: str, config: dict[str, Any], *,
                    vision: Vision, seed: int, record: bool, rerun: bool,
                    progress: Progress | None) -> SimulationSummary:
    """One stack's run folder; stops at the next frame on a signal (``uamtool.io.stop``)."""
    sim = Simulation(scenario, stack=label, vision=vision, seed=seed)
    with RunWriter(run_dir, kind="simulate", config={**config, "stack": label, "tasks": list(scenario.stacks[label])},
                   seed=seed, inputs=[] if scenario.source.startswith("<") else [scenario.source],
                   dof=sim.model.dof, name=name) as run:
        rec = run.recorder(metadata={"scenario": scenario.name, "stack": label, "seed": str(seed), "vision": vision},
                           joint_names=sim.model.joint_names) if record else None
        if record:  # written first, so that a run stopped early can be replayed too
            with atomic_write(run_dir / "topics.toml", encoding="utf-8") as f:
                f.write(replay_topic_map(scenario, label, camera=vision == "rendered"))
        with contextlib.ExitStack() as scene_stack:
            scene = None
            if rerun:
                scene = scene_stack.enter_context(SceneLogger(run_dir / "scene.rrd", sim.model, stack=label))
            sink = SimulationSink(sim, run, rec, scene)

            def tick(t: float, _frame_wall_s: float) -> None:
                if progress is not None:
                    progress(label, t, scenario.duration)
                check_stop(f"at simulated time {t:.3f} s (stack {label})")

            with frame_loop():
                summary = sim.run(sink, tick)  # on an exception the scene is aborted, the run marked failed
        run.close(extra={"summary": _summary_doc(summary, sink)})
    return summary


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


def replay_topic_map(scenario: Scenario, stack: str, *, camera: bool = True) -> str:
    """The topic map (TOML) that replays a run's ``recording.mcap`` through the same pipeline.

    Log time and the "latest sample received" association rebuild exactly what the simulator's
    pipeline saw; ``[control]`` names the vehicle, the object and the controller configuration.
    ``camera=False`` (an ideal-vision run, which records no images) leaves the ``[camera]`` table
    out and says so in a comment: such a recording holds no images to replay.
    """
    tm = topic_map_from_dict({
        "camera": {"image": T.IMAGE, "info": T.CAMERA_INFO},
        "imu": {"topic": T.IMU},
        "base_pose": {"topic": T.MOCAP_BASE},
        "joints": {"topic": T.JOINT_STATES, "names": list(scenario.model().joint_names)},
        "command": {"twist": T.CMD_VEL, "array": T.CMD},
        "control_state": {"topic": T.CONTROL_STATE},
        "groundtruth": {"base": T.GROUNDTRUTH_BASE, scenario.object: T.groundtruth_object(scenario.object)},
        # what the simulator's pipeline used: the last mocap and joint samples received, the mean gyro
        "time": {"source": "log", "t_max_diff": 1.0 / scenario.model().description.camera.rate_hz,
                 "association": dict(SIMULATOR_ASSOCIATION)},
    })
    config = dataclasses.asdict(scenario.controller_config(stack))
    text = tm.to_toml().rstrip("\n")
    if not camera:
        text = "\n".join(["# ideal-vision run: no camera images were recorded, so this recording cannot be",
                          "# replayed through the vision pipeline; record with `uamtool simulate --vision rendered`",
                          *_without_table(text.split("\n"), "camera")])
    lines = [text, "", "[control]",
             f"vehicle = {toml_value(scenario.vehicle)}", f"object = {toml_value(scenario.object)}",
             *([f"carried = {toml_value(scenario.carried)}"] if scenario.carried else []),
             f"stack = {toml_value(stack)}",
             "", "[control.config]  # uamtool.control.ControllerConfig"]
    lines += [f"{k} = {toml_value(v)}" for k, v in config.items() if v is not None]
    return "\n".join(lines) + "\n"


def _without_table(lines: list[str], table: str) -> list[str]:
    """TOML lines without the ``[table]`` header and its keys (up to the next header)."""
    out: list[str] = []
    skipping = False
    for ln in lines:
        header = ln.strip().startswith("[")
        if header:
            skipping = ln.strip().split("]")[0].strip("[ ") == table
        if not skipping:
            out.append(ln)
    return out
