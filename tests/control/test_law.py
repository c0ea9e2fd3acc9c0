"""The hierarchical law, eqs. (13)-(16): the properties of docs/math.md S.3.2 with mode="exact" (< 1e-9)."""

from __future__ import annotations

import numpy as np
import pytest
from control_helpers import random_rotation, states, visible_point

from uamtool.control import Level, priority_velocity, solve_priority, tasks
from uamtool.control.law import _svd
from uamtool.errors import InputError
from uamtool.model import UamModel, UamState


def five_task_stack(model: UamModel, state: UamState, rng: np.random.Generator) -> list[Level]:
    """The stack [p; o], c, g, l of docs/math.md S.3.2 with random targets and gains."""
    tp = tasks.GripperPosition(rng.normal(size=3)).evaluate(model, state)
    to = tasks.GripperOrientation(random_rotation(rng)).evaluate(model, state)
    tc = tasks.FieldOfView().evaluate(model, state, p_world_centroid=visible_point(model, state, rng))
    tg = tasks.CenterOfGravity().evaluate(model, state)
    tl = tasks.JointLimits().evaluate(model, state)
    main = Level(np.vstack([tp.J, to.J]), np.vstack([tp.Jbar, to.Jbar]), np.r_[tp.sigma_tilde, to.sigma_tilde],
                 gain=rng.uniform(0.5, 2.0, 2), name="main")
    return [main] + [Level(t.J, t.Jbar, t.sigma_tilde, gain=rng.uniform(0.5, 2.0), name=t.name) for t in (tc, tg, tl)]


def projected_inverses(levels: list[Level]) -> list[np.ndarray]:
    """``(J_i N_{0..i-1})^+`` with the augmented projectors (15)-(16), by numpy's pinv."""
    n = np.asarray(levels[0].J).shape[1]
    out, stacked = [], np.zeros((0, n))
    for lvl in levels:
        N = np.eye(n) - np.linalg.pinv(stacked) @ stacked if stacked.size else np.eye(n)
        out.append(np.linalg.pinv(np.asarray(lvl.J) @ N))
        stacked = np.vstack([stacked, lvl.J])
    return out


@pytest.fixture(scope="module")
def cases(model: UamModel) -> list[tuple[list[Level], np.ndarray]]:
    rng = np.random.default_rng(30)
    return [(five_task_stack(model, s, rng), rng.normal(scale=0.3, size=2)) for s in states(model, 100, seed=31)]


def test_main_task_rate_is_exactly_the_requested_one(cases: list[tuple[list[Level], np.ndarray]]) -> None:
    """S.3.2(1): J_0 v* + Jbar_0 varpi = Lambda_0 sigma~_0, i.e. eq. (7), for any varpi."""
    for levels, varpi in cases:
        v = priority_velocity(levels, varpi, mode="exact")
        L0 = levels[0]
        assert np.abs(np.asarray(L0.J) @ v + np.asarray(L0.Jbar) @ varpi - L0.requested_rate()).max() < 1e-9


def test_varpi_is_cancelled_on_every_level(cases: list[tuple[list[Level], np.ndarray]]) -> None:
    """S.3.2(2): J_k Jbar_{0|..|eta} = Jbar_k for every k, so no task rate depends on varpi."""
    for levels, varpi in cases:
        dv = priority_velocity(levels, varpi, mode="exact") - priority_velocity(levels, np.zeros(2), mode="exact")
        for k, lvl in enumerate(levels):
            for j in range(2):  # the map varpi -> v is linear: test both columns of Jbar_c
                e = np.zeros(2)
                e[j] = 1.0
                col = priority_velocity(levels, e, mode="exact") - priority_velocity(levels, np.zeros(2), mode="exact")
                assert np.abs(-np.asarray(lvl.J) @ col - np.asarray(lvl.Jbar)[:, j]).max() < 1e-9, (k, j)
            assert np.abs(np.asarray(lvl.J) @ dv + np.asarray(lvl.Jbar) @ varpi).max() < 1e-9


def test_lower_task_rates_follow_the_prediction_of_eqs_11_12(cases: list[tuple[list[Level], np.ndarray]]) -> None:
    """S.3.2(3): sigma_dot_k = Lambda_k sigma~_k + J_k sum_{i<k} (J_i N_{0..i-1})^+ Lambda_i sigma~_i."""
    for levels, varpi in cases:
        res = solve_priority(levels, varpi, mode="exact")
        pinvs = projected_inverses(levels)
        for k in range(1, len(levels)):
            J = np.asarray(levels[k].J)
            predicted = levels[k].requested_rate() + J @ sum(pinvs[i] @ levels[i].requested_rate() for i in range(k))
            np.testing.assert_allclose(res.levels[k].achieved, predicted, atol=1e-9)


def test_a_lower_task_never_changes_the_higher_task_rates(cases: list[tuple[list[Level], np.ndarray]]) -> None:
    """Adding or changing level k leaves sigma_dot_i, i < k, unchanged (to < 1e-9)."""
    rng = np.random.default_rng(32)
    for levels, varpi in cases:
        full = priority_velocity(levels, varpi, mode="exact")
        for k in range(1, len(levels)):
            part = priority_velocity(levels[:k], varpi, mode="exact")
            other = [*levels[:k], Level(rng.normal(size=(1, 10)), rng.normal(size=(1, 2)), rng.normal(size=1))]
            alt = priority_velocity(other, varpi, mode="exact")
            for i in range(k):
                J = np.asarray(levels[i].J)
                assert np.abs(J @ (full - part)).max() < 1e-9
                assert np.abs(J @ (alt - part)).max() < 1e-9


def test_siciliano_slotine_variant_tracks_every_task_exactly(cases: list[tuple[list[Level], np.ndarray]]) -> None:
    """S.3.2(4): with full-rank J_k N, sigma_dot_k = Lambda_k sigma~_k for every k."""
    for levels, varpi in cases:
        res = solve_priority(levels, varpi, mode="exact", variant="siciliano-slotine")
        for k, d in enumerate(res.levels):
            assert d.rank == np.asarray(levels[k].J).shape[0]
            np.testing.assert_allclose(d.achieved, d.requested, atol=1e-9)


def test_paper_variant_does_not_decouple_non_orthogonal_tasks(cases: list[tuple[list[Level], np.ndarray]]) -> None:
    """Erratum S.7 item 9: with (13), lower tasks keep the coupling -J_k (J_i N)^+ Lambda_i sigma~_i."""
    worst = 0.0
    for levels, varpi in cases:
        res = solve_priority(levels, varpi, mode="exact")
        worst = max(worst, max(float(np.abs(d.achieved - d.requested).max()) for d in res.levels[1:]))
    assert worst > 1e-3


def test_single_task_reduces_to_the_pseudo_inverse_of_eq_6(model: UamModel) -> None:
    """With only the main task, v* = J_0^+ (Lambda sigma~ - Jbar_0 varpi) (eq. 6 with compensation)."""
    rng = np.random.default_rng(33)
    state = states(model, 1, seed=34)[0]
    lvl = five_task_stack(model, state, rng)[0]
    varpi = np.array([0.1, -0.2])
    v = priority_velocity([lvl], varpi, mode="exact")
    ref = np.linalg.pinv(np.asarray(lvl.J)) @ (lvl.requested_rate() - np.asarray(lvl.Jbar) @ varpi)
    np.testing.assert_allclose(v, ref, atol=1e-12)


def test_robust_mode_keeps_the_main_task_exact_with_weights_and_one_compensated_level(
        cases: list[tuple[list[Level], np.ndarray]]) -> None:
    """S.3.4/S.3.6: row normalisation, DLS and clamps below level 0 and W = diag(1,1,1,1,10..) keep (7)."""
    W = [1, 1, 1, 1] + [10] * 6
    for levels, varpi in cases:
        res = solve_priority(levels, varpi, weights=W, clamp=0.05)
        np.testing.assert_allclose(res.levels[0].achieved, res.levels[0].requested, atol=1e-9)
        assert all(d.contribution_norm <= 0.05 * np.sqrt(10) + 1e-12 for d in res.levels[1:])


def test_robust_lower_level_compensation_is_off_by_default(cases: list[tuple[list[Level], np.ndarray]]) -> None:
    """comp_levels = 1 (S.3.7): varpi still cancels on level 0 but no longer on the lower levels."""
    levels, varpi = cases[0]
    dv = priority_velocity(levels, varpi) - priority_velocity(levels, np.zeros(2))
    assert np.abs(np.asarray(levels[0].J) @ dv + np.asarray(levels[0].Jbar) @ varpi).max() < 1e-9
    assert np.abs(np.asarray(levels[1].J) @ dv + np.asarray(levels[1].Jbar) @ varpi).max() > 1e-6
    dv_all = (priority_velocity(levels, varpi, comp_levels=len(levels), clamp=None, dls_eps=0.0)
              - priority_velocity(levels, np.zeros(2), comp_levels=len(levels), clamp=None, dls_eps=0.0))
    for lvl in levels:
        assert np.abs(np.asarray(lvl.J) @ dv_all + np.asarray(lvl.Jbar) @ varpi).max() < 1e-9


def test_dependent_lower_task_gets_no_contribution_and_rank_is_reported() -> None:
    """A task inside the row space of the higher ones has J N = 0: no blow-up, rank 0 in the diagnostics."""
    rng = np.random.default_rng(35)
    J0 = rng.normal(size=(2, 10))
    dependent = (rng.normal(size=2) @ J0).reshape(1, 10)
    levels = [Level(J0, np.zeros((2, 2)), [1.0, -1.0]), Level(dependent, np.zeros((1, 2)), [5.0])]
    for mode in ("exact", "robust"):
        res = solve_priority(levels, [0.1, 0.1], mode=mode)  # type: ignore[arg-type]
        assert np.all(np.isfinite(res.v))
        assert res.levels[1].rank == 0 and res.levels[1].sigma_min < 1e-9
        np.testing.assert_allclose(res.levels[0].achieved, [1.0, -1.0], atol=1e-9)


def test_robust_damping_bounds_a_near_singular_lower_level() -> None:
    """S.3.4 item 3: as ||J_1 N|| -> 0 the exact inverse scales as 1/s, the damped one stays bounded."""
    J0 = np.eye(10)[:2]
    for s in (1e-2, 1e-4, 1e-6):
        J1 = (np.eye(10)[0] + s * np.eye(10)[5]).reshape(1, 10)
        levels = [Level(J0, np.zeros((2, 2)), [0.0, 0.0]), Level(J1, np.zeros((1, 2)), [0.1])]
        exact = solve_priority(levels, [0, 0], mode="exact")
        robust = solve_priority(levels, [0, 0], clamp=None)
        assert np.linalg.norm(exact.v) == pytest.approx(0.1 / s, rel=1e-6)
        assert np.linalg.norm(robust.v) < 2.0 and robust.levels[1].damped


def test_dead_zone_rows_are_dropped_in_robust_mode() -> None:
    """Rows flagged satisfied neither move the robot nor constrain lower levels (S.3.4 item 2)."""
    J0 = np.eye(10)[:2]
    lvl = Level(J0, np.zeros((2, 2)), [0.3, 0.2], satisfied=[False, True])
    res = solve_priority([lvl, Level(np.eye(10)[1:2], np.zeros((1, 2)), [0.05])], [0, 0])
    np.testing.assert_allclose(res.v[0:2], [0.3, 0.05])
    assert res.levels[0].rows == 1


def test_shape_and_option_errors_are_input_errors() -> None:
    """Inconsistent rows, an empty stack, an unknown mode or variant are reported as InputError."""
    good = Level(np.eye(10)[:1], np.zeros((1, 2)), [0.0])
    with pytest.raises(InputError):
        priority_velocity([Level(np.eye(10)[:2], np.zeros((1, 2)), [0.0, 0.0])], [0, 0])
    with pytest.raises(InputError):
        priority_velocity([], [0, 0])
    with pytest.raises(InputError):
        priority_velocity([good], [0, 0], mode="fast")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        priority_velocity([good], [0, 0], variant="chiaverini")  # type: ignore[arg-type]


def test_robust_mode_without_regularisation_equals_the_exact_oracle(
        cases: list[tuple[list[Level], np.ndarray]]) -> None:
    """With no damping, no clamp, no weights and every level compensated, the robust routine (row
    normalisation, projector basis) gives the v* of the literal eqs. (13)-(16), in both variants."""
    rng = np.random.default_rng(36)
    six = [[Level(rng.normal(size=(6, 10)), rng.normal(size=(6, 2)), rng.normal(size=6))]
           + [Level(rng.normal(size=(1, 10)), rng.normal(size=(1, 2)), rng.normal(size=1)) for _ in range(3)]
           for _ in range(30)]  # a 6-row main level (the 3-D position and orientation tasks)
    for levels, varpi in [*cases, *((lv, np.array([0.1, -0.2])) for lv in six)]:
        for variant in ("paper", "siciliano-slotine"):
            exact = priority_velocity(levels, varpi, mode="exact", variant=variant)  # type: ignore[arg-type]
            robust = solve_priority(levels, varpi, variant=variant, comp_levels=len(levels), clamp=None,  # type: ignore[arg-type]
                                    dls_eps=0.0)
            np.testing.assert_allclose(robust.v, exact, atol=1e-9)
            assert all(d.rank == d.rows and not d.damped and not d.clamped for d in robust.levels)


def test_weighted_robust_mode_is_the_unweighted_law_in_scaled_coordinates(
        cases: list[tuple[list[Level], np.ndarray]]) -> None:
    """S.3.6: with W, v* = W^-1/2 u* where u* solves the stack with the columns J W^-1/2."""
    W = np.r_[np.ones(4), np.full(6, 10.0)]
    scale = 1.0 / np.sqrt(W)
    for levels, varpi in cases[:30]:
        scaled = [Level(np.asarray(lv.J) * scale, lv.Jbar, lv.error, lv.gain, name=lv.name) for lv in levels]
        np.testing.assert_allclose(priority_velocity(levels, varpi, weights=W),
                                   scale * priority_velocity(scaled, varpi), atol=1e-12)


def test_a_stack_whose_rows_are_all_satisfied_commands_nothing() -> None:
    """Every row inside its dead-zone (or with a zero Jacobian): v* = 0, no error, in both paths."""
    J = np.zeros((3, 10))
    J[0, 0] = 1.0
    levels = [Level(J[0:2], np.zeros((2, 2)), [0.1, 0.0], satisfied=[True, True]), Level(J[2:3], np.zeros((1, 2)), [1.0])]
    res = solve_priority(levels, [0.1, 0.2])
    np.testing.assert_array_equal(res.v, np.zeros(10))
    assert [d.rows for d in res.levels] == [0, 0]


def test_level_of_task_values_stacks_their_rows_rates_and_feedforward(model: UamModel) -> None:
    """Level.of(tp, to) is the level [J_p; J_o], sigma~ = -sigma, rate Lambda sigma~ - dsigma_dt (S.3.8)."""
    rng = np.random.default_rng(37)
    state = states(model, 1, seed=38)[0]
    tp = tasks.GripperPosition(rng.normal(size=3), rng.normal(scale=0.1, size=3)).evaluate(model, state)
    to = tasks.GripperOrientation(random_rotation(rng)).evaluate(model, state)
    lvl = Level.of(tp, to, gain=1.5, name="main")
    np.testing.assert_array_equal(lvl.J, np.vstack([tp.J, to.J]))
    np.testing.assert_array_equal(lvl.Jbar, np.vstack([tp.Jbar, to.Jbar]))
    np.testing.assert_allclose(lvl.requested_rate(), [-1.5 * tp.sigma - tp.dsigma_dt[0], -1.5 * to.sigma], rtol=1e-15)
    manual = Level(lvl.J, lvl.Jbar, [-tp.sigma, -to.sigma], gain=1.5, feedforward=[tp.dsigma_dt[0], 0.0])
    np.testing.assert_allclose(manual.requested_rate(), lvl.requested_rate(), rtol=1e-15)
    diag = Level.of(tp, to, gain=np.array([1.5, 0.5]))
    np.testing.assert_allclose(diag.requested_rate(), [-1.5 * tp.sigma - tp.dsigma_dt[0], -0.5 * to.sigma], rtol=1e-15)


def test_the_laws_small_svd_matches_lapack_on_full_rank_and_rank_deficient_levels() -> None:
    """The law's one-sided Jacobi SVD reconstructs the matrix and has LAPACK's singular values."""
    rng = np.random.default_rng(7)
    for mu in (1, 2, 3, 6):
        for rank in range(0, mu + 1):
            A = rng.normal(size=(mu, rank)) @ rng.normal(size=(rank, 10)) if rank else np.zeros((mu, 10))
            U, s, Vt = _svd(A)
            np.testing.assert_allclose((U * s) @ Vt, A, atol=1e-12)
            np.testing.assert_allclose(np.sort(s)[::-1], np.linalg.svd(A, compute_uv=False), atol=1e-12)
            np.testing.assert_allclose(U.T @ U, np.eye(mu), atol=1e-12)
            big = s > 1e-10
            np.testing.assert_allclose(Vt[big] @ Vt[big].T, np.eye(int(big.sum())), atol=1e-12)


def test_levels_of_task_values_and_hand_built_levels_give_the_same_command(model: UamModel) -> None:
    """solve_priority reads Level.of's task values directly (their [J | Jbar] buffers, float rates); the
    command and the diagnostics are those of the same stack built by hand from J, Jbar, sigma~, the
    gain and the feed-forward, bit for bit, in both modes, with dead-zone flags, a vector level
    and a diagonal gain (which goes through the arrays)."""
    rng = np.random.default_rng(39)
    for state in states(model, 20, seed=40):
        tp = tasks.GripperPosition(rng.normal(size=3), rng.normal(scale=0.1, size=3)).evaluate(model, state)
        to = tasks.GripperOrientation(random_rotation(rng)).evaluate(model, state)
        pv = tasks.GripperPositionVector(rng.normal(size=3), rng.normal(scale=0.1, size=3)).evaluate(model, state)
        tc = tasks.FieldOfView().evaluate(model, state, p_world_centroid=visible_point(model, state, rng))
        tg, tl = tasks.CenterOfGravity().evaluate(model, state), tasks.JointLimits().evaluate(model, state)
        assert tp.jacobian.shape == (1, 12) and np.array_equal(tp.jacobian, np.hstack([tp.J, tp.Jbar]))
        sat = [bool(rng.random() < 0.3), False]
        of = [Level.of(tp, to, gain=1.5, satisfied=sat, name="main"), Level.of(pv, gain=0.5, name="vector"),
              Level.of(tc, gain=np.array([2.0]), name="fov"), Level.of(tg, tl, gain=0.7, name="lower")]
        hand = [Level(np.vstack([tp.J, to.J]), np.vstack([tp.Jbar, to.Jbar]), np.r_[tp.sigma_tilde, to.sigma_tilde],
                      1.5, np.r_[tp.dsigma_dt, to.dsigma_dt], satisfied=sat, name="main"),
                Level(pv.J, pv.Jbar, pv.sigma_tilde, 0.5, pv.dsigma_dt, name="vector"),
                Level(tc.J, tc.Jbar, tc.sigma_tilde, np.array([2.0]), name="fov"),
                Level(np.vstack([tg.J, tl.J]), np.vstack([tg.Jbar, tl.Jbar]), np.r_[tg.sigma_tilde, tl.sigma_tilde],
                      0.7, name="lower")]
        for lo, lh in zip(of, hand, strict=True):
            np.testing.assert_array_equal(lo.J, lh.J)
            np.testing.assert_array_equal(lo.requested_rate(), lh.requested_rate())
        w = rng.normal(scale=0.2, size=2)
        for mode in ("exact", "robust"):
            a, b = solve_priority(of, w, mode=mode), solve_priority(hand, w, mode=mode)
            np.testing.assert_array_equal(a.v, b.v)
            for da, db in zip(a.levels, b.levels, strict=True):
                assert (da.name, da.rows, da.rank, da.sigma_min) == (db.name, db.rows, db.rank, db.sigma_min)
                np.testing.assert_array_equal(da.achieved, db.achieved)
