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
* :mod:`~uamtool.io.rundir.transaction`: :func:`output_folder`, every output folder written as a
  transaction (hidden sibling renamed at the end, a lock, no silent reuse), :func:`plain_name`.
"""

from __future__ import annotations

from uamtool.io.rundir.reader import RunData, RunDirError, expand_runs, find_config, load_run, read_manifest
from uamtool.io.rundir.sink import FrameSink, RunSink, SceneLog
from uamtool.io.rundir.transaction import OutputFolder, describe_existing, output_folder, plain_name
from uamtool.io.rundir.writer import REQUIRED_COLUMNS, RunWriter, exception_reason, write_group_manifest, write_tum

__all__ = [
    "REQUIRED_COLUMNS",
    "FrameSink",
    "OutputFolder",
    "RunData",
    "RunDirError",
    "RunSink",
    "RunWriter",
    "SceneLog",
    "describe_existing",
    "exception_reason",
    "expand_runs",
    "find_config",
    "load_run",
    "output_folder",
    "plain_name",
    "read_manifest",
    "write_group_manifest",
    "write_tum",
]
