"""Joint-limit avoidance task, eqs. (40)-(42), corrected (MATH.md S.2.5), and its per-joint extraction."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.tasks.base import TaskValue
from uamtool.errors import InputError
from uamtool.geometry import Array
from uamtool.model import UamModel, UamState

__all__ = ["JointLimit", "JointLimits", "joint_limit_distances"]


_limits: dict[int, tuple[object, tuple[Array, Array, Array, Array]]] = {}


def _limits_of(model: UamModel) -> tuple[Array, Array, Array, Array]:
    """``(q_L, q_H, q*, Lambda_L diagonal)`` of a model, cached per description object.

    Entries hold their description, so a recycled ``id`` never returns another vehicle's limits.
    """
    desc = model.description
    hit = _limits.get(id(desc))
    if hit is None or hit[0] is not desc:
        lo, hi = model.joint_limits
        if len(_limits) > 32:
            _limits.clear()
        hit = (desc, (lo, hi, 0.5 * (lo + hi), 1.0 / (hi - lo) ** 2))
        _limits[id(desc)] = hit
    return hit[1]


def _weights(model: UamModel) -> tuple[Array, Array]:
    """``(q*, diag Lambda_L)`` (eqs. 40-41)."""
    lims = _limits_of(model)
    return lims[2], lims[3]


def joint_limit_distances(model: UamModel, q: ArrayLike) -> Array:
    """``d_k = min(q_k - q_kL, q_kH - q_k) / (q_kH - q_kL)``: 0 at a limit, 0.5 at mid-range (nu,).

    The paper's Fig. 2(e)/6(e) plot ``min_k d_k`` (MATH.md S.2.5).
    """
    lo, hi, _, _ = _limits_of(model)
    q = np.asarray(q, dtype=float)
    return np.minimum(q - lo, hi - q) / (hi - lo)


class JointLimits:
    r"""Keep the joints near mid-range: ``sigma_l = e_q^T Lambda_L e_q`` (eq. 40).

    ``q* = q_L + (q_H - q_L)/2``, ``e_q = q* - q`` (rad) and the range-normalising weights
    ``Lambda_L = diag((q_iH - q_iL)^-2)`` (eq. 41). ``J_l = [O_(1x4), -2 e_q^T Lambda_L]``
    and ``Jbar_l = O_(1x2)``.

    Erratum (MATH.md S.2.5, S.7 item 7): eq. (42) prints ``-2 Lambda_L e_q^T``, a nu x nu matrix
    times a 1 x nu row (dimensionally invalid); the intended row is ``-2 e_q^T Lambda_L``. The
    paper writes both Lambda_l and Lambda_L for this weighting (not the gains Lambda_i).

    Args:
        mask: (nu,) booleans; joints with False are left out (``Lambda_L <- Lambda_L
            diag(mask)``), which is how the joints extracted to the top of the stack are
            removed from this task (MATH.md S.4.3). None means all joints.
    """

    name = "joint_limits"

    def __init__(self, mask: ArrayLike | None = None) -> None:
        self.mask = None if mask is None else np.array(mask, dtype=bool).reshape(-1)

    def evaluate(self, model: UamModel, state: UamState) -> TaskValue:
        """Evaluate; ``error`` is ``e_q`` (nu,) in rad (masked joints included)."""
        mid, w = _weights(model)
        e = mid - state.q
        if self.mask is not None:
            w = w * self.mask
        we = w * e
        J = np.zeros((1, 4 + model.dof))
        J[0, 4:] = -2.0 * we
        sigma = float(e @ we)
        return TaskValue(self.name, sigma, np.array([sigma]), J, np.zeros((1, 2)), e, np.zeros(1))

    @staticmethod
    def extract(joint: int) -> JointLimit:
        """The component of joint ``joint`` (0-based) for promotion to the top of the stack."""
        return JointLimit(joint)


class JointLimit:
    r"""One joint's component of the joint-limit task: ``sigma_lk = Lambda_L,kk e_qk^2`` (MATH.md S.4.3).

    Its Jacobian has the single entry ``-2 Lambda_L,kk e_qk`` in column ``4 + k``. The stack
    manager promotes it above the main task while joint k is within a margin of a limit.

    Args:
        joint: joint index k, 0-based.
    """

    def __init__(self, joint: int) -> None:
        if joint < 0:
            raise InputError(f"JointLimit: joint index must be >= 0, got {joint}")
        self.joint = int(joint)
        self.name = f"joint_limit_{self.joint + 1}"

    def evaluate(self, model: UamModel, state: UamState) -> TaskValue:
        """Evaluate; ``error`` is ``[e_qk]`` (rad)."""
        k = self.joint
        if k >= model.dof:
            raise InputError(f"JointLimit: joint index {k} out of range for a {model.dof}-joint arm")
        lo, hi = model.joint_limits
        e = 0.5 * (lo[k] + hi[k]) - state.q[k]
        w = 1.0 / (hi[k] - lo[k]) ** 2
        J = np.zeros((1, 4 + model.dof))
        J[0, 4 + k] = -2.0 * w * e
        sigma = float(w * e * e)
        return TaskValue(self.name, sigma, np.array([sigma]), J, np.zeros((1, 2)), np.array([e]), np.zeros(1))
