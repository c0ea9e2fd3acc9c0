"""uamtool.io.logs: ROS logs in and out.

Reading (ROS 1 ``.bag``, ROS 2 bag folders, bare ``.mcap``/``.db3``, with rosbags ``AnyReader``):

* :func:`open_log` → :class:`LogSource`; :meth:`LogSource.frames` yields :class:`LogFrame`, one per
  camera frame with the other streams associated. The work is split in three modules:
  :mod:`~uamtool.io.logs.reader` (opening a log, checking it against the topic map, the message
  stream), :mod:`~uamtool.io.logs.association` (per-stream buffers; nearest, interpolated, latest
  and averaged samples) and :mod:`~uamtool.io.logs.emission` (:class:`LogFrame`\\ s from them).
* :func:`load_topic_map` / :func:`propose_topic_map`: which topic is which stream.
* :mod:`uamtool.io.logs.info`: what is in a log (``uamtool info``).
* :mod:`uamtool.io.logs.messages`: ROS messages to small dataclasses (:class:`CameraInfo`...).

Writing:

* :class:`McapRecorder`: ``recording.mcap`` with standard ROS 2 messages; default topic names in
  :mod:`uamtool.io.logs.topics`, CDR encoders in :mod:`uamtool.io.logs.cdr`.
* :func:`convert_log`: copy a log to ROS 1 ``.bag``, ROS 2 sqlite3 or ROS 2 MCAP with rosbags.
"""

from __future__ import annotations

from uamtool.io.logs import cdr, topics
from uamtool.io.logs.association import SIMULATOR_ASSOCIATION
from uamtool.io.logs.convert import convert_log
from uamtool.io.logs.emission import LogFrame, LogSource, ReplaySummary, open_log
from uamtool.io.logs.messages import CameraInfo
from uamtool.io.logs.reader import open_reader
from uamtool.io.logs.recorder import McapRecorder, ros_typestore, seconds_to_ns
from uamtool.io.logs.topicmap import PoseStream, TopicMap, load_topic_map, propose_topic_map, topic_map_from_dict

__all__ = [
    "SIMULATOR_ASSOCIATION",
    "CameraInfo",
    "LogFrame",
    "LogSource",
    "McapRecorder",
    "PoseStream",
    "ReplaySummary",
    "TopicMap",
    "cdr",
    "convert_log",
    "load_topic_map",
    "open_log",
    "open_reader",
    "propose_topic_map",
    "ros_typestore",
    "seconds_to_ns",
    "topic_map_from_dict",
    "topics",
]
