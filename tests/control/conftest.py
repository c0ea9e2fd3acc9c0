"""Fixtures of the control tests."""

from __future__ import annotations

import pytest

from uamtool.model import UamModel


@pytest.fixture(scope="session")
def model() -> UamModel:
    """The Section VI vehicle (docs/math.md S.1.4 reference geometry)."""
    return UamModel.default()
