"""uamtool.record: everything a run writes (DESIGN.md "Run directory").

* :class:`RunWriter`: ``manifest.json``, ``timeseries.parquet``, ``timing.parquet``, ``poses/*.tum``.
* :class:`McapRecorder`: ``recording.mcap`` with standard ROS 2 messages; default topic names in
  :mod:`uamtool.record.topics`.
* :mod:`uamtool.record.files`: atomic writes.
* :func:`convert_log`: copy a log to ROS 1 ``.bag``, ROS 2 sqlite3 or ROS 2 MCAP with rosbags.
"""

from __future__ import annotations

from uamtool.record import topics
from uamtool.record.convert import convert_log
from uamtool.record.mcap_recorder import McapRecorder, ros_typestore, seconds_to_ns
from uamtool.record.run_writer import REQUIRED_COLUMNS, RunWriter, write_group_manifest, write_tum

__all__ = [
    "REQUIRED_COLUMNS",
    "McapRecorder",
    "RunWriter",
    "convert_log",
    "ros_typestore",
    "seconds_to_ns",
    "topics",
    "write_group_manifest",
    "write_tum",
]
