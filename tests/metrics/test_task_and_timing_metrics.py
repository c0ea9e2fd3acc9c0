"""Task-error summaries and timing statistics on series with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from uamtool.metrics.task_errors import (activation_intervals, phase_changes, summarize_task_errors,
                                         task_activation_intervals, time_to_converge)
from uamtool.metrics.timing import (latency_stats, normalize_stage_columns, sampling_stats, stage_stats,
                                    timing_report)


def test_time_to_converge_is_the_last_crossing_below_the_threshold():
    t = np.arange(10.0)
    x = np.array([5, 3, 1, 0.5, 3, 0.5, 0.4, 0.3, 0.2, 0.1])
    assert time_to_converge(t, x, 1.0) == 5.0  # dips at t=3 but exceeds again at t=4
    assert np.isnan(time_to_converge(t, x, 0.05))
    assert time_to_converge(t, np.zeros(10), 1.0) == 0.0


def test_activation_intervals_of_each_subtask_from_the_active_tasks_column():
    """Hysteresis activation (Section VI): fov on for steps 2-4 and 7-end, cog never."""
    t = np.arange(10) * 0.1
    tasks = ["position,orientation"] * 2 + ["position,orientation,fov"] * 3 + ["position,orientation"] * 2 \
        + ["position,orientation,fov,joint_limits"] * 3
    acts = task_activation_intervals(t, tasks)
    assert [(i.start, i.end) for i in acts["fov"]] == [(pytest.approx(0.2), pytest.approx(0.5)),
                                                       (pytest.approx(0.7), pytest.approx(0.9))]
    assert len(acts["position"]) == 1 and "cog" not in acts
    assert activation_intervals(t, np.zeros(10, bool)) == []


def test_phase_changes_and_approach_end():
    t = np.arange(6.0)
    ph = ["approach", "approach", "grasp", "grasp", "done", "done"]
    ch = phase_changes(t, ph)
    assert [(c.t, c.before, c.after) for c in ch] == [(2.0, "approach", "grasp"), (4.0, "grasp", "done")]
    s = summarize_task_errors({"t": t, "phase": ph, "e_p_norm": [0.5, 0.2, 0.05, 0.01, 0.015, 0.01],
                               "joint_limit_distance": [0.3, 0.2, 0.1, 0.25, 0.3, 0.31],
                               "vision_ok": [True, True, False, True, True, True]})
    assert s.approach_end == 2.0
    assert s.final["e_p_norm"] == 0.01 and s.max["e_p_norm"] == 0.5
    assert s.time_to_converge["e_p_norm"] == 3.0  # below 2 cm from t = 3 s on
    assert s.min_joint_limit_distance == 0.1
    assert s.vision_ok_fraction == pytest.approx(5 / 6)


def test_stage_stats_count_deadline_misses_against_the_camera_period():
    rng = np.random.default_rng(0)
    n = 1000
    detect = rng.uniform(0.001, 0.003, n)
    detect[::100] = 0.05  # 10 frames over a 40 ms budget
    stats = {s.name: s for s in stage_stats({"detect": detect, "control": np.full(n, 0.001)}, budget=0.04)}
    assert stats["detect"].deadline_misses == 10 and stats["detect"].miss_fraction == pytest.approx(0.01)
    assert stats["detect"].max == 0.05
    assert stats["detect"].median == pytest.approx(np.median(detect))
    assert stats["detect"].p99 == pytest.approx(np.percentile(detect, 99))
    assert stats["total"].deadline_misses == 10
    assert "pose" not in stats  # missing stages are skipped


def test_sampling_stats_find_dropouts_and_missing_samples():
    t = np.arange(100) * 0.04
    t = np.delete(t, [10, 11, 12, 50])  # a gap of 4 periods (3 missing) and one of 2 (1 missing)
    s = sampling_stats(t)
    assert s.rate_hz == pytest.approx(25.0)
    assert s.dropouts == 2 and s.missing_samples == 4
    assert s.dropout_times == [pytest.approx(0.36), pytest.approx(1.96)]
    assert s.dt_max == pytest.approx(0.16)


def test_jitter_and_header_vs_log_latency():
    rng = np.random.default_rng(1)
    header = np.arange(200) * 0.01
    jitter = rng.normal(0, 0.001, 200)
    s = sampling_stats(header + jitter)
    assert s.jitter_std == pytest.approx(np.std(np.diff(header + jitter)))
    lat = latency_stats(header, header + 0.005 + np.abs(jitter))
    assert lat.min >= 0.005 and lat.median == pytest.approx(0.005 + np.median(np.abs(jitter)))


def test_timing_columns_of_either_naming_are_understood():
    """``detect_s``/``pnp_s`` (the run writer's names) map to the stage names."""
    cols = normalize_stage_columns({"render": [5.0, 5.0], "t": [0, 1], "pnp_s": [3, 4], "detect_s": [1, 2],
                                    "note": ["a", "b"]})
    assert list(cols) == ["t", "detect", "pose", "render"]  # pipeline order, extras after, text dropped
    rep = timing_report({"t": np.arange(3) * 0.04, "decode_s": [0.001] * 3, "render": [0.5] * 3}, None, 0.04)
    stages = {s["stage"]: s for s in rep["stages"]}
    assert list(stages) == ["decode", "render", "total"]
    assert stages["total"]["max_s"] == pytest.approx(0.001)  # a simulator's render is not pipeline time
    assert stages["render"]["deadline_misses"] == 3
