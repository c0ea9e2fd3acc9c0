"""Test set-up: headless rendering and plotting, no writes to the home folder, external data, the run
directories shared by the report and viz tests, inputs built once for all xdist workers, and a
session-end check that no process started by the tests outlives them.

Tiers: closed-loop, report and batch tests carry ``@pytest.mark.slow``; ``pytest -m "not slow"`` is the
fast lane (unit tests of every package, readers, command-line errors).
"""

from __future__ import annotations

import atexit
import fcntl
import os
import shutil
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("MPLBACKEND", "Agg")
_home = Path(tempfile.mkdtemp(prefix="uamtool-test-home-"))
atexit.register(shutil.rmtree, _home, ignore_errors=True)
for _var in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "MPLCONFIGDIR"):
    os.environ.setdefault(_var, str(_home / _var.lower()))

#: Every process this test process starts inherits this mark in its environment, so that the
#: session-end check also finds the ones whose parent died and which were re-parented to init.
#: Each process that loads this file (the xdist controller, each worker) sets its own.
OWNER_VAR = "UAMTOOL_TEST_OWNER"
OWNER = f"{os.getpid()}-{uuid.uuid4().hex[:12]}"
os.environ[OWNER_VAR] = OWNER

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:  # tests/ for the helper packages (report.runs_factory, vision.bagdata)
    sys.path.insert(0, str(TESTS))

import psutil  # noqa: E402  (installed with dask[distributed], a test dependency)
import pytest  # noqa: E402

#: Third-party data with published reference results (never copied into the repository).
EXTERNAL = Path(os.environ.get("UAMTOOL_EXTERNAL_DATA", TESTS.parents[1] / "shared" / "datasets" / "external"))
#: The sample recordings shipped in the repository (datasets/README.md).
DATASETS = TESTS.parent / "datasets"


@pytest.fixture
def external() -> Path:
    """The third-party data folder (``UAMTOOL_EXTERNAL_DATA``), or skip when it is absent (e.g. a user's clone)."""
    if not EXTERNAL.is_dir():
        pytest.skip(f"third-party data folder {EXTERNAL} is absent (set UAMTOOL_EXTERNAL_DATA to use another)")
    return EXTERNAL


# ------------------------------------------------------------------------------------------ built once
@pytest.fixture(scope="session")
def build_once(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str, Callable[[Path], object]], Path]:
    """``build_once(name, build)``: the folder ``name``, filled by ``build(folder)`` once for the whole run.

    Under pytest-xdist the workers share the folder above their own base temporary folders, and a
    file lock makes the first worker build while the others wait and then reuse its result; the
    folder is renamed into place only when ``build`` returned, so a failed build is retried.
    Without xdist it is an ordinary session-scoped folder.
    """
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    root = root / "built-once"
    root.mkdir(exist_ok=True)

    def get(name: str, build: Callable[[Path], object]) -> Path:
        final = root / name
        with open(root / f"{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not final.is_dir():
                work = root / f"{name}.part-{os.getpid()}"
                shutil.rmtree(work, ignore_errors=True)
                work.mkdir()
                build(work)
                work.rename(final)
        return final

    return get


# ------------------------------------------------------------------------------------------ run directories
@pytest.fixture(scope="session")
def stack_all(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic ``simulate --stack all`` folder (the run directory contract): stack-1..4 and a top manifest."""
    from report import runs_factory  # local: this file stays light (no pandas) for every test process

    return runs_factory.make_stack_all(tmp_path_factory.mktemp("runs") / "grasp")


@pytest.fixture(scope="session")
def plug_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One synthetic plugging run with dropouts in its control steps."""
    from report import runs_factory  # local: as above

    return runs_factory.make_run(tmp_path_factory.mktemp("runs") / "plug", stack="2", plugging=True,
                                 dropouts=(40, 41, 42, 100))


# ------------------------------------------------------------------------------------------ nothing left behind
#: Helpers of the interpreter that end when the test process ends, by design (not leaks).
_EXIT_WITH_US = ("from multiprocessing.resource_tracker import main", "from multiprocessing.forkserver import main")
#: (start time, test id) of each test of this process, to name the test that started a survivor.
_STARTED: list[tuple[float, str]] = []


def _clock() -> float:
    """Now, on the clock of ``psutil.Process.create_time`` (boot time + time since boot, Linux)."""
    with open("/proc/uptime", encoding="ascii") as f:
        return psutil.boot_time() + float(f.read().split()[0])


def pytest_runtest_setup(item: pytest.Item) -> None:
    _STARTED.append((_clock(), item.nodeid))


def _surviving(owner: str = OWNER) -> list[psutil.Process]:
    """Live processes started by this test process: its descendants, and any process whose environment
    carries ``owner`` (descendants re-parented to init). Zombies and the interpreter's own helpers
    (multiprocessing's resource tracker) are left out."""
    me = psutil.Process()
    found = {p.pid: p for p in me.children(recursive=True)}
    for p in psutil.process_iter():
        if p.pid == me.pid or p.pid in found:
            continue
        try:
            if p.environ().get(OWNER_VAR) == owner:
                found[p.pid] = p
        except (psutil.Error, OSError):  # gone, or another user's
            continue
    alive = []
    for p in found.values():
        try:
            if p.status() == psutil.STATUS_ZOMBIE:
                continue
            cmd = " ".join(p.cmdline())
        except psutil.Error:
            continue
        if not any(mark in cmd for mark in _EXIT_WITH_US):
            alive.append(p)
    return alive


def _describe(p: psutil.Process) -> str:
    try:
        created, cmd, ppid = p.create_time(), " ".join(p.cmdline()), p.ppid()
    except psutil.Error:
        return f"pid {p.pid} (gone)"
    during = [name for t, name in _STARTED if t <= created + 0.01]  # both clocks tick in 10 ms
    return f"pid {p.pid} (parent {ppid}), started during {during[-1] if during else 'collection'}: {cmd}"


@pytest.fixture
def surviving_processes() -> Callable[[], list[psutil.Process]]:
    """The check of :func:`no_process_left_behind`, for the tests of the check itself."""
    return _surviving


@pytest.fixture(scope="session", autouse=True)
def no_process_left_behind() -> Iterator[None]:
    """Fail the session (a teardown error) when a process started by the tests is still running at its end.

    With pytest-xdist each worker checks the processes it started. Survivors get a few seconds to
    exit (a server shutting down); the rest are named with their command lines, then killed.
    """
    yield
    deadline = time.monotonic() + 5.0
    left = _surviving()
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = _surviving()
    if not left:
        return
    lines = [_describe(p) for p in left]
    for p in left:
        try:
            p.kill()
        except psutil.Error:
            pass
    psutil.wait_procs(left, timeout=5)  # reaps our own children among them
    pytest.fail(f"{len(left)} process(es) started by the tests outlived them (now killed); end each helper, "
                "e.g. start it with start_new_session=True and end its group with os.killpg:\n  "
                + "\n  ".join(lines), pytrace=False)
