"""Rerun recordings: ``rerun rrd verify`` passes and the documented entity paths and timelines are there."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import psutil
import pytest

from uamtool.model import UamModel, UamState
from uamtool.viz import ENTITY_PATHS, TIMELINES, SceneLogger, from_run_dir

RERUN = Path(sys.executable).with_name("rerun")
DOC = Path(__file__).resolve().parents[2] / "docs" / "rerun.md"
#: Only a driver with camera images logs these; a finished run directory holds no images.
IMAGE_ONLY = {"world/vehicle/camera/image/corners"}


def _verify(path: Path) -> None:
    out = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "verified without error" in out.stdout + out.stderr


def _entities(path: Path, verbose: bool = False) -> tuple[set[str], str]:
    args = [str(RERUN), "rrd", "print", *(["-vv"] if verbose else []), str(path)]
    out = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    return set(re.findall(r"^Chunk\(\S+\) with \d+ rows \([^)]*\) - /(\S+)", out.stdout, flags=re.M)), out.stdout


def _chunk_indexes(verbose: str, entity: str) -> set[str]:
    """The timelines of the chunks of ``entity`` in ``rerun rrd print -vv`` output."""
    out: set[str] = set()
    for block in re.split(r"(?m)^(?=Chunk\()", verbose):
        if re.match(rf"Chunk\(\S+\) with \d+ rows \([^)]*\) - /{re.escape(entity)} - ", block):
            out |= set(re.findall(r"index_name: (\w+)", block))
    return out


def _documented() -> set[str]:
    section = DOC.read_text(encoding="utf-8").split("## Entity paths", 1)[1].split("\n## ", 1)[0]
    return set(re.findall(r"^\| `([a-z_/<>]+)`", section, flags=re.M))


@pytest.fixture(scope="module")
def run_rrd(stack_all, tmp_path_factory):
    return from_run_dir(stack_all / "stack-4", tmp_path_factory.mktemp("rrd") / "scene.rrd")


def test_docs_list_exactly_the_entity_paths_of_the_code():
    assert _documented() == set(ENTITY_PATHS)
    text = DOC.read_text(encoding="utf-8")
    for timeline in TIMELINES:
        assert f"`{timeline}`" in text


def test_recording_of_a_run_directory_verifies_and_has_the_documented_paths(run_rrd):
    _verify(run_rrd)
    found, verbose = _entities(run_rrd, verbose=True)
    expected = {p for p in ENTITY_PATHS if "<" not in p} - IMAGE_ONLY
    assert expected <= found, expected - found
    for err in ("e_p_norm", "e_o_deg", "e_s_norm", "e_g_norm", "joint_limit_distance"):
        assert f"plots/errors/{err}" in found
    for stage in ("decode", "detect", "pose", "control", "write", "total"):
        assert f"plots/timing/{stage}" in found
    # the error series carry the run's own log_time column (replay receive time) next to sim_time;
    # the timing table has no log_time, so its series are on sim_time only
    assert _chunk_indexes(verbose, "plots/errors/e_p_norm") == set(TIMELINES)
    assert _chunk_indexes(verbose, "plots/timing/detect") == {"sim_time"}


def test_scene_logger_per_step_logs_image_corners_and_poses(tmp_path):
    """The simulator/replay API: one call per step, the file appears whole only on close."""
    model = UamModel.default()
    path = tmp_path / "scene.rrd"
    cam = model.description.camera
    with SceneLogger(path, model, recording_id="test") as scene:
        for k in range(5):
            state = UamState(position=[0.1 * k, 0, 1.2], rpy=[0, 0, 0.1 * k], q=model.q_initial)
            img = np.full((cam.height, cam.width), 40 * k, dtype=np.uint8)
            corners = np.array([[[100, 100], [140, 100], [140, 140], [100, 140]]], dtype=float) + k
            T = np.eye(4)
            T[:3, 3] = [1.0, 0, 0]
            scene.log_step(0.04 * k, state, image=img, corners=corners, T_world_obj_est=T, T_world_obj_gt=T,
                           errors={"e_p_norm": 0.3 / (k + 1), "e_o_deg": 2.0}, timing={"detect": 0.004},
                           stack="4", phase="approach", active_tasks="position,orientation,fov",
                           log_time=1.7e9 + 0.04 * k)
            assert not path.exists()  # written under a temporary name until closed
    _verify(path)
    found, verbose = _entities(path, verbose=True)
    expected = {p for p in ENTITY_PATHS if "<" not in p}
    assert expected <= found, expected - found
    assert "Image:buffer" in verbose and "Points2D:positions" in verbose
    assert "index_name: log_time" in verbose and "index_name: sim_time" in verbose


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _end_group(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """SIGTERM to the whole process group of ``proc`` (its own session), SIGKILL to what is left after ``timeout``."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=0.1)
            if proc.returncode is not None and not _group_alive(proc.pid):
                return
    raise AssertionError(f"process group {proc.pid} survived SIGKILL")


@contextlib.contextmanager
def grpc_server() -> Iterator[tuple[subprocess.Popen, int]]:
    """A headless ``rerun --serve-grpc`` listening on a free port, in its own process group: ``rerun`` is a
    console-script wrapper that starts the viewer binary as its child, so ending the wrapper alone would
    leave the binary running, re-parented to init. The whole group is ended on exit."""
    port = _free_port()
    server = subprocess.Popen([str(RERUN), "--serve-grpc", "--port", str(port)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:  # wait until it listens
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        else:
            raise AssertionError(f"rerun --serve-grpc did not listen on port {port} within 20 s")
        yield server, port
    finally:
        _end_group(server)


def test_scene_logger_streams_to_a_grpc_server():
    """``connect=URL`` (``--rerun-connect``): the steps reach a headless ``rerun --serve-grpc``."""
    with grpc_server() as (server, port):
        scene = SceneLogger(None, UamModel.default(), connect=f"rerun+http://127.0.0.1:{port}/proxy")
        for k in range(10):
            scene.log_step(0.04 * k, None, errors={"e_p_norm": 1.0 / (k + 1)}, stack="1")
        assert scene.close() is None  # flushed to the server without error
        assert server.poll() is None
        viewer = psutil.Process(server.pid).children()
        assert viewer, "the wrapper runs the viewer binary as a child"
    assert not _group_alive(server.pid)
    assert not any(p.is_running() and p.status() != psutil.STATUS_ZOMBIE for p in viewer)


def test_ending_only_the_wrapper_orphans_the_viewer_and_the_session_check_finds_it(surviving_processes):
    """What the suite used to do (``server.terminate()``): the viewer binary outlives its wrapper, re-parented
    away from the test process; the session-end check of tests/conftest.py must still find it."""
    with grpc_server() as (server, _):
        (viewer,) = psutil.Process(server.pid).children()
        server.terminate()
        server.wait(timeout=10)
        assert viewer.is_running() and viewer.ppid() != os.getpid()
        assert viewer.pid in {p.pid for p in surviving_processes()}
    assert viewer.pid not in {p.pid for p in surviving_processes()}
