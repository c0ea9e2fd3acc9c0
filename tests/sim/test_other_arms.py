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
ARMS = {"uam5": 5, "uam5-tilt": 5, "uam7": 7}
STACKS = ["1", "2", "3", "4"]

# uam5 as written (yaw, three pitches, roll about the gripper axis) is at its wrist singularity at the grasp
# pose: with the gripper pointing down, [e_z, J_o] has rank 2 and the rotation it cannot make is about body x,
# the base's roll axis. The vehicle rolls to move sideways, the gripper tilts with it, the arm cannot take the
# tilt out, and the vector main task commands rad/s of base_yaw, wrist_roll and omega_z without settling
# (stacks 1, 3, 4; even with a pure-yaw orientation error). The arm's data, not the law: uam7 flies, and so does
# uam5-tilt, the same arm with its wrist able to tilt about x.
SINGULAR = pytest.mark.xfail(strict=True, reason="tests/model/data/uam5.urdf: wrist singular at the grasp pose")


def _vehicle(name: str, folder: Path) -> Path:
    """The vehicle file of ``name``; ``uam5-tilt`` is uam5 with axes (z, y, y, x, y): its fourth joint tilts the
    wrist about x, its fifth pitches, and q_initial gives the fifth the pitch the fourth had."""
    if name != "uam5-tilt":
        return DATA / f"{name}.toml"
    urdf = (DATA / "uam5.urdf").read_text(encoding="utf-8")
    for joint, axis in (("wrist_pitch", "1.0 0.0 0.0"), ("wrist_roll", "0.0 1.0 0.0")):
        head, _, tail = urdf.partition(f'<joint name="{joint}"')
        old, _, rest = tail.partition("<axis xyz=")
        urdf = f'{head}<joint name="{joint}"{old}<axis xyz="{axis}"{rest[rest.index("/>"):]}'
    (folder / "uam5.urdf").write_text(urdf, encoding="utf-8")
    toml = (DATA / "uam5.toml").read_text(encoding="utf-8")
    old, new = "q_initial_deg = [0.0, -40.0, 60.0, -20.0, 0.0]", "q_initial_deg = [0.0, -40.0, 60.0, 0.0, -20.0]"
    assert old in toml
    toml = toml.replace(old, new)
    (folder / "uam5-tilt.toml").write_text(toml, encoding="utf-8")
    return folder / "uam5-tilt.toml"


@pytest.fixture(scope="module", params=[pytest.param(n, marks=SINGULAR) if n == "uam5" else n for n in ARMS])
def arm_runs(request: pytest.FixtureRequest,
             tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict[str, pd.DataFrame]]:
    name = request.param
    out = tmp_path_factory.mktemp(name)
    vehicle = _vehicle(name, out)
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
