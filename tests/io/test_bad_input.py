"""Bad input: each case is a LogError (exit status 2 in the CLI) with one line naming the file, topic and time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer
from rosbags.typesys import Stores, get_typestore
from synth import T0_NS
from typer.testing import CliRunner

from uamtool.cli.app import app
from uamtool.errors import ConfigError, LogError
from uamtool.io.logs import McapRecorder, convert_log, open_log, ros_typestore, topic_map_from_dict, topics


def _replay(path: Path, topic_map: object = None, **kw: object) -> int:
    with open_log(path, topic_map, **kw) as src:
        return sum(1 for _ in src.frames())


def _one_line(err: pytest.ExceptionInfo[LogError], *parts: str) -> None:
    text = str(err.value)
    assert "\n" not in text
    for part in parts:
        assert part in text, (part, text)


def _many_chunks(path: Path, compression: str = "zstd") -> Path:
    """A 1 s recording with small (4 KiB) chunks, so a corruption lands in the middle of the log."""
    with McapRecorder(path, chunk_size=4096, compression=compression) as rec:
        for i in range(100):
            t = T0_NS + i * 10_000_000
            rec.imu(t, [0.1, 0.2, 0.3])
            rec.pose(t, np.eye(4))
            if i % 4 == 0:
                rec.camera_info(t, np.eye(3), width=64, height=48)
                rec.image(t, np.full((48, 64), i, np.uint8))
    return path


def _salvaged(path: Path, topic_map: object = None) -> tuple[int, str]:
    """Frames replayed from a damaged log and the one line that says where it stopped."""
    with open_log(path, topic_map) as src:
        n = sum(1 for _ in src.frames())
        assert src.damage is not None, "the damage must be reported"
        return n, src.damage.text()


def test_truncated_mcap_is_read_up_to_the_damage(tmp_path: Path) -> None:
    src = _many_chunks(tmp_path / "full.mcap")
    full = _replay(src)
    bad = tmp_path / "truncated.mcap"
    bad.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    n, text = _salvaged(bad)
    assert 0 < n < full
    assert "\n" not in text and text.startswith(f"{bad}: truncated at byte ") and "messages readable" in text
    assert "(log time 1." in text  # the recording starts at T0 = 1 s


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_corrupted_mcap_chunk_keeps_the_frames_before_it(tmp_path: Path, compression: str) -> None:
    src = _many_chunks(tmp_path / "full.mcap", compression)
    full = _replay(src)
    data = bytearray(src.read_bytes())
    mid = len(data) // 2
    data[mid: mid + 200] = bytes(b ^ 0x5A for b in data[mid: mid + 200])
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    n, text = _salvaged(bad)
    assert 0 < n < full
    assert "\n" not in text and str(bad) in text and "corrupt" in text and "log time 1." in text
    assert "(" not in text.split("log time")[0].replace(f"{bad}", "") or "Error" not in text


def test_corrupted_bz2_chunk_of_a_ros1_bag_keeps_the_frames_before_it(tmp_path: Path) -> None:
    bag = convert_log(_many_chunks(tmp_path / "full.mcap"), tmp_path / "r.bag", "ros1", compression="bz2",
                      chunk_bytes=4096)
    full = _replay(bag)
    data = bytearray(bag.read_bytes())
    mid = len(data) // 2
    data[mid: mid + 64] = bytes(b ^ 0xFF for b in data[mid: mid + 64])
    bad = tmp_path / "corrupt.bag"
    bad.write_bytes(bytes(data))
    n, text = _salvaged(bad)
    assert 0 < n < full
    assert "\n" not in text and str(bad) in text and "messages readable" in text


def test_truncated_ros1_bag_is_read_chunk_by_chunk(tmp_path: Path) -> None:
    bag = convert_log(_many_chunks(tmp_path / "full.mcap"), tmp_path / "r.bag", "ros1", compression="lz4",
                      chunk_bytes=4096)
    full = _replay(bag)
    bad = tmp_path / "truncated.bag"
    bad.write_bytes(bag.read_bytes()[: bag.stat().st_size * 2 // 3])
    n, text = _salvaged(bad)
    assert 0 < n < full
    assert text.startswith(f"{bad}: truncated at byte ")


def test_topic_map_naming_a_missing_topic(tmp_path: Path) -> None:
    p = _many_chunks(tmp_path / "r.mcap")
    tm = topic_map_from_dict({"camera": {"image": topics.IMAGE, "info": topics.CAMERA_INFO},
                              "imu": {"topic": "/vehicle/imu"}}, source="flight.toml")
    with pytest.raises(LogError) as err:
        _replay(p, tm)
    _one_line(err, "r.mcap", "flight.toml", "/vehicle/imu (imu)", "not in the log")


def test_topic_map_with_a_wrong_message_type(tmp_path: Path) -> None:
    p = _many_chunks(tmp_path / "r.mcap")
    tm = topic_map_from_dict({"camera": {"image": topics.IMAGE, "info": topics.CAMERA_INFO},
                              "joints": {"topic": topics.IMU}})
    with pytest.raises(LogError) as err:
        _replay(p, tm)
    _one_line(err, "/uam/imu (joints) is sensor_msgs/msg/Imu; expected sensor_msgs/msg/JointState")


def test_camera_without_camera_info_and_no_calibration(tmp_path: Path) -> None:
    p = tmp_path / "nocal.mcap"
    with McapRecorder(p) as rec:
        for i in range(3):
            rec.image(T0_NS + i * 40_000_000, np.zeros((4, 4), np.uint8))
    with pytest.raises(LogError) as err:
        _replay(p)
    _one_line(err, "nocal.mcap", topics.IMAGE, "no CameraInfo", "no calibration")
    # with a calibration in the topic map the same log replays
    tm = topic_map_from_dict({"camera": {"image": topics.IMAGE, "K": [[100, 0, 2], [0, 100, 2], [0, 0, 1]],
                                         "width": 4, "height": 4}})
    assert _replay(p, tm) == 3


def test_unknown_image_encoding(tmp_path: Path) -> None:
    ts = ros_typestore()
    ty = ts.types
    p = tmp_path / "yuv.mcap"
    with McapRecorder(p) as rec:
        rec.camera_info(T0_NS, np.eye(3), width=4, height=2)
        hdr = ty["std_msgs/msg/Header"](stamp=ty["builtin_interfaces/msg/Time"](sec=1, nanosec=5), frame_id="c")
        rec.write(topics.IMAGE, T0_NS, ty["sensor_msgs/msg/Image"](
            header=hdr, height=2, width=4, encoding="yuv_strange", is_bigendian=0, step=8, data=np.zeros(16, np.uint8)))
    with pytest.raises(LogError) as err:
        _replay(p)
    _one_line(err, "yuv.mcap", topics.IMAGE, "1.000000 s", "unknown image encoding 'yuv_strange'")


def test_stamps_going_backwards(tmp_path: Path) -> None:
    p = tmp_path / "back.mcap"
    with McapRecorder(p) as rec:
        for i, stamp in enumerate([10, 20, 30, 25, 40]):
            t = T0_NS + i * 40_000_000
            rec.camera_info(t, np.eye(3), width=4, height=2)
            rec.image(t, np.zeros((2, 4), np.uint8), stamp_ns=T0_NS + stamp * 1_000_000)
    with pytest.raises(LogError) as err:
        _replay(p)
    _one_line(err, "back.mcap", "stamps go backwards on /uam/camera/image_raw", "1.025000 s", "5.000 ms")
    assert _replay(p, time_source="log") == 5  # log time is monotonic
    res = CliRunner().invoke(app, ["info", str(p)])
    assert res.exit_code == 3
    assert "non-monotonic: /uam/camera/image_raw: header stamps go backwards 1 time(s), first at 1.025000 s" in res.output


def test_empty_log(tmp_path: Path) -> None:
    zero = tmp_path / "zero.mcap"
    zero.write_bytes(b"")
    with pytest.raises(LogError) as err:
        _replay(zero)
    _one_line(err, "zero.mcap", "empty")
    none = tmp_path / "none.mcap"
    McapRecorder(none).close()
    with pytest.raises(LogError) as err:
        _replay(none)
    _one_line(err, "none.mcap", "empty (no messages)")
    res = CliRunner().invoke(app, ["info", str(none)])
    assert res.exit_code == 2
    assert res.output.strip().count("\n") == 0 and "empty" in res.output


def test_missing_file_and_not_a_log(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="log not found"):
        _replay(tmp_path / "nope.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not a log at all" * 10)
    with pytest.raises(LogError) as err:
        _replay(junk)
    _one_line(err, "junk.mcap", "cannot read log")


def test_no_partial_output_the_cli_reports_one_line(tmp_path: Path) -> None:
    src = _many_chunks(tmp_path / "full.mcap")
    bad = tmp_path / "truncated.mcap"
    bad.write_bytes(src.read_bytes()[:40])  # the magic and the header: no message
    res = CliRunner().invoke(app, ["info", str(bad)])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("uamtool: error: ") and "truncated.mcap" in lines[0]
    bad.write_bytes(src.read_bytes()[:1000])  # a few messages: what was salvaged, exit 3
    res = CliRunner().invoke(app, ["info", str(bad)])
    assert res.exit_code == 3 and "Traceback" not in res.output
    assert f"{bad}: truncated at byte " in res.output and "messages readable" in res.output


def test_ambiguous_proposal_asks_for_a_topic_map(tmp_path: Path) -> None:
    p = tmp_path / "two_cams.mcap"
    with McapRecorder(p) as rec:
        for topic in ("/left/image_raw", "/right/image_raw"):
            rec.image(T0_NS, np.zeros((2, 2), np.uint8), topic=topic)
    with pytest.raises(ConfigError, match="ambiguous.*camera.image: /left/image_raw, /right/image_raw"):
        _replay(p)


def test_a_frame_without_a_pose_sample_is_dropped_not_fatal(tmp_path: Path) -> None:
    """Mocap is lost between 0.4 and 0.6 s: frames further than t_max_diff from any pose are dropped, with the
    reason in the summary; the others are used."""
    p = tmp_path / "gap.mcap"
    with McapRecorder(p) as rec:
        for i in range(100):
            t = T0_NS + i * 10_000_000
            if not 40 <= i < 60:
                rec.pose(t, np.eye(4))
            if i % 4 == 0:
                rec.camera_info(t, np.eye(3), width=4, height=2)
                rec.image(t, np.zeros((2, 4), np.uint8))
    with open_log(p, t_max_diff=0.02) as src:
        n = sum(1 for _ in src.frames())
    # frames at 0.44, 0.48, 0.52, 0.56 s are more than 20 ms from the last (0.39) and next (0.60) pose
    assert (n, src.summary.frames_total) == (21, 25)
    assert src.summary.dropped == {"no base pose (/mocap/uam/pose) within 20 ms": 4}
    assert "21 of 25 frames used" in src.summary.text()


def test_ros1_messages_in_mcap_are_rejected_with_a_hint(tmp_path: Path) -> None:
    ts1 = get_typestore(Stores.ROS1_NOETIC)
    p = tmp_path / "ros1.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start(profile="ros1", library="test")
        sid = w.register_schema("std_msgs/String", "ros1msg", ts1.generate_msgdef("std_msgs/msg/String")[0].encode())
        cid = w.register_channel("/chatter", "ros1", sid)
        w.add_message(cid, 1, bytes(ts1.serialize_ros1(ts1.types["std_msgs/msg/String"](data="hi"),
                                                       "std_msgs/msg/String")), 1)
        w.finish()
    with pytest.raises(LogError) as err:
        _replay(p)
    _one_line(err, "ros1.mcap", "Profile is not ros2", "record ROS 1 as .bag")


def test_a_ros2_bag_folder_with_a_truncated_mcap_is_read_up_to_the_damage(tmp_path: Path) -> None:
    src = _many_chunks(tmp_path / "full.mcap")
    folder = convert_log(src, tmp_path / "bag2", "mcap")
    [inner] = sorted(folder.glob("*.mcap"))
    inner.write_bytes(src.read_bytes())  # the same messages in small chunks, so that half of it holds some
    full = _replay(folder)
    inner.write_bytes(inner.read_bytes()[: inner.stat().st_size // 2])
    n, text = _salvaged(folder)
    assert 0 < n < full and text.startswith(f"{inner}: truncated at byte ")
