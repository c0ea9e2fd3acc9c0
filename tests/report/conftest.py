"""Fixtures of the report tests: synthetic run directories (DESIGN.md contract)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import runs_factory  # noqa: E402

@pytest.fixture(scope="session")
def stack_all(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ``simulate --stack all`` folder: stack-1..4 and a top manifest (built once per session)."""
    return runs_factory.make_stack_all(tmp_path_factory.mktemp("runs") / "grasp")


@pytest.fixture(scope="session")
def plug_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One plugging run with dropouts in its control steps."""
    return runs_factory.make_run(tmp_path_factory.mktemp("runs") / "plug", stack="2", plugging=True,
                                 dropouts=(40, 41, 42, 100))
