"""Joint-limit avoidance task, eqs. (40)-(42), corrected (docs/math.md S.2.5), and its per-joint extraction."""

from __future__ import annotations

import weakref
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.tasks.base import TaskValue
from uamtool.errors import InputError
from uamtool.geometry import Array
from uamtool.model import UamModel, UamState

__all__ = ["JointLimit", "JointLimitTerms", "JointLimits", "joint_distances", "joint_limit_distances", "joint_limit_terms",
           "joint_limits_rows"]


class JointLimitTerms(NamedTuple):
    """``q_L``, ``q_H``, ``q*`` and ``diag Lambda_L`` of a model (eqs. 40-41), with the model (weakly) and
    its description."""

    model: weakref.ref[UamModel]
    description: object
    low: Array
    high: Array
    mid: Array
    weights: Array


_terms: dict[int, JointLimitTerms] = {}  # by id(model)


def joint_limit_terms(model: UamModel) -> JointLimitTerms:
    """The :class:`JointLimitTerms` of ``model``, cached (rebuilt if its description was replaced)."""
    hit = _terms.get(id(model))
    if hit is None or hit.model() is not model or hit.description is not model.description:
        lo, hi = model.joint_limits
        for k in [k for k, c in _terms.items() if c.model() is None]:  # vehicles that are gone
            del _terms[k]
        hit = _terms[id(model)] = JointLimitTerms(weakref.ref(model), model.description, lo, hi, 0.5 * (lo + hi),
                                           1.0 / (hi - lo) ** 2)
    return hit


def joint_limit_distances(model: UamModel, q: ArrayLike) -> Array:
    """``d_k = min(q_k - q_kL, q_kH - q_k) / (q_kH - q_kL)``: 0 at a limit, 0.5 at mid-range (nu,).

    The paper's Fig. 2(e)/6(e) plot ``min_k d_k`` (docs/math.md S.2.5).
    """
    lim = joint_limit_terms(model)
    q = np.ascontiguousarray(q, dtype=float)
    d = np.empty(q.shape[0])
    joint_distances(q, lim.low, lim.high, d)
    return d


@numba.njit(cache=True)
def joint_distances(q: Array, low: Array, high: Array, d: Array) -> None:
    """``d_k`` of :func:`joint_limit_distances` into ``d`` (nu,)."""
    for k in range(q.shape[0]):
        d[k] = min(q[k] - low[k], high[k] - q[k]) / (high[k] - low[k])


class JointLimits:
    r"""Keep the joints near mid-range: ``sigma_l = e_q^T Lambda_L e_q`` (eq. 40).

    ``q* = q_L + (q_H - q_L)/2``, ``e_q = q* - q`` (rad) and the range-normalising weights
    ``Lambda_L = diag((q_iH - q_iL)^-2)`` (eq. 41). ``J_l = [O_(1x4), -2 e_q^T Lambda_L]``
    and ``Jbar_l = O_(1x2)``.

    Erratum (docs/math.md S.2.5, S.7 item 7): eq. (42) prints ``-2 Lambda_L e_q^T``, a nu x nu matrix
    times a 1 x nu row (dimensionally invalid); the intended row is ``-2 e_q^T Lambda_L``. The
    paper writes both Lambda_l and Lambda_L for this weighting (not the gains Lambda_i).

    Args:
        mask: (nu,) booleans; joints with False are left out (``Lambda_L <- Lambda_L
            diag(mask)``), which is how the joints extracted to the top of the stack are
            removed from this task (docs/math.md S.4.3). None means all joints.
    """

    name = "joint_limits"

    def __init__(self, mask: ArrayLike | None = None) -> None:
        self.mask = None if mask is None else np.array(mask, dtype=bool).reshape(-1)

    def evaluate(self, model: UamModel, state: UamState) -> TaskValue:
        """Evaluate; ``error`` is ``e_q`` (nu,) in rad (masked joints included)."""
        lim = joint_limit_terms(model)
        q = state.q
        rows, e = np.empty((1, q.shape[0] + 6)), np.empty(q.shape[0])
        sigma = joint_limits_rows(q, lim.mid, lim.weights if self.mask is None else lim.weights * self.mask, rows, 0, e)
        return TaskValue(self.name, sigma, rows, e)

    @staticmethod
    def extract(joint: int) -> JointLimit:
        """The component of joint ``joint`` (0-based) for promotion to the top of the stack."""
        return JointLimit(joint)


class JointLimit:
    r"""One joint's component of the joint-limit task: ``sigma_lk = Lambda_L,kk e_qk^2`` (docs/math.md S.4.3).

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
        lim = joint_limit_terms(model)
        rows, e = np.empty((1, model.n_controlled + 2)), np.empty(model.dof)
        sigma = joint_limits_rows(state.q, lim.mid, lim.weights * _one_hot(model.dof, k), rows, 0, e)
        return TaskValue(self.name, sigma, rows, e[k:k + 1])


def _one_hot(size: int, k: int) -> Array:
    """(size,) zeros with a one at ``k``."""
    x = np.zeros(size)
    x[k] = 1.0
    return x


@numba.njit(cache=True)
def joint_limits_rows(q: Array, mid: Array, weights: Array, out: Array, i: int, e: Array) -> float:
    """The joint-limit task with ``diag Lambda_L = weights`` (nu,): ``e_q = q* - q`` into ``e`` (nu,), its
    row ``[J_l, Jbar_l] = [O_(1x4), -2 e_q^T Lambda_L, O_(1x2)]`` into ``out[i]`` and ``e_q^T Lambda_L e_q``.

    A joint's component (:class:`JointLimit`) is the task with the weights of the other joints zeroed.
    """
    nu = q.shape[0]
    out[i, :] = 0.0
    sigma = 0.0
    for k in range(nu):
        ek = mid[k] - q[k]
        e[k] = ek
        we = weights[k] * ek
        out[i, 4 + k] = -2.0 * we  # sigma_dot = -2 e_q^T Lambda_L q_dot
        sigma += ek * we
    return sigma
