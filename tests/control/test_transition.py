"""Smooth stack transitions, eq. (17) (docs/math.md S.4.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uamtool.control import SmoothTransition
from uamtool.errors import ConfigError


def test_command_is_continuous_at_the_switch_and_equals_v_new_plus_delta_over_e_at_tau() -> None:
    """v(t_s) = v_applied(t_s^-) and v(t_s + tau) = v_new + e^-1 Delta (S.6.6 unit checks)."""
    tr = SmoothTransition(0.3)
    v_old, v_new = np.array([0.1, 0.0, -0.05, 0.2]), np.array([0.0, 0.1, 0.0, -0.1])
    tr.start(2.0, v_old, v_new)
    np.testing.assert_allclose(tr.apply(2.0, v_new), v_old, atol=1e-15)
    np.testing.assert_allclose(tr.apply(2.3, v_new), v_new + math.exp(-1.0) * (v_old - v_new), atol=1e-15)


def test_smoothing_term_vanishes_as_exp_minus_t_over_tau() -> None:
    """||v(t) - v_new(t)|| = exp(-(t - t_s)/tau) ||Delta|| for any moving v_new(t)."""
    tr = SmoothTransition(0.25)
    delta = np.array([0.3, -0.4])
    tr.start(1.0, delta, np.zeros(2))
    for t in np.linspace(1.0, 3.0, 41):
        v_new = np.array([math.sin(t), math.cos(t)])
        np.testing.assert_allclose(np.linalg.norm(tr.apply(t, v_new) - v_new), math.exp(-(t - 1.0) / 0.25) * 0.5,
                                   rtol=1e-12, atol=1e-12)
    assert tr.weight(1.0 + 30 * 0.25) == 0.0


def test_a_switch_during_a_transient_starts_from_the_blended_command() -> None:
    """Re-entrant rule: the old command of a second switch is the currently applied one."""
    tr = SmoothTransition(0.3)
    tr.start(0.0, np.array([1.0]), np.array([0.0]))
    applied = tr.apply(0.1, np.array([0.0]))
    tr.start(0.1, applied, np.array([0.5]))
    np.testing.assert_allclose(tr.apply(0.1, np.array([0.5])), applied, atol=1e-15)


def test_tau_must_be_positive() -> None:
    """tau <= 0 is a configuration error."""
    with pytest.raises(ConfigError):
        SmoothTransition(0.0)
