"""The README's library example ("As a library") runs as printed and gives the law's command."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from uamtool.control import Level, solve_priority
from uamtool.control.tasks import CenterOfGravity, GripperOrientation, GripperPosition
from uamtool.model import UamModel, UamState

README = Path(__file__).resolve().parents[2] / "README.md"


def test_the_readme_library_example_runs_and_moves_the_gripper_toward_its_target() -> None:
    (block,) = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
    model = UamModel.default()
    s = UamState([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], model.q_initial)
    p, R = np.array([0.3, 0.1, 0.4]), np.diag([1.0, -1.0, -1.0])
    scope = {"model": model, "s": s, "p": p, "R": R, "varpi": np.zeros(2)}
    exec(compile(block, "README.md", "exec"), scope)  # noqa: S102 - the repository's own README
    v = scope["v"]
    assert v.shape == (model.n_controlled,) and np.isfinite(v).all()
    # the same stack built here gives the same command, and it reduces the position error
    levels = [Level.of(GripperPosition(p).evaluate(model, s), GripperOrientation(R).evaluate(model, s), name="main"),
              Level.of(CenterOfGravity().evaluate(model, s), name="cog")]
    np.testing.assert_array_equal(v, solve_priority(levels, np.zeros(2)).v)
    e = GripperPosition(p).evaluate(model, s)
    dt = 1e-4
    s2 = s.advanced(v, np.zeros(2), dt)
    assert GripperPosition(p).evaluate(model, s2).value[0] < e.value[0]
