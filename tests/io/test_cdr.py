"""The recorder's direct CDR encoders write exactly the bytes rosbags' serialize_cdr writes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamtool.io.logs import cdr, ros_typestore

TS = ros_typestore()
TY = TS.types
names = st.text(alphabet="abcxyz_/0123456789", min_size=0, max_size=11)
stamps = st.integers(min_value=0, max_value=2**62)
floats = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _hdr(stamp: int, frame: str):
    return TY["std_msgs/msg/Header"](stamp=TY["builtin_interfaces/msg/Time"](sec=stamp // 10**9 % 2**31,
                                                                             nanosec=stamp % 10**9), frame_id=frame)


def _ref(msg) -> bytes:
    return bytes(TS.serialize_cdr(msg, msg.__msgtype__))


def _v3(v):
    return TY["geometry_msgs/msg/Vector3"](x=v[0], y=v[1], z=v[2])


@settings(max_examples=25, deadline=None)
@given(stamp=stamps, frame=names, v=st.lists(floats, min_size=37, max_size=37))
def test_imu_pose_twist_bytes(stamp: int, frame: str, v: list[float]) -> None:
    stamp %= 2**31 * 10**9
    a = np.array(v)
    q = TY["geometry_msgs/msg/Quaternion"](x=a[0], y=a[1], z=a[2], w=a[3])
    imu = TY["sensor_msgs/msg/Imu"](header=_hdr(stamp, frame), orientation=q, orientation_covariance=a[4:13],
                                    angular_velocity=_v3(a[13:16]), angular_velocity_covariance=a[16:25],
                                    linear_acceleration=_v3(a[25:28]), linear_acceleration_covariance=a[28:37])
    assert cdr.imu(stamp, frame, a[0:4], a[4:13], a[13:16], a[16:25], a[25:28], a[28:37]) == _ref(imu)
    pose = TY["geometry_msgs/msg/PoseStamped"](header=_hdr(stamp, frame), pose=TY["geometry_msgs/msg/Pose"](
        position=TY["geometry_msgs/msg/Point"](x=a[4], y=a[5], z=a[6]), orientation=q))
    assert cdr.pose_stamped(stamp, frame, a[4:7], a[0:4]) == _ref(pose)
    tw = TY["geometry_msgs/msg/TwistStamped"](header=_hdr(stamp, frame), twist=TY["geometry_msgs/msg/Twist"](
        linear=_v3(a[7:10]), angular=_v3(a[10:13])))
    assert cdr.twist_stamped(stamp, frame, a[7:10], a[10:13]) == _ref(tw)


@settings(max_examples=25, deadline=None)
@given(stamp=stamps, frame=names, joint_names=st.lists(names, max_size=7), n_vel=st.integers(0, 1),
       label=names, text=st.text(max_size=40))
def test_joint_state_array_string_bytes(stamp: int, frame: str, joint_names: list[str], n_vel: int, label: str,
                                        text: str) -> None:
    stamp %= 2**31 * 10**9
    n = len(joint_names)
    pos = np.arange(n, dtype=float) * 0.1
    vel = pos * 2 if n_vel else np.zeros(0)
    js = TY["sensor_msgs/msg/JointState"](header=_hdr(stamp, frame), name=joint_names, position=pos, velocity=vel,
                                          effort=np.zeros(0))
    assert cdr.joint_state(stamp, frame, joint_names, pos, vel, np.zeros(0)) == _ref(js)
    dim = TY["std_msgs/msg/MultiArrayDimension"](label=label, size=n, stride=n)
    arr = TY["std_msgs/msg/Float64MultiArray"](layout=TY["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0),
                                               data=pos)
    assert cdr.float64_multi_array(label, pos) == _ref(arr)
    assert cdr.string(text) == _ref(TY["std_msgs/msg/String"](data=text))


@pytest.mark.parametrize(("frame", "encoding", "shape"), [("", "mono8", (3, 5)), ("cam", "bgr8", (2, 3, 3)),
                                                           ("c_opt", "mono16", (4, 7))])
def test_image_camera_info_compressed_bytes(frame: str, encoding: str, shape: tuple[int, ...]) -> None:
    stamp = 1_234_567_890_123
    dtype = np.uint16 if encoding == "mono16" else np.uint8
    a = (np.arange(int(np.prod(shape))) % 251).astype(dtype).reshape(shape)
    img = TY["sensor_msgs/msg/Image"](header=_hdr(stamp, frame), height=shape[0], width=shape[1], encoding=encoding,
                                      is_bigendian=0, step=a.strides[0], data=a.reshape(-1).view(np.uint8))
    assert cdr.image(stamp, frame, shape[0], shape[1], encoding, 0, a.strides[0], a) == _ref(img)
    K = np.array([[500.0, 0, 320], [0, 501, 240], [0, 0, 1]])
    P = np.hstack([K, np.zeros((3, 1))])
    for d in (np.zeros(5), np.zeros(0), np.arange(8.0)):
        for model in ("plumb_bob", "equidistant", ""):
            ci = TY["sensor_msgs/msg/CameraInfo"](
                header=_hdr(stamp, frame), height=480, width=640, distortion_model=model, d=d, k=K.reshape(-1),
                r=np.eye(3).reshape(-1), p=P.reshape(-1), binning_x=0, binning_y=0,
                roi=TY["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
            assert cdr.camera_info(stamp, frame, 480, 640, model, d, K, np.eye(3), P) == _ref(ci)
    data = np.frombuffer(b"\xff\xd8\xff\xe0abc", np.uint8)
    ci = TY["sensor_msgs/msg/CompressedImage"](header=_hdr(stamp, frame), format="jpeg", data=data)
    assert cdr.compressed_image(stamp, frame, "jpeg", data) == _ref(ci)
