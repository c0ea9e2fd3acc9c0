"""uamtool.io.rundir: the run folder (docs/design.md "Run directory"), written and read in one place.

::

    runs/<name>/
      manifest.json        config, versions, seed, inputs (paths + sha256), start/end, status
      timeseries.parquet   one row per camera frame (REQUIRED_COLUMNS and more)
      timing.parquet       per-frame stage durations
      poses/estimate.tum   object pose estimates (TUM: t x y z qx qy qz qw)
      poses/groundtruth.tum
      recording.mcap       (simulate) every stream, see uamtool.io.logs.topics

* :mod:`~uamtool.io.rundir.writer`: :class:`RunWriter` and :func:`write_group_manifest`.
* :mod:`~uamtool.io.rundir.sink`: :class:`RunSink`, the frame sink of both drivers.
* :mod:`~uamtool.io.rundir.reader`: :func:`load_run` → :class:`RunData`, :func:`expand_runs`.
"""

from __future__ import annotations

from uamtool.io.rundir.reader import RunData, RunDirError, expand_runs, find_config, load_run, read_manifest
from uamtool.io.rundir.sink import FrameSink, RunSink, SceneLog
from uamtool.io.rundir.writer import REQUIRED_COLUMNS, RunWriter, write_group_manifest, write_tum

__all__ = [
    "REQUIRED_COLUMNS",
    "FrameSink",
    "RunData",
    "RunDirError",
    "RunSink",
    "RunWriter",
    "SceneLog",
    "expand_runs",
    "find_config",
    "load_run",
    "read_manifest",
    "write_group_manifest",
    "write_tum",
]
