"""Arms of any length fly (issue "bring your own UAM"): a 5-DoF and a 7-DoF URDF arm on the Section VI
base each fly the grasp scenario with ideal vision in all four stacks and reach 1 cm / 1 deg.

The scenario names its vehicle (``vehicle = "<path>.toml"``), so the test overrides that one key of the
shipped ``grasp`` scenario; the numbers come from each run's ``timeseries.parquet`` (the controller's
estimate ``e_*`` and the simulator's truth ``true_e_*``).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from uamtool.model import UamModel
from uamtool.sim.run import simulate
from uamtool.sim.scenario import load_scenario

DATA = Path(__file__).resolve().parents[1] / "model" / "data"
ARMS = {"uam5": 5, "uam7": 7}
STACKS = ["1", "2", "3", "4"]


@pytest.fixture(scope="module", params=list(ARMS))
def arm_runs(request: pytest.FixtureRequest,
             tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict[str, pd.DataFrame]]:
    name = request.param
    out = tmp_path_factory.mktemp(name)
    vehicle = DATA / f"{name}.toml"
    assert UamModel.from_file(vehicle).dof == ARMS[name]
    scenario = load_scenario("grasp").with_overrides({"vehicle": str(vehicle)})
    simulate(scenario, STACKS, out / "runs", vision="ideal", seed=1, record=False)
    return name, {s: pd.read_parquet(out / "runs" / f"stack-{s}" / "timeseries.parquet") for s in STACKS}


@pytest.mark.slow  # four closed-loop stacks per arm (about 10 s per arm here)
def test_each_arm_grasps_in_every_stack_within_1_cm_and_1_deg(arm_runs: tuple[str, dict[str, pd.DataFrame]]) -> None:
    name, runs = arm_runs
    for s, ts in runs.items():
        assert [c for c in ts.columns if c.startswith("cmd_dq")] == [f"cmd_dq{i + 1}" for i in range(ARMS[name])]
        done = ts[ts.done]
        assert len(done) and ts.iloc[-1].gripper_close, f"{name} stack {s}: the grasp was not declared"
        first = done.iloc[0]
        assert first.e_p_norm < 0.01 and first.e_o_deg < 1.0, f"{name} stack {s}: {first.e_p_norm}, {first.e_o_deg}"
        assert first.true_e_p_norm < 0.01 and first.true_e_o_deg < 1.0, (
            f"{name} stack {s}: true error {first.true_e_p_norm * 100:.2f} cm, {first.true_e_o_deg:.2f} deg")
