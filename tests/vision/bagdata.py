"""A small synthetic ROS 2 calibration log (MCAP) written with rosbags: rendered chessboard or
marker images at known poses, CameraInfo, and PoseStamped mocap of the body (and the target)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uamtool.geometry import invert, make_transform, matrix_to_quat, rpy_to_matrix
from uamtool.vision import ObjectModel, PinholeCamera
from uamtool.vision.calibration import CalibrationPattern
from uamtool.vision.synthetic import render_markers, render_planes

CAM = PinholeCamera(np.array([[525.0, 0.0, 319.5], [0.0, 525.0, 239.5], [0.0, 0.0, 1.0]]), np.zeros(5), 640, 480)
X_TRUE = make_transform(rpy_to_matrix(np.radians([150.0, 0.0, -90.0])), [0.5, 0.0, -0.05])  # T_body_cam
T_WORLD_BOARD = make_transform(rpy_to_matrix([0.0, 0.0, 0.4]), [1.5, 0.2, 0.0])
TOPICS = """[camera]
image = "/cam/image_raw"
info = "/cam/camera_info"

[base_pose]
topic = "/mocap/body/pose"
"""
TRACKED = TOPICS + '\n[groundtruth]\ntarget = "/mocap/target/pose"\n'


def camera_poses(n: int, seed: int, centre: np.ndarray, distance=(0.5, 0.7)) -> list[np.ndarray]:
    """T_cam_target poses looking at ``centre`` (target frame) from varied directions."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        R = rpy_to_matrix([np.pi + rng.uniform(-0.45, 0.45), rng.uniform(-0.45, 0.45), rng.uniform(-np.pi, np.pi)])
        # target z points away from the camera for an OpenCV board frame (z into the board)
        t = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(*distance)])
        T = make_transform(R, t)
        T[:3, 3] -= T[:3, :3] @ centre
        out.append(T)
    return out


def write_calibration_log(path: Path, *, target: str = "chessboard", n: int = 12, seed: int = 0,
                          tracked: bool = False, with_info: bool = True) -> dict:
    """Write the log; returns the ground truth (T_body_cam, poses)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Image = ts.types["sensor_msgs/msg/Image"]
    Info = ts.types["sensor_msgs/msg/CameraInfo"]
    Pose = ts.types["geometry_msgs/msg/PoseStamped"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    P = ts.types["geometry_msgs/msg/Pose"]
    Point = ts.types["geometry_msgs/msg/Point"]
    Quat = ts.types["geometry_msgs/msg/Quaternion"]
    ROI = ts.types["sensor_msgs/msg/RegionOfInterest"]

    if target == "chessboard":
        pattern = CalibrationPattern.parse("chessboard:9x6:0.025")
        tex, w, h, T_bt = pattern.texture()
        centre = T_bt[:3, 3]
        # a board frame has z into the board: look along +z, i.e. the flip of a marker pose
        flip = make_transform(np.diag([1.0, -1.0, -1.0]), np.zeros(3))
        poses = [T @ flip for T in camera_poses(n, seed, np.zeros(3))]
        poses = [make_transform(T[:3, :3], T[:3, 3] - T[:3, :3] @ centre) for T in poses]
    else:
        model = ObjectModel.from_markers([(i, 0.08, make_transform(np.eye(3), [x, y, 0.0]))
                                          for i, (x, y) in enumerate([(-0.1, 0.1), (0.1, 0.1), (0.1, -0.1),
                                                                      (-0.1, -0.1)])])
        poses = camera_poses(n, seed, np.zeros(3), (0.6, 0.8))
    rng = np.random.default_rng(seed + 1)

    def header(t_ns: int, frame: str):
        return Header(stamp=Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), frame_id=frame)

    def pose_msg(t_ns: int, T: np.ndarray, frame: str = "world"):
        q = matrix_to_quat(T[:3, :3])
        return Pose(header=header(t_ns, frame), pose=P(position=Point(x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                                                        orientation=Quat(x=q[1], y=q[2], z=q[3], w=q[0])))

    truth = {"T_body_cam": X_TRUE, "T_world_body": [], "T_cam_target": poses}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as wr:
        c_img = wr.add_connection("/cam/image_raw", Image.__msgtype__, typestore=ts)
        c_info = wr.add_connection("/cam/camera_info", Info.__msgtype__, typestore=ts) if with_info else None
        c_body = wr.add_connection("/mocap/body/pose", Pose.__msgtype__, typestore=ts)
        c_tgt = wr.add_connection("/mocap/target/pose", Pose.__msgtype__, typestore=ts) if tracked else None
        for i, T_ct in enumerate(poses):
            T_wt = T_WORLD_BOARD
            if tracked:
                T_wt = make_transform(rpy_to_matrix(rng.uniform(-0.3, 0.3, 3)), [1.5, 0.2, 0.0] + rng.uniform(-0.2, 0.2, 3))
            T_wb = T_wt @ invert(T_ct) @ invert(X_TRUE)
            truth["T_world_body"].append(T_wb)
            t = 1_000_000_000 * (i + 1)
            if target == "chessboard":
                img = render_planes(CAM, [(tex, w, h, T_ct @ T_bt)], background=120, noise_sigma=1.0, rng=rng)
            else:
                img = render_markers(CAM, model, T_ct, noise_sigma=1.0, rng=rng)
            # mocap holds the pose around each frame (interpolation is then exact)
            for dt in (-2_000_000, 2_000_000):
                wr.write(c_body, t + dt, ts.serialize_cdr(pose_msg(t + dt, T_wb), Pose.__msgtype__))
                if c_tgt is not None:
                    wr.write(c_tgt, t + dt, ts.serialize_cdr(pose_msg(t + dt, T_wt), Pose.__msgtype__))
            if c_info is not None:
                info = Info(header=header(t, "cam"), height=480, width=640, distortion_model="plumb_bob",
                            d=np.zeros(5), k=CAM.K.reshape(-1), r=np.eye(3).reshape(-1),
                            p=np.hstack([CAM.K, np.zeros((3, 1))]).reshape(-1), binning_x=0, binning_y=0,
                            roi=ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
                wr.write(c_info, t, ts.serialize_cdr(info, Info.__msgtype__))
            msg = Image(header=header(t, "cam"), height=480, width=640, encoding="mono8", is_bigendian=0, step=640,
                        data=img.reshape(-1))
            wr.write(c_img, t + 1_000_000, ts.serialize_cdr(msg, Image.__msgtype__))
    return truth
