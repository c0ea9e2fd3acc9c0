"""uamtool.replay: recorded logs in (ROS 1 / ROS 2 bags, MCAP), camera frames with associated streams out.

* :func:`open_log` → :class:`LogSource`; :meth:`LogSource.frames` yields :class:`LogFrame`.
* :func:`load_topic_map` / :func:`propose_topic_map`: which topic is which stream.
* :mod:`uamtool.replay.loginfo`: what is in a log (``uamtool info``).
"""

from __future__ import annotations

from uamtool.replay.messages import CameraInfo
from uamtool.replay.sources import LogFrame, LogSource, ReplaySummary, open_log
from uamtool.replay.topicmap import PoseStream, TopicMap, load_topic_map, propose_topic_map, topic_map_from_dict

__all__ = [
    "CameraInfo",
    "LogFrame",
    "LogSource",
    "PoseStream",
    "ReplaySummary",
    "TopicMap",
    "load_topic_map",
    "open_log",
    "propose_topic_map",
    "topic_map_from_dict",
]
