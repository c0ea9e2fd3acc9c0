"""The paper's scenarios in closed loop, dynamic simulation (docs/math.md S.6.6).

Numbers come from the run's own files: each module-scoped fixture runs ``uamtool.sim.run.simulate``
once into a temporary folder and the tests read ``timeseries.parquet`` and ``manifest.json``. The
tests of the four-stack fixtures are ``slow`` (the rendered grasp needs pixels: with ideal vision's
corner noise the orientation test's 3 deg bound does not hold); the short fault and seed runs are not.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from uamtool.sim.run import simulate
from uamtool.sim.scenario import load_scenario


@pytest.fixture(scope="module")
def grasp_runs(tmp_path_factory) -> dict[str, pd.DataFrame]:
    out = tmp_path_factory.mktemp("grasp")
    simulate(load_scenario("grasp"), ["1", "2", "3", "4"], out, vision="rendered", seed=1, record=False)
    return {s: pd.read_parquet(out / f"stack-{s}" / "timeseries.parquet") for s in "1234"} | {"_dir": out}


def phase_end(ts: pd.DataFrame, phase: str) -> float:
    return float(ts.loc[ts.phase == phase, "t"].max())


@pytest.mark.slow  # the shared fixture runs four closed-loop stacks
def test_grasp_each_stack_reaches_the_final_pose_and_closes_the_gripper(grasp_runs):
    for s in "1234":
        ts = grasp_runs[s]
        last = ts.iloc[-1]
        assert last.done and last.gripper_close, f"stack {s} did not finish"
        done_rows = ts[ts.done]
        first = done_rows.iloc[0]
        assert first.e_p_norm < 0.01 and first.e_o_deg < 1.0
        manifest = json.loads((grasp_runs["_dir"] / f"stack-{s}" / "manifest.json").read_text())
        assert manifest["status"] == "complete"
        assert list(manifest)[-1] == "status"


@pytest.mark.slow  # the shared fixture runs four closed-loop stacks
def test_grasp_approach_takes_distance_over_cruise_speed_and_stacks_agree(grasp_runs):
    """S.6.6 items 1-2, 7: ||e_p||(0) ~ 1.26 m, about 15 s of approach, timings within 1 s across stacks."""
    approach, grasp = [], []
    for s in "1234":
        ts = grasp_runs[s]
        assert ts.e_p_norm.iloc[0] == pytest.approx(1.263, abs=0.05)
        approach.append(phase_end(ts, "approach"))
        grasp.append(float(ts.loc[ts.done, "t"].min()))
        cruise = ts[(ts.e_p_norm > 0.3) & (ts.phase == "approach") & (ts.t > 2.0)]
        slope = np.polyfit(cruise.t, cruise.e_p_norm, 1)[0]
        assert slope == pytest.approx(-0.10, abs=0.01)
    assert 13.0 < min(approach) and max(approach) < 19.0
    assert max(approach) - min(approach) < 1.0
    assert max(grasp) - min(grasp) < 1.0


@pytest.mark.slow  # the shared fixture runs four closed-loop stacks
def test_grasp_orientation_converges_in_seconds_and_lower_tasks_do_not_degrade_it(grasp_runs):
    """S.6.6 items 6 and 11: a few degrees at the start, below 2 deg within 5 s, and it stays there
    in every stack: the lower tasks do not visibly disturb the main task."""
    for s in "1234":
        ts = grasp_runs[s]
        assert 3.0 < ts.e_o_deg.iloc[0] < 8.0
        t2 = float(ts.loc[ts.e_o_deg < 2.0, "t"].min())
        assert t2 < 5.0
        assert ts.loc[ts.t > t2, "e_o_deg"].max() < 3.0, f"stack {s}"


@pytest.mark.slow  # the shared fixture runs four closed-loop stacks
def test_grasp_fov_task_keeps_the_image_error_lower_than_stack_1(grasp_runs):
    """S.6.6 item 8: with the FoV task (stacks 2-4) ||e_s|| is smaller than without it (stack 1).

    Stack 1 exceeds the 0.22 activation threshold; after the first activation (and the first
    2 s, where the vehicle's initial tilt moves the image in every stack, as docs/math.md S.6.3 takes
    the maximum) stacks 2-4 keep the error lower, in the mean and in the maximum of the approach.
    """
    one = grasp_runs["1"]
    assert one.e_s_norm.max() > 0.22 and not one.active_tasks.str.contains("fov").any()
    for s in "234":
        ts = grasp_runs[s]
        on = ts[ts.active_tasks.str.contains("fov")]
        assert len(on), f"FoV never activated in stack {s}"
        t0 = max(float(on.t.min()), 2.0)
        window = (one.t > t0) & (one.t < phase_end(one, "approach"))
        mine = (ts.t > t0) & (ts.t < phase_end(ts, "approach"))
        assert ts.loc[mine, "e_s_norm"].max() < one.loc[window, "e_s_norm"].max()
        assert ts.loc[mine, "e_s_norm"].mean() < one.loc[window, "e_s_norm"].mean()


@pytest.mark.slow  # the shared fixture runs four closed-loop stacks
def test_grasp_cog_task_reduces_the_cog_offset_and_joint_limits_task_keeps_more_margin(grasp_runs):
    """S.6.6 items 9-10: initial CoG offset 7.6 cm; stacks 3-4 clearly lower mean; stack 4 more joint margin than 3."""
    means = {s: float(grasp_runs[s].e_g_norm.mean()) for s in "1234"}
    assert grasp_runs["1"].e_g_norm.iloc[0] == pytest.approx(0.076, abs=0.004)
    assert max(means["3"], means["4"]) < 0.8 * min(means["1"], means["2"])
    assert grasp_runs["4"].joint_limit_distance.min() > grasp_runs["3"].joint_limit_distance.min()


@pytest.fixture(scope="module")
def plug_runs(tmp_path_factory) -> dict[str, pd.DataFrame]:
    out = tmp_path_factory.mktemp("plug")
    simulate(load_scenario("plug"), ["1", "2", "3", "4"], out, vision="ideal", seed=2, record=False)
    return {s: pd.read_parquet(out / f"stack-{s}" / "timeseries.parquet") for s in "1234"}


@pytest.mark.slow  # the shared fixture runs four closed-loop stacks
def test_plug_reaches_1cm_1deg_with_the_joint_margin_above_20_percent(plug_runs):
    """Section VII / S.6.6 item 12: ~40 cm start, 5 cm pre-plug, FoV off while plugging, margin > 0.2."""
    for s in "1234":
        ts = plug_runs[s]
        assert ts.e_p_norm.iloc[0] == pytest.approx(0.41, abs=0.03)
        assert ts.iloc[-1].done, f"stack {s} did not plug"
        first = ts[ts.done].iloc[0]
        assert first.e_p_norm < 0.01 and first.e_o_deg < 1.0
        assert ts.joint_limit_distance.min() > 0.2
        plugging = ts[ts.phase == "plug"]
        assert len(plugging) and not plugging.active_tasks.str.contains("fov").any()


@pytest.mark.slow  # the shared fixture runs four closed-loop stacks
def test_plug_cog_error_is_reported_against_the_papers_4cm(plug_runs):
    """The paper reports a CoG error below 4 cm; docs/math.md S.6.4: with this geometry it is larger
    (the figure depends on arm and camera geometry), so this is reported, not enforced."""
    for s in "1234":
        e_g = plug_runs[s].e_g_norm
        assert np.isfinite(e_g).all() and e_g.max() < 0.2
    print({s: round(float(plug_runs[s].e_g_norm.mean()), 4) for s in "1234"})


def test_a_lost_marker_for_1s_holds_and_the_mission_resumes(tmp_path):
    """Physics sanity (issue 5): 1 s without a marker does not crash; the pipeline holds and says so."""
    sc = load_scenario("grasp").with_overrides({"duration": 9.0, "faults.occlude": [[4.0, 5.0]]})
    [(run_dir, summary)] = simulate(sc, ["2"], tmp_path / "lost", vision="ideal", seed=3, record=False)
    ts = pd.read_parquet(run_dir / "timeseries.parquet")
    lost = ts[(ts.t >= 4.0) & (ts.t < 5.0)]
    assert len(lost) >= 24 and not lost.vision_ok.any() and lost.holding.all() and lost.occluded.all()
    assert np.all(np.isfinite(ts[["cmd_vx", "cmd_vy", "cmd_vz", "base_x", "base_z"]].to_numpy()))
    after = ts[ts.t > 5.5]
    assert after.vision_ok.all() and not after.holding.any()
    assert after.e_p_norm.iloc[-1] < lost.e_p_norm.iloc[0] - 0.2  # approach resumed at cruise speed
    assert summary.t_end == pytest.approx(9.0, abs=0.05)


def test_thrust_saturation_for_1s_does_not_crash_and_is_reported(tmp_path):
    """Physics sanity (issue 5): motors capped at 1.02x hover thrust for 1 s saturate; the run goes on."""
    sc = load_scenario("grasp").with_overrides({"duration": 7.0, "faults.weak_motors": [[3.0, 4.0, 1.02]]})
    [(run_dir, summary)] = simulate(sc, ["1"], tmp_path / "weak", vision="ideal", seed=4, record=False)
    ts = pd.read_parquet(run_dir / "timeseries.parquet")
    weak = ts[(ts.t >= 3.0) & (ts.t < 4.0)]
    assert weak.thrust_saturated.any() and not ts[ts.t < 2.9].thrust_saturated.any()
    assert np.all(np.isfinite(ts[["cmd_vx", "base_x", "base_z", "e_p_norm"]].to_numpy()))
    assert ts.e_p_norm.iloc[-1] < ts.e_p_norm.iloc[0] - 0.4  # the approach went on
    assert summary.t_end == pytest.approx(7.0, abs=0.05)


def test_same_seed_gives_identical_outputs_and_another_seed_does_not(tmp_path):
    sc = load_scenario("grasp").with_overrides({"duration": 2.0})
    runs = []
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        [(run_dir, _)] = simulate(sc, ["4"], tmp_path / name, vision="ideal", seed=seed, record=False)
        runs.append(pd.read_parquet(run_dir / "timeseries.parquet"))
    pd.testing.assert_frame_equal(runs[0], runs[1])
    assert not runs[0][["base_x", "cmd_vx"]].equals(runs[2][["base_x", "cmd_vx"]])


@pytest.mark.parametrize(("text", "message"), [
    ("duration = -1", r"duration: must be > 0, got -1"),
    ("duration = 1\n[controller]\ngainz = 1", r"controller\.gainz: unknown key"),
    ("duration = 1\n[controller]\ntau = 5.0", r"tau: must be > 0 and < 1/max\(gain\)"),
    ('duration = 1\n[stacks]\n1 = ["main", "wings"]', r"stacks\.1: must be a list of task names"),
])
def test_bad_scenarios_give_an_error_naming_the_field(tmp_path, text, message):
    from uamtool.errors import ConfigError

    path = tmp_path / "scenario.toml"
    head, _, rest = text.partition("\n")  # top-level key first, then [start], then the text's tables
    path.write_text(f'name = "x"\nvehicle = "section6-quadrotor"\nobject = "target"\n{head}\n'
                    f"[start]\ngripper_offset = [0.5, 0.0, 0.5]\n{rest}\n")
    with pytest.raises(ConfigError, match=message):
        load_scenario(path)
