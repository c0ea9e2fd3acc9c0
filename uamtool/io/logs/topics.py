"""Default topic and frame names of uamtool recordings (``recording.mcap``).

These are the names :class:`uamtool.io.logs.McapRecorder` uses unless told otherwise, and the
names :func:`uamtool.io.logs.topicmap.propose_topic_map` recognises first. Every stream is a
standard ROS 2 message type so Foxglove, ``ros2 bag`` and Rerun open the file too.

========================== =============================== ==================================
topic                      type                            content
========================== =============================== ==================================
/uam/camera/image_raw      sensor_msgs/msg/Image           the downward camera (mono8 / bgr8)
/uam/camera/image/compressed sensor_msgs/msg/CompressedImage the same, PNG/JPEG (alternative)
/uam/camera/camera_info    sensor_msgs/msg/CameraInfo      intrinsics, one per image
/uam/imu                   sensor_msgs/msg/Imu             gyro (rad/s) and accelerometer in B
/mocap/uam/pose            geometry_msgs/msg/PoseStamped   measured base pose ``T_world_body``
/uam/joint_states          sensor_msgs/msg/JointState      arm encoders (rad, rad/s)
/uam/cmd_vel               geometry_msgs/msg/TwistStamped  v* of the law: linear = ȯ_b (world),
                                                           angular = (0, 0, ω_z) (world)
/uam/cmd                   std_msgs/msg/Float64MultiArray  the whole v* = [ȯ_b, ω_z, q̇];
                                                           ``layout.dim[0].label`` lists the
                                                           component names, comma-separated
/uam/control/state         std_msgs/msg/String             one JSON object per control step
                                                           (task errors, active stack, phase…)
/groundtruth/uam/pose      geometry_msgs/msg/PoseStamped   true base pose (simulation)
/groundtruth/<obj>/pose    geometry_msgs/msg/PoseStamped   true object pose ``T_world_obj``
/tf_static                 tf2_msgs/msg/TFMessage          fixed transforms (e.g. body→camera)
========================== =============================== ==================================

Frames (``header.frame_id``): ``world`` for poses and commands, ``uam/base_link`` for the body
B, ``uam/camera_optical`` for the camera (optical convention), ``uam/imu`` for the IMU.
"""

from __future__ import annotations

__all__ = [
    "CAMERA_INFO",
    "CMD",
    "CMD_VEL",
    "COMPRESSED_IMAGE",
    "CONTROL_STATE",
    "FRAME_BODY",
    "FRAME_CAMERA",
    "FRAME_IMU",
    "FRAME_WORLD",
    "GROUNDTRUTH_BASE",
    "IMAGE",
    "IMU",
    "JOINT_STATES",
    "MOCAP_BASE",
    "TF_STATIC",
    "groundtruth_object",
]

IMAGE = "/uam/camera/image_raw"
COMPRESSED_IMAGE = "/uam/camera/image/compressed"
CAMERA_INFO = "/uam/camera/camera_info"
IMU = "/uam/imu"
MOCAP_BASE = "/mocap/uam/pose"
JOINT_STATES = "/uam/joint_states"
CMD_VEL = "/uam/cmd_vel"
CMD = "/uam/cmd"
CONTROL_STATE = "/uam/control/state"
GROUNDTRUTH_BASE = "/groundtruth/uam/pose"
TF_STATIC = "/tf_static"

FRAME_WORLD = "world"
FRAME_BODY = "uam/base_link"
FRAME_CAMERA = "uam/camera_optical"
FRAME_IMU = "uam/imu"


def groundtruth_object(name: str) -> str:
    """Topic of the ground-truth pose of object ``name`` (e.g. ``/groundtruth/target/pose``)."""
    return f"/groundtruth/{name}/pose"
