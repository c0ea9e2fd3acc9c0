"""Shared checks of the model tests: random joint configurations, and two arm models compared."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
from hypothesis import strategies as st

from uamtool.model import UamModel

DATA = Path(__file__).parent / "data"
DH = UamModel.default()


def configs(model: UamModel):
    lo, hi = model.joint_limits
    return st.lists(st.floats(0.0, 1.0), min_size=model.dof, max_size=model.dof).map(
        lambda u: lo + np.array(u) * (hi - lo))


def joint_jacobians(model: UamModel, q: np.ndarray) -> list[np.ndarray]:
    """Each joint frame's Jacobian in B (LOCAL_WORLD_ALIGNED), from Pinocchio."""
    m, d = model.pin_model, model.pin_model.createData()
    pin.computeJointJacobians(m, d, q)
    return [pin.getJointJacobian(m, d, i, pin.LOCAL_WORLD_ALIGNED) for i in range(1, m.njoints)]


def assert_same_model(a: UamModel, b: UamModel, q: np.ndarray, atol: float = 1e-12) -> None:
    """FK (E and every joint frame), frame Jacobians, arm CoG and its Jacobian agree at q."""
    ka, kb = a.arm(q), b.arm(q)
    np.testing.assert_allclose(kb.T_body_ee, ka.T_body_ee, atol=atol)
    np.testing.assert_allclose(kb.J_body_ee, ka.J_body_ee, atol=atol)
    np.testing.assert_allclose(kb.p_body_cog, ka.p_body_cog, atol=atol)
    np.testing.assert_allclose(kb.J_body_cog, ka.J_body_cog, atol=atol)
    for Ta, Tb in zip(a.link_poses(q), b.link_poses(q), strict=True):
        np.testing.assert_allclose(Tb, Ta, atol=atol)
    for Ja, Jb in zip(joint_jacobians(a, q), joint_jacobians(b, q), strict=True):
        np.testing.assert_allclose(Jb, Ja, atol=atol)
