"""open_log / LogSource.frames: association of each camera frame with pose, IMU, joints, commands.

The expected values are computed independently of uamtool.io.logs.association: scipy's Slerp for
rotations, numpy.interp for positions and joints, the analytic gyro of tests/io/synth.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp
from synth import T0_NS, T_world_body, Written, joints, omega_body, write_synthetic

from uamtool.errors import LogError
from uamtool.io.logs import (
    SIMULATOR_ASSOCIATION,
    CameraInfo,
    LogFrame,
    McapRecorder,
    convert_log,
    open_log,
    open_reader,
    propose_topic_map,
    ros_typestore,
    topic_map_from_dict,
    topics,
)
from uamtool.pipeline import FrameInputs


def _frames(path: Path, **kw) -> tuple[list[LogFrame], object]:
    with open_log(path, **kw) as src:
        frames = list(src.frames())
    return frames, src.summary


def test_every_frame_is_used_and_images_equal_what_was_recorded(recording: tuple[Path, Written]) -> None:
    path, w = recording
    frames, summary = _frames(path)
    assert len(frames) == len(w.frames) == 50
    assert summary.frames_used == summary.frames_total == 50 and not summary.dropped
    assert "50 of 50 frames used" in summary.text()
    for f, img in zip(frames, w.frames, strict=True):
        np.testing.assert_array_equal(f.image, img)
    assert [f.stamp_ns for f in frames] == [s for _, s in w.times[topics.IMAGE]]
    assert [f.log_ns for f in frames] == [lg for lg, _ in w.times[topics.IMAGE]]
    np.testing.assert_array_equal(frames[0].camera.K, np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]))
    assert frames[3].t_rel == pytest.approx(0.12)


def test_pose_is_slerped_and_joints_interpolated_between_the_bracketing_samples(recording: tuple[Path, Written]) -> None:
    """With a 3 ms camera offset every frame falls between two 100 Hz mocap / 50 Hz joint samples."""
    path, w = recording
    frames, summary = _frames(path, t_offset=0.003)
    assert summary.frames_used == 50
    mocap_t = np.array([s for _, s in w.times[topics.MOCAP_BASE]]) / 1e9
    Ts = [T_world_body(t) for t in mocap_t]
    slerp = Slerp(mocap_t, Rotation.from_matrix([T[:3, :3] for T in Ts]))
    joint_t = np.array([s for _, s in w.times[topics.JOINT_STATES]]) / 1e9
    Q = np.array([joints(t) for t in joint_t])
    for f in frames[:-1]:  # the last frame has no sample after it
        t = f.t_ns / 1e9
        for i in range(3):
            assert f.T_world_body[i, 3] == pytest.approx(np.interp(t, mocap_t, [T[i, 3] for T in Ts]), abs=1e-12)
        np.testing.assert_allclose(f.T_world_body[:3, :3], slerp([t]).as_matrix()[0], atol=1e-12)
        np.testing.assert_allclose(f.q, [np.interp(t, joint_t, Q[:, j]) for j in range(6)], atol=1e-12)
        assert f.dt["base_pose"] == pytest.approx(0.003, abs=1e-9)
        # and close to the true trajectory (interpolation error only)
        np.testing.assert_allclose(f.T_world_body, T_world_body(t), atol=1e-4)


def test_gyro_is_averaged_over_the_frame_interval_and_rotated_into_world_for_varpi(recording: tuple[Path, Written]) -> None:
    path, w = recording
    frames, _ = _frames(path)
    imu_t = np.array([s for _, s in w.times[topics.IMU]])
    for prev, f in zip(frames, frames[1:]):
        sel = imu_t[(imu_t > prev.t_ns) & (imu_t <= f.t_ns)]
        assert f.n_imu == len(sel) == 8  # 200 Hz over 40 ms
        expected = np.mean([omega_body(t / 1e9) for t in sel], axis=0)
        np.testing.assert_allclose(f.omega_body, expected, atol=1e-15)
        np.testing.assert_allclose(f.varpi, (f.T_world_body[:3, :3] @ expected)[:2], atol=1e-15)


def test_recorded_commands_state_and_groundtruth_come_with_their_frame(recording: tuple[Path, Written]) -> None:
    path, _ = recording
    frames, _ = _frames(path)
    for k, f in enumerate(frames):
        np.testing.assert_allclose(f.recorded_command[:4], [0.01 * k, -0.01 * k, 0.001 * k, 0.1])
        assert f.recorded_command_labels[:5] == ("vx", "vy", "vz", "wz", "dq1")
        assert f.recorded_state["k"] == k
        np.testing.assert_allclose(f.groundtruth["target"][:3, 3], [1.0, 0.5, 0.0])
        np.testing.assert_allclose(f.groundtruth["base"], T_world_body(f.t), atol=1e-12)


def test_ros1_bag_and_ros2_sqlite3_copies_give_the_same_frames(recording: tuple[Path, Written], tmp_path: Path) -> None:
    """The recording converted with rosbags (ROS 1 lz4-chunked bag, ROS 2 sqlite3 folder and bare .db3, ROS 2
    mcap bag folder) replays identically."""
    path, _ = recording
    ref, _ = _frames(path, t_offset=0.003)
    bag = convert_log(path, tmp_path / "rec.bag", "ros1", compression="lz4")
    db = convert_log(path, tmp_path / "rec_sqlite", "sqlite3")
    folder = convert_log(path, tmp_path / "rec_mcap", "mcap")
    for other in (bag, db, db / "rec_sqlite.db3", folder):
        got, summary = _frames(other, t_offset=0.003)
        assert len(got) == len(ref) == summary.frames_used
        for a, b in zip(ref, got, strict=True):
            assert (a.t_ns, a.stamp_ns, a.log_ns, a.n_imu) == (b.t_ns, b.stamp_ns, b.log_ns, b.n_imu)
            np.testing.assert_array_equal(a.image, b.image)
            for name in ("T_world_body", "omega_body", "varpi", "q", "dq", "recorded_command"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{other}: {name}")
            assert a.recorded_state == b.recorded_state
            np.testing.assert_array_equal(a.camera.K, b.camera.K)


def test_log_time_source_shifts_frames_by_the_recorded_latency(recording: tuple[Path, Written]) -> None:
    path, _ = recording
    hdr, _ = _frames(path)
    log, summary = _frames(path, time_source="log")
    assert [b.t_ns - a.t_ns for a, b in zip(hdr, log)] == [2_000_000] * 50
    assert summary.time_source == "log"


def test_latest_association_takes_the_last_sample_received_before_the_frame(recording: tuple[Path, Written]) -> None:
    path, w = recording
    frames, _ = _frames(path, time_source="log", association="latest")
    assert len(frames) == 50
    for f in frames:
        # everything is logged 2 ms after its stamp; the last mocap/joint/IMU sample logged at or before the frame
        # is the one stamped at the frame's own stamp (written before the image)
        np.testing.assert_array_equal(f.T_world_body[:3, 3], T_world_body(f.stamp_ns / 1e9)[:3, 3])
        np.testing.assert_array_equal(f.q, joints(f.stamp_ns / 1e9))
        np.testing.assert_array_equal(f.omega_body, omega_body(f.stamp_ns / 1e9))


def test_start_end_select_frames_and_t_max_diff_drops_with_a_reason(tmp_path: Path, recording: tuple[Path, Written]) -> None:
    path, _ = recording
    frames, _ = _frames(path, start=0.5, end=1.0)
    assert len(frames) == 12  # log times 0.502 .. 0.942 s after the first message (tf_static at 1.000 s)
    assert all(1.5e9 <= f.stamp_ns < 2.0e9 for f in frames)
    # a camera offset of 30 ms puts every frame >= 10 ms away from the 50 Hz joints: t_max_diff 5 ms drops them
    frames, summary = _frames(path, t_offset=0.010, t_max_diff=0.005)
    assert summary.frames_used == 0 and summary.frames_total == 50
    assert "no joint state (/uam/joint_states) within 5 ms" in summary.text()


def test_nan_imu_samples_are_skipped_and_counted_not_propagated(tmp_path: Path) -> None:
    p = tmp_path / "nan.mcap"
    with McapRecorder(p) as rec:
        for i in range(40):
            t = T0_NS + i * 5_000_000
            rec.imu(t, [np.nan, 0.0, 0.0] if i % 4 == 1 else [0.1, 0.2, 0.3])
            if i % 8 == 0:
                rec.camera_info(t, np.eye(3), width=4, height=2)
                rec.image(t, np.zeros((2, 4), np.uint8))
    frames, summary = _frames(p)
    assert summary.skipped["/uam/imu: NaN/inf angular velocity"] == 10
    assert len(frames) == 5
    for f in frames:
        assert np.all(np.isfinite(f.omega_body))
        np.testing.assert_allclose(f.omega_body, [0.1, 0.2, 0.3], rtol=0, atol=1e-15)
    assert frames[0].varpi is None  # no pose and no IMU attitude: no rotation to world


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "bgra8", "rgba8", "mono16", "bayer_rggb8", "bayer_bggr8",
                                      "bayer_gbrg8", "bayer_grbg8"])
def test_image_encodings_decode_to_opencv_layout(tmp_path: Path, encoding: str) -> None:
    """Colour comes out BGR; Bayer mosaics of a flat colour demosaic to that colour; padded rows are handled."""

    ts = ros_typestore()
    H, W, pad = 8, 10, 6
    bgr = (50, 100, 200)
    if encoding.startswith("bayer"):
        pat = encoding[6:10].upper()
        val = {"R": bgr[2], "G": bgr[1], "B": bgr[0]}
        arr = np.zeros((H, W), np.uint8)
        for dy in range(2):
            for dx in range(2):
                arr[dy::2, dx::2] = val[pat[2 * dy + dx]]
    elif encoding == "mono16":
        arr = (np.arange(H * W, dtype=np.uint16).reshape(H, W) * 700)
    else:
        order = {"rgb8": (2, 1, 0), "bgr8": (0, 1, 2), "bgra8": (0, 1, 2, None), "rgba8": (2, 1, 0, None)}[encoding]
        arr = np.stack([np.full((H, W), 255 if i is None else bgr[i], np.uint8) for i in order], axis=2)
    rows = arr.reshape(H, -1).view(np.uint8)
    step = rows.shape[1] + pad
    data = np.zeros((H, step), np.uint8)
    data[:, : rows.shape[1]] = rows
    ty = ts.types
    p = tmp_path / "enc.mcap"
    with McapRecorder(p) as rec:
        rec.camera_info(T0_NS, np.eye(3), width=W, height=H)
        hdr = ty["std_msgs/msg/Header"](stamp=ty["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="c")
        rec.write(topics.IMAGE, T0_NS, ty["sensor_msgs/msg/Image"](header=hdr, height=H, width=W, encoding=encoding,
                                                                   is_bigendian=0, step=step, data=data.reshape(-1)))
    (f,), _ = _frames(p)
    if encoding == "mono16":
        assert f.image.dtype == np.uint16
        np.testing.assert_array_equal(f.image, arr)
    else:
        assert f.image.shape == (H, W, 3)
        inner = f.image[2:-2, 2:-2] if encoding.startswith("bayer") else f.image
        assert (inner == np.array(bgr, np.uint8)).all(), inner[0, 0]
    assert f.encoding == encoding


def test_png_compressed_images_replay_losslessly(tmp_path: Path) -> None:
    p = tmp_path / "png.mcap"
    w = write_synthetic(p, 0.4, width=64, height=48, compressed=True, color=True)
    frames, _ = _frames(p)
    assert len(frames) == len(w.frames) == 10
    for f, img in zip(frames, w.frames):
        np.testing.assert_array_equal(f.image, img)
    prop = propose_topic_map({t: i.msgtype for t, i in _topics(p).items()})
    assert prop.topic_map.camera.image == topics.COMPRESSED_IMAGE


def _topics(p: Path) -> dict:
    r = open_reader(p)
    try:
        return dict(r.topics)
    finally:
        r.close()


def test_raspberry_pi_bag_decodes_its_compressed_frame_and_camera_info(external: Path) -> None:
    """fiducials/aruco_marker.bag (PROVENANCE §4a): one 1280x720 JPEG, CameraInfo arriving first in log order
    but stamped after the image."""
    frames, summary = _frames(external / "fiducials" / "aruco_marker.bag")
    assert summary.frames_used == summary.frames_total == 1
    (f,) = frames
    assert f.image.shape == (720, 1280, 3) and f.image.dtype == np.uint8 and f.encoding == "jpg"
    np.testing.assert_allclose(f.camera.K, [[1276.704618338571, 0, 634.8876509199106],
                                            [0, 1274.342831275509, 379.8318028940378], [0, 0, 1]])
    np.testing.assert_allclose(f.camera.D, [0.1465167016954302, -0.2847343180128725, 0.00134017721235817,
                                            -0.004309553450829512, 0])
    assert (f.camera.width, f.camera.height, f.camera.frame_id) == (1280, 720, "raspicam")
    assert f.stamp_ns == 1480460739_410128053
    assert summary.latency["/raspicam_node/image/compressed"].mean == pytest.approx(13293.3145, abs=1e-3)


def test_rosbags_rs_bag_values_decode_as_published(external: Path) -> None:
    """rosbags_rs test bags (PROVENANCE §4c): the known CameraInfo, IMU and JointState values. Their 640x480 rgb8
    Image holds only 30 bytes of data: decoding it is a one-line LogError naming the topic and time."""

    for bag in ("test_bag_mcap", "test_bag_sqlite3"):
        tm = topic_map_from_dict({"camera": {"image": "/test/sensor_msgs/image", "info": "/test/sensor_msgs/camera_info"},
                                  "imu": {"topic": "/test/sensor_msgs/imu"},
                                  "joints": {"topic": "/test/sensor_msgs/joint_state"},
                                  "time": {"source": "log", "t_max_diff": 30.0}})
        with open_log(external / "rosbags_rs" / bag, tm) as src:
            frames = list(src.frames(decode=False))
        assert len(frames) == 2
        f = frames[0]
        assert f.image is None and f.encoding == "rgb8"
        with open_log(external / "rosbags_rs" / bag, tm) as src, pytest.raises(LogError) as err:
            list(src.frames())
        assert str(err.value).count("\n") == 0
        assert f"{bag}: /test/sensor_msgs/image at 1749315328." in str(err.value)
        assert "image data of 30 bytes for 480x640" in str(err.value)
        assert isinstance(f.camera, CameraInfo)
        np.testing.assert_array_equal(f.camera.K, [[525, 0, 320], [0, 525, 240], [0, 0, 1]])
        np.testing.assert_allclose(f.camera.D, [0.1, -0.2, 0.001, 0.002, 0])
        np.testing.assert_allclose(f.omega_body, [0.01, 0.02, 0.03])
        np.testing.assert_allclose(f.q, [0.1, 0.2, 0.3])
        np.testing.assert_allclose(f.dq, [0.01, 0.02, 0.03])


def test_frames_convert_to_the_shared_pipeline_inputs(recording: tuple[Path, Written]) -> None:
    path, _ = recording
    with open_log(path) as src:
        f = next(iter(src.frames()))
    inp = f.inputs()
    assert isinstance(inp, FrameInputs)
    assert inp.t == f.t and inp.image is f.image
    np.testing.assert_array_equal(inp.T_world_body, f.T_world_body)
    np.testing.assert_array_equal(inp.q, f.q)
    np.testing.assert_array_equal(inp.omega_body, f.omega_body)


def test_simulator_association_uses_the_last_pose_received_and_the_gyro_mean_since_the_last_frame(
        tmp_path: Path) -> None:
    """Mocap arrives 15 ms after it is sampled: at a frame the simulator's pipeline has the sample taken 20 ms
    before (the last received), while the gyro mean covers the samples *taken* since the previous frame."""

    p = tmp_path / "sim.mcap"
    with McapRecorder(p) as rec:
        for i in range(200):  # 5 ms ticks over 1 s
            stamp = T0_NS + i * 5_000_000
            t = stamp / 1e9
            rec.imu(stamp + 1_000_000, omega_body(t), stamp_ns=stamp)
            if i % 2 == 0:
                rec.pose(stamp + 15_000_000, T_world_body(t), stamp_ns=stamp)
                rec.joint_state(stamp + 15_000_000, joints(t), stamp_ns=stamp)
            if i % 8 == 0:
                rec.camera_info(stamp, np.eye(3), width=4, height=2)
                rec.image(stamp, np.zeros((2, 4), np.uint8))
    with open_log(p, association=SIMULATOR_ASSOCIATION) as src:
        frames = list(src.frames())
    # the first frame (t = 1.000 s) comes before any mocap sample has arrived: dropped, with the reason
    assert len(frames) == 24 and src.summary.dropped == {"no base pose (/mocap/uam/pose) within 20 ms": 1}
    for prev, f in zip(frames, frames[1:]):
        t_pose = (f.stamp_ns - 20_000_000) / 1e9
        np.testing.assert_array_equal(f.T_world_body[:3, 3], T_world_body(t_pose)[:3, 3])
        np.testing.assert_array_equal(f.q, joints(t_pose))
        assert f.dt["base_pose"] == pytest.approx(0.020)
        stamps = [T0_NS + i * 5_000_000 for i in range(200)]
        sel = [s for s in stamps if prev.stamp_ns < s <= f.stamp_ns]
        np.testing.assert_allclose(f.omega_body, np.mean([omega_body(s / 1e9) for s in sel], axis=0), atol=1e-15)
    with open_log(p) as src:  # interpolation instead: the pose sampled at the frame's own stamp
        f = list(src.frames())[5]
    np.testing.assert_allclose(f.T_world_body, T_world_body(f.stamp_ns / 1e9), atol=1e-12)
    with pytest.raises(ValueError, match="association streams"):
        open_log(p, association={"camera": "latest"})
