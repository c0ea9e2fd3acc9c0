"""Shared helpers of the control tests: random states and finite differences along the forward model."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg import expm

from uamtool.control.tasks import TaskValue
from uamtool.geometry import Array, skew
from uamtool.model import UamModel, UamState


def random_state(model: UamModel, rng: np.random.Generator, tilt: float = 0.5) -> UamState:
    """A base pose with |roll|, |pitch| <= tilt, any yaw, and q inside the joint limits (docs/math.md S.2.7)."""
    lo, hi = model.joint_limits
    rpy = [*rng.uniform(-tilt, tilt, 2), rng.uniform(-np.pi, np.pi)]
    return UamState(rng.normal(size=3), rpy, rng.uniform(lo, hi))


def random_rotation(rng: np.random.Generator, scale: float = 2.0) -> Array:
    """A random rotation ``exp(S(w))`` with ``w ~ N(0, scale^2)``."""
    return expm(skew(rng.normal(scale=scale, size=3)))


def visible_point(model: UamModel, state: UamState, rng: np.random.Generator) -> Array:
    """A world point in front of the camera (depth 0.5-2 m, within +-0.5 normalised units)."""
    T = model.camera_pose(state)
    z = rng.uniform(0.5, 2.0)
    p_cam = np.array([rng.uniform(-0.5, 0.5) * z, rng.uniform(-0.5, 0.5) * z, z])
    return T[0:3, 0:3] @ p_cam + T[0:3, 3]


def perturbed_states(model: UamModel, state: UamState, h: float = 1e-6) -> list[tuple[UamState, UamState]]:
    """``(x + h d, x - h d)`` for each direction ``d = x_dot(x, e_k, 0)`` (k < n), then ``x_dot(x, 0, e_j)``
    (j = 0, 1): the central-difference pairs of docs/math.md S.2.7."""
    n = model.n_controlled
    x = state.vector
    pairs = []
    for k in range(n + 2):
        v, w = np.zeros(n), np.zeros(2)
        if k < n:
            v[k] = 1.0
        else:
            w[k - n] = 1.0
        d = state.derivative(v, w)
        pairs.append((UamState.from_vector(x + h * d), UamState.from_vector(x - h * d)))
    return pairs


def central_differences(model: UamModel, state: UamState, f: Callable[[UamState], Array], h: float = 1e-6) -> Array:
    """``(dim f, n + 2)``: central differences of ``f`` along every direction of :func:`perturbed_states`."""
    return np.array([(f(a) - f(b)) / (2.0 * h) for a, b in perturbed_states(model, state, h)]).T


def finite_difference_jacobians(model: UamModel, state: UamState, evaluate: Callable[[UamState], TaskValue],
                                h: float = 1e-6) -> tuple[Array, Array]:
    """Central differences of ``evaluate(x).value``: the numerical ``(J, Jbar)`` of docs/math.md S.2.7."""
    D = central_differences(model, state, lambda s: evaluate(s).value, h)
    n = model.n_controlled
    return D[:, :n], D[:, n:]


def assert_jacobians_match(model: UamModel, state: UamState, evaluate: Callable[[UamState], TaskValue],
                           rtol: float = 1e-6) -> None:
    """``J`` and ``Jbar`` of ``evaluate(state)`` agree with central differences to ``rtol`` relative."""
    tv = evaluate(state)
    J_fd, Jb_fd = finite_difference_jacobians(model, state, evaluate)
    scale = max(float(np.abs(tv.J).max()), float(np.abs(tv.Jbar).max()), 1e-3)
    err_J = float(np.abs(J_fd - tv.J).max())
    err_Jb = float(np.abs(Jb_fd - tv.Jbar).max())
    assert err_J <= rtol * scale, f"{tv.name}: J differs from finite differences by {err_J:.2e} (scale {scale:.2e})"
    assert err_Jb <= rtol * scale, f"{tv.name}: Jbar differs from finite differences by {err_Jb:.2e}"


def states(model: UamModel, count: int, seed: int) -> list[UamState]:
    """``count`` random states from a fixed seed."""
    rng = np.random.default_rng(seed)
    return [random_state(model, rng) for _ in range(count)]


def reference_scenario(model: UamModel) -> tuple[UamState, Array]:
    """docs/math.md S.6.2: initial state (gripper 1.263 m from the pre-grasp) and the grasp pose T_world_grasp.

    The bar centre (the markers' centroid) is the world origin; the grasp pose is o_e* = 0 with
    ``R_e* = exp(S([0.03, -0.04, 0.08])) R_e(0)`` (5.4 deg).
    """
    from uamtool.geometry import make_transform

    q0 = model.q_initial
    state = UamState(np.array([0.70, 0.45, 1.05]) - model.arm(q0).T_body_ee[0:3, 3], [0, 0, 0], q0)
    R_e0 = model.end_effector_pose(state)[0:3, 0:3]
    return state, make_transform(expm(skew([0.03, -0.04, 0.08])) @ R_e0, np.zeros(3))


def run_kinematic(model: UamModel, controller: object, state: UamState, T_world_obj: Array, duration: float,
                  rate_hz: float = 25.0, varpi: Callable[[float], Array] | None = None,
                  vision: Callable[[float], bool] | None = None, substeps: int = 4) -> list[object]:
    """Closed-loop kinematic run (docs/math.md S.6.2): control at ``rate_hz`` with a zero-order hold,
    the plant ``x_dot(x, v, varpi)`` integrated with RK4; stops at ``done``. Returns the outputs."""
    dt = 1.0 / rate_hz
    outs = []
    for k in range(round(duration * rate_hz) + 1):
        t = k * dt
        w = np.zeros(2) if varpi is None else varpi(t)
        seen = True if vision is None else vision(t)
        out = controller.step(t, state, w, T_world_obj if seen else None, np.zeros(3) if seen else None)  # type: ignore[attr-defined]
        outs.append(out)
        if out.done:
            break
        state = state.advanced(out.v, w, dt, substeps=substeps)
    return outs
