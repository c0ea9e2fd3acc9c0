"""``replay --workers N`` gives the tables of one process (issue 15).

The oracle is ``--workers 1``, today's single process: with two workers the time series, the
poses and the manifest are the same bit for bit, apart from the wall-clock timing columns and
times, on both shipped datasets and on a messy simulated log (marker losses from the simulator's
``[faults] occlude``, camera frames dropped from the recording, a gap in every stream and a
mocap outage). Stopping a run keeps the frames committed up to there, in log order without
holes, and leaves no worker process behind, also when the main process is killed outright.

Each worker reads its own chunks of the log; the oracle for the chunks is one pass of
``LogSource.frames``: chunks cut anywhere (inside a gap longer than a chunk's warm-up, inside a
mocap outage, every 3 frames, at random) give the same frames and summary, with either
association; stamps going backwards across a chunk boundary and a corrupt chunk mid-log stop
the replay where one process stops.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer
from rosbags.typesys import Stores, get_typestore

from uamtool.errors import Interrupted, LogError
from uamtool.io.logs import load_topic_map, open_log
from uamtool.io.logs.emission import Chunk, read_in_chunks
from uamtool.io.stop import signal_guard
from uamtool.replay.parallel import CameraTrack, FramePool, WorkerLost, auto_workers, default_workers
from uamtool.replay.run import replay
from uamtool.sim.run import simulate
from uamtool.sim.scenario import load_scenario

from mcap_logs import looped_log
from procs import alive, children

REPO = Path(__file__).resolve().parents[2]
DATASETS = REPO / "datasets"
#: Manifest keys that hold wall-clock times or the command line.
CLOCK_KEYS = {"start", "end", "command"}
#: timing.parquet columns that are not wall-clock durations.
TIMING_KEPT = ["t", "latency"]


def assert_same_run(a: Path, b: Path) -> None:
    """Two replay folders hold the same tables, poses and manifest, apart from wall-clock times."""
    pd.testing.assert_frame_equal(pd.read_parquet(a / "timeseries.parquet"), pd.read_parquet(b / "timeseries.parquet"),
                                  check_exact=True)
    ta, tb = pd.read_parquet(a / "timing.parquet"), pd.read_parquet(b / "timing.parquet")
    assert list(ta.columns) == list(tb.columns)
    pd.testing.assert_frame_equal(ta[TIMING_KEPT], tb[TIMING_KEPT], check_exact=True)
    assert sorted(p.name for p in (a / "poses").iterdir()) == sorted(p.name for p in (b / "poses").iterdir())
    for p in (a / "poses").iterdir():
        assert p.read_bytes() == (b / "poses" / p.name).read_bytes(), p.name
    ma, mb = (json.loads((d / "manifest.json").read_text()) for d in (a, b))
    assert {k: v for k, v in ma.items() if k not in CLOCK_KEYS} == {k: v for k, v in mb.items() if k not in CLOCK_KEYS}


def _cli(log: Path, out: Path, workers: int) -> None:
    res = subprocess.run([sys.executable, "-m", "uamtool", "-q", "replay", str(log), "--workers", str(workers),
                          "--out", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


# -- fast ------------------------------------------------------------------------------------------------
def test_default_workers_are_the_usable_cores_one_per_500_frames_at_most() -> None:
    cores = len(os.sched_getaffinity(0))
    assert default_workers() == cores
    assert auto_workers(0) == auto_workers(999) == 1 and auto_workers(1000) == min(cores, 2)  # short: one process
    assert auto_workers(10**6) == cores and auto_workers(500 * cores + 499) == cores


def test_encoded_frames_pickle_and_decode_to_the_pixels_of_a_decoded_read() -> None:
    log, tm = DATASETS / "plug-stack4" / "recording.bag", load_topic_map(DATASETS / "plug-stack4" / "topics.toml")
    with open_log(log, tm, end=1.0) as a, open_log(log, tm, end=1.0) as b:
        decoded, encoded = list(a.frames()), list(b.frames(encoded=True))
    assert len(decoded) == len(encoded) > 5
    track = CameraTrack()
    for d, e in zip(decoded, encoded):
        assert e.image is None and e.encoded is not None and d.encoded is None
        img = pickle.loads(pickle.dumps(e.encoded)).decode()
        assert img.dtype == d.image.dtype and np.array_equal(img, d.image)
        assert (d.t_ns, d.index) == (e.t_ns, e.index) and np.array_equal(d.T_world_body, e.T_world_body)
        new = track.update(e)
        assert (new is not None) == (e is encoded[0])  # one camera model throughout this log
    assert a.summary.as_dict() == b.summary.as_dict()


def test_a_worker_count_below_one_is_refused() -> None:
    with pytest.raises(ValueError, match="workers must be >= 1"):
        FramePool(None, 0)  # type: ignore[arg-type]


# -- the shipped datasets, a messy log ------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name", ["grasp-stack4", "plug-stack4"])
def test_two_workers_give_the_tables_of_one_process_on_the_shipped_datasets(name: str, tmp_path: Path) -> None:
    folder = DATASETS / name
    log = next(p for p in (folder / "recording.mcap", folder / "recording.bag") if p.is_file())
    one = replay(log, tmp_path / "w1" / "run", workers=1)
    two = replay(log, tmp_path / "w2" / "run", workers=2, wait_for_workers=True)
    assert two.frames_in_workers == two.frames == one.frames > 150 and one.frames_in_workers == 0
    assert_same_run(one.run_dir, two.run_dir)
    _cli(folder, tmp_path / "cli2" / "run", 2)  # the command line too (the first frames may be measured in-process)
    assert_same_run(one.run_dir, tmp_path / "cli2" / "run")


def _filtered(src: Path, dst: Path, keep, change=None) -> dict[str, int]:  # noqa: ANN001
    """Copy an MCAP file keeping the messages ``keep(topic, log_s, k)`` accepts, their data replaced by
    ``change(topic, log_s, data)`` when given; returns the messages left out per topic."""
    dropped: dict[str, int] = {}
    with open(src, "rb") as fin, open(dst, "wb") as fout:
        reader = make_reader(fin)
        w = Writer(fout)
        w.start(profile=reader.get_header().profile, library="tests")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        counts: dict[str, int] = {}
        t0 = None
        for schema, channel, msg in reader.iter_messages(log_time_order=True):
            t0 = msg.log_time if t0 is None else t0
            k = counts[channel.topic] = counts.get(channel.topic, -1) + 1
            if not keep(channel.topic, (msg.log_time - t0) * 1e-9, k):
                dropped[channel.topic] = dropped.get(channel.topic, 0) + 1
                continue
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                          schemas[schema.id], channel.metadata)
            data = msg.data if change is None else change(channel.topic, (msg.log_time - t0) * 1e-9, msg.data)
            w.add_message(channels[channel.id], msg.log_time, data, msg.publish_time, msg.sequence)
        w.finish()
    return dropped


@pytest.fixture(scope="module")
def messy_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated grasp (stack 4, rendered) with the markers hidden for 1 s, every 9th camera frame dropped,
    nothing at all logged for 0.4 s and the mocap lost for 0.3 s."""
    root = tmp_path_factory.mktemp("messy")
    sc = load_scenario("grasp").with_overrides({"duration": 7.0, "faults.occlude": [[2.5, 3.5]]})
    [(run_dir, _)] = simulate(sc, ["4"], root / "sim", vision="rendered", seed=1)
    folder = root / "messy"
    folder.mkdir()
    (folder / "topics.toml").write_text((run_dir / "topics.toml").read_text())

    def keep(topic: str, t: float, k: int) -> bool:
        if 5.0 <= t < 5.4:
            return False  # a gap in every stream
        if topic == "/uam/camera/image_raw" and k % 9 == 4:
            return False  # dropped camera frames
        return not (topic == "/mocap/uam/pose" and 1.5 <= t < 1.8)  # a mocap outage: frames dropped with a reason

    dropped = _filtered(run_dir / "recording.mcap", folder / "recording.mcap", keep)
    assert dropped["/uam/camera/image_raw"] > 15 and dropped["/mocap/uam/pose"] > 30
    return folder / "recording.mcap"


@pytest.fixture(scope="module")
def messy_one(messy_log: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The messy log replayed in one process."""
    return replay(messy_log, tmp_path_factory.mktemp("messy-w1") / "run", workers=1).run_dir


@pytest.mark.slow
@pytest.mark.parametrize("chunk_frames", [None, 1, 4, 7])
def test_two_workers_give_the_tables_of_one_process_on_a_messy_log(messy_log: Path, messy_one: Path, tmp_path: Path,
                                                                   chunk_frames: int | None) -> None:
    """With chunks of 1-7 frames as well (boundaries on drops, marker losses, the gap and the outage); the main
    process measuring the first chunk itself too (``wait_for_workers`` False)."""
    two = replay(messy_log, tmp_path / "w2" / "run", workers=2, wait_for_workers=chunk_frames is None,
                 chunk_frames=chunk_frames)
    assert_same_run(messy_one, two.run_dir)
    assert two.frames_in_workers == two.frames if chunk_frames is None else 0 < two.frames_in_workers < two.frames
    if chunk_frames is not None:
        return
    s = two.summary
    assert any("no base pose" in why for why in s.dropped) and s.frame_interval.hi > 0.4  # the outage, the gap
    ts = pd.read_parquet(messy_one / "timeseries.parquet")
    lost = ts[(ts.t >= 2.6) & (ts.t < 3.4)]
    assert len(lost) > 10 and (lost.n_markers == 0).all() and not lost.vision_ok.any()  # the marker losses
    assert ts[ts.t < 1.4].vision_ok.all() and ts.vision_prior.any()  # seen before, and tracked through ambiguity


@pytest.mark.slow
def test_new_intrinsics_mid_log_reach_the_workers(tmp_path: Path) -> None:
    """The CameraInfo changes at 13 s (fx, fy 3 % larger): the workers measure each frame with the camera
    model the main process's pipeline switches to, so the tables stay those of one process."""
    ts2 = get_typestore(Stores.ROS2_HUMBLE)
    info_type = "sensor_msgs/msg/CameraInfo"

    def change(topic: str, t: float, data: bytes) -> bytes:
        if topic != "/uam/camera/camera_info" or t < 13.0:
            return data
        msg = ts2.deserialize_cdr(data, info_type)
        k = msg.k.copy()
        k[[0, 4]] *= 1.03
        return bytes(ts2.serialize_cdr(dataclasses.replace(msg, k=k), info_type))

    folder = tmp_path / "log"
    folder.mkdir()
    (folder / "topics.toml").write_text((DATASETS / "grasp-stack4" / "topics.toml").read_text())
    _filtered(DATASETS / "grasp-stack4" / "recording.mcap", folder / "recording.mcap", lambda *_: True, change)
    one = replay(folder / "recording.mcap", tmp_path / "w1" / "run", workers=1)
    two = replay(folder / "recording.mcap", tmp_path / "w2" / "run", workers=2, wait_for_workers=True)
    assert_same_run(one.run_dir, two.run_dir)
    base = replay(DATASETS / "grasp-stack4" / "recording.mcap", tmp_path / "base", workers=1)
    a, b = (pd.read_parquet(r.run_dir / "timeseries.parquet") for r in (one, base))
    early, late = (a.t_rel < 12.8).to_numpy(), (a.t_rel > 13.2).to_numpy()
    assert (a.reprojection_rms_px[early] == b.reprojection_rms_px[early]).all()
    assert (a.reprojection_rms_px[late] != b.reprojection_rms_px[late]).mean() > 0.9  # the new model was used


def _stamp_5_s_back(data: bytes, msgtype: str) -> bytes:
    """A ROS 2 message (CDR) with its header stamp 5 s earlier: a stamp going backwards."""
    ts2 = get_typestore(Stores.ROS2_HUMBLE)
    msg = ts2.deserialize_cdr(data, msgtype)
    stamp = dataclasses.replace(msg.header.stamp, sec=msg.header.stamp.sec - 5)
    return bytes(ts2.serialize_cdr(dataclasses.replace(msg, header=dataclasses.replace(msg.header, stamp=stamp)),
                                   msgtype))


@pytest.mark.slow
@pytest.mark.parametrize("chunk_frames", [None, 3])
def test_an_error_reading_the_log_mid_way_keeps_the_same_frames(tmp_path: Path, chunk_frames: int | None) -> None:
    """Header stamps going backwards at the 300th camera frame: both replays fail there with the same error,
    after the same frames (the workers' read-ahead is given back before the error is raised)."""
    image_type = "sensor_msgs/msg/Image"

    def change(topic: str, _t: float, data: bytes) -> bytes:
        change.k = getattr(change, "k", -1) + (topic == "/uam/camera/image_raw")
        if topic != "/uam/camera/image_raw" or change.k != 300:
            return data
        return _stamp_5_s_back(data, image_type)

    folder = tmp_path / "log"
    folder.mkdir()
    (folder / "topics.toml").write_text((DATASETS / "grasp-stack4" / "topics.toml").read_text())
    _filtered(DATASETS / "grasp-stack4" / "recording.mcap", folder / "recording.mcap", lambda *_: True, change)
    errors = []
    for w in (1, 2):
        with pytest.raises(LogError, match="stamps go backwards") as err:
            replay(folder / "recording.mcap", tmp_path / f"w{w}", workers=w, wait_for_workers=True,
                   time_source="header", chunk_frames=chunk_frames)
        errors.append(str(err.value))
    assert errors[0] == errors[1]
    a, b = (pd.read_parquet(tmp_path / f"w{w}" / "timeseries.parquet") for w in (1, 2))
    assert 250 < len(a) <= 300  # the frames emitted before the bad stamp was read
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    ma, mb = (json.loads((tmp_path / f"w{w}" / "manifest.json").read_text()) for w in (1, 2))
    assert ma["status"] == mb["status"] == "failed" and ma["reason"] == mb["reason"] and ma["rows"] == mb["rows"]


# -- stopping ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_stop_keeps_the_committed_frames_in_log_order_and_leaves_no_worker(tmp_path: Path) -> None:
    """SIGTERM at frame 120 (sent by the progress callback, as a user would): the run is interrupted there,
    its rows are the first 120 of a full replay, and every worker has exited."""
    log = DATASETS / "grasp-stack4" / "recording.mcap"
    full = replay(log, tmp_path / "full", workers=1)
    workers: set[int] = set()

    def progress(n: int, _total: int | None) -> None:
        if n == 120:
            workers.update(children(os.getpid(), spawned_only=True))
            os.kill(os.getpid(), signal.SIGTERM)

    with signal_guard(), pytest.raises(Interrupted, match="interrupted by SIGTERM at log time"):
        replay(log, tmp_path / "stopped", workers=2, wait_for_workers=True, progress=progress)
    assert len(workers) == 2
    deadline = time.monotonic() + 10
    while any(alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(alive(p) for p in workers)
    m = json.loads((tmp_path / "stopped" / "manifest.json").read_text())
    assert m["status"] == "interrupted" and m["rows"] == 120
    ts = pd.read_parquet(tmp_path / "stopped" / "timeseries.parquet")
    pd.testing.assert_frame_equal(ts, pd.read_parquet(full.run_dir / "timeseries.parquet").iloc[:120],
                                  check_exact=True)
    assert f"at log time {ts['log_time'].iloc[-1]:.3f} s" in m["reason"]


@pytest.mark.slow
def test_ctrl_c_to_the_process_group_stops_the_replay_and_its_workers(tmp_path: Path) -> None:
    """SIGINT to the whole process group, as a terminal's Ctrl-C: the workers ignore it, the main process
    stops at the next frame (exit 130, run interrupted, the committed rows in log order) and the workers exit."""
    folder = tmp_path / "log"
    folder.mkdir()
    (folder / "topics.toml").write_text((DATASETS / "grasp-stack4" / "topics.toml").read_text())
    looped_log(DATASETS / "grasp-stack4" / "recording.mcap", folder / "recording.mcap", 4)
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "uamtool", "-q", "replay", str(folder), "--workers", "2",
                             "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 60
    kids: set[int] = set()
    while len(kids) < 2 and proc.poll() is None and time.monotonic() < deadline:
        kids = children(proc.pid, spawned_only=True)
        time.sleep(0.02)
    time.sleep(2.0)  # the workers started and measuring
    assert len(kids) == 2 and proc.poll() is None
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().startswith("uamtool: interrupted by SIGINT at log time ")
    deadline = time.monotonic() + 10
    while any(alive(p) for p in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in kids if alive(p)]
    m = json.loads((out / "manifest.json").read_text())
    ts = pd.read_parquet(out / "timeseries.parquet")
    assert m["status"] == "interrupted" and 0 < len(ts) == m["rows"] < 4 * 660
    assert ts["log_time"].is_monotonic_increasing and f"at log time {ts['log_time'].iloc[-1]:.3f} s" in m["reason"]
    full = replay(folder / "recording.mcap", tmp_path / "full", workers=1, end=float(ts["t_rel"].iloc[-1]) + 0.5)
    pd.testing.assert_frame_equal(ts, pd.read_parquet(full.run_dir / "timeseries.parquet").iloc[:len(ts)],
                                  check_exact=True)  # the frames up to the stop, none missing


@pytest.mark.slow
def test_killing_the_main_process_leaves_no_orphan_worker(tmp_path: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "uamtool", "-q", "replay", str(DATASETS / "grasp-stack4"),
                             "--workers", "2", "--out", str(tmp_path / "run")], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # no pipe an orphan could hold open
    deadline = time.monotonic() + 60
    kids: set[int] = set()
    while len(kids) < 2 and proc.poll() is None and time.monotonic() < deadline:
        kids = children(proc.pid)  # the two workers, and multiprocessing's resource tracker
        time.sleep(0.02)
    assert len(kids) >= 2, proc.wait(timeout=60)
    proc.kill()  # SIGKILL: nothing of the main process runs any more; the workers are on their own
    proc.wait(timeout=60)
    deadline = time.monotonic() + 10
    while any(alive(p) for p in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in kids if alive(p)]


# -- chunks read on their own ------------------------------------------------------------------------------
def _same_frames(a: list, b: list) -> None:  # noqa: ANN001
    """Two lists of LogFrame hold the same values, field by field (arrays exactly)."""
    assert len(a) == len(b)
    for fa, fb in zip(a, b):
        for f in dataclasses.fields(fa):
            va, vb = getattr(fa, f.name), getattr(fb, f.name)
            if isinstance(va, dict) and va and isinstance(next(iter(va.values())), np.ndarray):
                assert va.keys() == vb.keys() and all(np.array_equal(va[k], vb[k]) for k in va), (fa.index, f.name)
            elif isinstance(va, np.ndarray) or isinstance(vb, np.ndarray):
                assert np.array_equal(va, vb), (fa.index, f.name)
            elif f.name == "camera":
                assert np.array_equal(va.K, vb.K) and np.array_equal(va.D, vb.D) and va.width == vb.width, fa.index
            elif f.name != "encoded":
                assert va == vb, (fa.index, f.name, va, vb)


@pytest.fixture(scope="module")
def sparse_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The grasp recording with its CameraInfo only once (at the start), nothing at all logged for 3 s
    (8-11 s: longer than a chunk's warm-up), the mocap lost for 0.3 s (15 s) and every 9th camera frame
    dropped: a chunk starting after the gap looks its CameraInfo, previous frame and samples up in the log."""
    folder = tmp_path_factory.mktemp("sparse")
    (folder / "topics.toml").write_text((DATASETS / "grasp-stack4" / "topics.toml").read_text())

    def keep(topic: str, t: float, k: int) -> bool:
        if 8.0 <= t < 11.0 or (topic == "/uam/camera/camera_info" and k > 0):
            return False
        if topic == "/uam/camera/image_raw" and k % 9 == 4:
            return False
        return not (topic == "/mocap/uam/pose" and 15.0 <= t < 15.3)

    _filtered(DATASETS / "grasp-stack4" / "recording.mcap", folder / "recording.mcap", keep)
    return folder / "recording.mcap"


def _chunked(log: Path, options: dict, bounds_s: list[float]) -> tuple[list, dict, list]:  # noqa: ANN001
    """(frames, summary) of one pass and of the chunks cut at ``bounds_s`` (s from the log start)."""
    tm = load_topic_map(log.parent / "topics.toml")
    with open_log(log, tm, **options) as one:
        frames = list(one.frames(decode=False))
    with open_log(log, tm, **options) as src:
        cuts = sorted({src.log_start_ns + int(b * 1e9) for b in bounds_s} - {src.frame_start_ns})
        cuts = [c for c in cuts if c > src.frame_start_ns and (src.frame_end_ns is None or c < src.frame_end_ns)]
        starts = [src.frame_start_ns, *cuts]
        chunks = [Chunk(i, s, starts[i + 1] if i + 1 < len(starts) else None) for i, s in enumerate(starts)]
        chunked = list(read_in_chunks(src, chunks))
        return frames, one.summary.as_dict(), [chunked, src.summary.as_dict(), chunks]


@pytest.mark.parametrize("association", [None, "interpolate", "latest"])
@pytest.mark.parametrize("bounds", [
    pytest.param([9.0], id="in-gap"), pytest.param([10.99, 11.0, 11.01], id="gap-end"),
    pytest.param([15.1, 15.2], id="in-outage"), pytest.param([0.5, 7.99, 8.5, 12.0, 26.0], id="mixed"),
    pytest.param([k * 0.1 for k in range(1, 264)], id="every-100ms", marks=pytest.mark.slow)])
def test_chunks_read_on_their_own_give_the_frames_and_summary_of_one_pass(sparse_log: Path, association: str | None,
                                                                          bounds: list[float]) -> None:
    """Chunk boundaries inside the 3 s gap (a chunk whose warm-up holds nothing), at its end, inside the mocap
    outage, and every 100 ms (3 frames: boundaries on drops, gaps and outages): the frames, their indices,
    t_rel and associated samples, and the summary are those of one pass."""
    options = {} if association is None else {"association": association}
    frames, summary, (chunked, chunked_summary, chunks) = _chunked(sparse_log, options, bounds)
    assert len(chunks) == len(bounds) + 1 and len(frames) > 500
    _same_frames(frames, chunked)
    assert chunked_summary == summary
    assert summary["frame_interval_s"]["max"] > 3.0 and any("no base pose" in why for why in summary["dropped"])


@pytest.mark.slow
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
          phases=[Phase.explicit, Phase.reuse, Phase.generate])  # no shrinking: an example takes seconds
@given(bounds=st.lists(st.floats(0.0, 26.5), min_size=1, max_size=12),
       time_source=st.sampled_from(["header", "log"]), start=st.sampled_from([None, 3.0]),
       end=st.sampled_from([None, 20.0]))
@example(bounds=[0.0], time_source="header", start=3.0, end=None)  # the CameraInfo is before the read start
def test_any_chunk_boundaries_give_the_frames_and_summary_of_one_pass(sparse_log: Path, bounds: list[float],
                                                                      time_source: str, start: float | None,
                                                                      end: float | None) -> None:
    options = {"time_source": time_source, "start": start, "end": end}
    frames, summary, (chunked, chunked_summary, _) = _chunked(sparse_log, options, bounds)
    _same_frames(frames, chunked)
    assert chunked_summary == summary


def test_stamps_going_backwards_across_a_chunk_boundary_are_raised_where_one_pass_raises(tmp_path: Path) -> None:
    """A joint state stamped 5 s back at 12 s, more than a chunk's warm-up after the previous one (the joints
    pause 9-12 s): the chunk after the pause cannot see the previous stamp, the join compares them; the error
    comes after the same frames as in one pass."""
    jtype = "sensor_msgs/msg/JointState"

    def keep(topic: str, t: float, _k: int) -> bool:
        return not (topic == "/uam/joint_states" and 9.0 <= t < 12.0)

    def change(topic: str, t: float, data: bytes) -> bytes:
        if topic != "/uam/joint_states" or t < 12.0 or getattr(change, "done", False):
            return data
        change.done = True  # type: ignore[attr-defined]  # the first joint state from 12 s on
        return _stamp_5_s_back(data, jtype)

    folder = tmp_path / "log"
    folder.mkdir()
    (folder / "topics.toml").write_text((DATASETS / "grasp-stack4" / "topics.toml").read_text())
    _filtered(DATASETS / "grasp-stack4" / "recording.mcap", folder / "recording.mcap", keep, change)
    tm = load_topic_map(folder / "topics.toml")
    got = []
    for chunked in (False, True):
        frames: list = []
        with open_log(folder / "recording.mcap", tm, time_source="header") as src, \
                pytest.raises(LogError, match="stamps go backwards") as e:
            if chunked:
                starts = [src.frame_start_ns, src.log_start_ns + 11_900_000_000]
                chunks = [Chunk(0, starts[0], starts[1]), Chunk(1, starts[1], None)]
                frames.extend(read_in_chunks(src, chunks))
            else:
                frames.extend(src.frames(decode=False))
        got.append((str(e.value), frames))
    assert got[0][0] == got[1][0] and "joint_states" in got[0][0]
    _same_frames(got[0][1], got[1][1])
    assert 200 < len(got[0][1]) < 400  # the frames before 12 s


@pytest.mark.slow
@pytest.mark.parametrize("chunk_frames", [None, 4])
def test_a_corrupt_chunk_mid_log_keeps_the_frames_before_it_and_the_same_damage(tmp_path: Path,
                                                                               chunk_frames: int | None) -> None:
    """An MCAP chunk zeroed mid-log: both replays stop there with the same frames and the same damage sentence
    (the chunks' message counts add up to one pass's), and the chunks after the damage, readable on their own,
    are not used."""
    src = DATASETS / "grasp-stack4" / "recording.mcap"
    folder = tmp_path / "log"
    folder.mkdir()
    (folder / "topics.toml").write_text((DATASETS / "grasp-stack4" / "topics.toml").read_text())
    data = bytearray(src.read_bytes())
    with open(src, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    c = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)[len(summary.chunk_indexes) // 2]
    off = c.chunk_start_offset + c.chunk_length // 2
    data[off:off + 64] = bytes(64)
    (folder / "recording.mcap").write_bytes(bytes(data))
    one = replay(folder / "recording.mcap", tmp_path / "w1" / "run", workers=1)
    two = replay(folder / "recording.mcap", tmp_path / "w2" / "run", workers=2, chunk_frames=chunk_frames)
    assert one.incomplete is not None and "messages readable" in one.incomplete and 200 < one.frames < 500
    assert two.incomplete == one.incomplete
    assert_same_run(one.run_dir, two.run_dir)


@pytest.mark.slow
def test_a_worker_killed_mid_replay_fails_the_run_after_the_frames_before_its_chunk(tmp_path: Path) -> None:
    """SIGKILL to one worker at frame 100: the replay fails with WorkerLost when it reaches a chunk that worker
    held, after committing the frames before it (those of a full replay, in order)."""
    log = DATASETS / "grasp-stack4" / "recording.mcap"
    killed: list[int] = []

    def progress(n: int, _total: int | None) -> None:
        if n == 100:
            killed.append(min(children(os.getpid(), spawned_only=True)))
            os.kill(killed[0], signal.SIGKILL)

    with pytest.raises(WorkerLost, match="ended before sending its frames"):
        replay(log, tmp_path / "run", workers=2, wait_for_workers=True, progress=progress, chunk_frames=20)
    assert killed
    m = json.loads((tmp_path / "run" / "manifest.json").read_text())
    ts = pd.read_parquet(tmp_path / "run" / "timeseries.parquet")
    assert m["status"] == "failed" and 100 <= len(ts) == m["rows"] < 660
    full = replay(log, tmp_path / "full", workers=1)
    pd.testing.assert_frame_equal(ts, pd.read_parquet(full.run_dir / "timeseries.parquet").iloc[:len(ts)],
                                  check_exact=True)
