"""Many runs at once: replays of many logs, simulate sweeps and calibration checks (``uamtool batch``).

* :mod:`~uamtool.batch.spec`: batch files (TOML) and log globs → jobs with stable ids;
* :mod:`~uamtool.batch.job`: the one job function, run by either executor;
* :mod:`~uamtool.batch.executors`: a local process pool (spawn) or an existing Dask cluster;
* :mod:`~uamtool.batch.summary`: the summary table (parquet, CSV, markdown);
* :mod:`~uamtool.batch.check`: CI thresholds and JUnit XML;
* :mod:`~uamtool.batch.run`: :func:`run_batch`, the whole batch folder.
"""

from uamtool.batch.check import JobVerdict, Threshold, evaluate, junit_xml, load_thresholds
from uamtool.batch.job import run_job
from uamtool.batch.run import BatchResult, run_batch
from uamtool.batch.spec import BatchSpec, Job, jobs_from_logs, load_batch, parse_batch, parse_range
from uamtool.batch.summary import comparable

__all__ = [
    "BatchResult",
    "BatchSpec",
    "Job",
    "JobVerdict",
    "Threshold",
    "comparable",
    "evaluate",
    "jobs_from_logs",
    "junit_xml",
    "load_batch",
    "load_thresholds",
    "parse_batch",
    "parse_range",
    "run_batch",
    "run_job",
]
