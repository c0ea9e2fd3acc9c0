"""The robust task-priority law on stacked arrays (the hot path of :func:`~uamtool.control.law.solve_priority`).

The levels arrive as one stacked ``J`` (m, n), ``Jbar`` (m, 2) and rate ``r`` (m,) with the level
sizes, so that the row normalisation of MATH.md S.3.4 item 1 and the diagnostics are one numpy
operation each. The augmented projector ``N = I - Q Q^T`` is kept as an orthonormal basis ``Q``
of the row space of the stacked higher-level Jacobians (built from the right singular vectors of
each ``J_i N`` above the rank threshold), which is ``I - J_aug^+ J_aug`` of eq. (16) with that
threshold. One- and two-row levels use closed forms (a row's norm; a 2x2 Gram-Schmidt), larger
ones an SVD.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from uamtool.geometry import Array
from uamtool.native import lib as _native

__all__ = ["RobustLevelInfo", "solve_robust"]


class RobustLevelInfo(NamedTuple):
    """Per-level facts gathered by :func:`solve_robust` (``sigma_min`` may be a deferred callable)."""

    rows: int
    rank: int
    sigma_min: float | Callable[[], float]
    damped: bool
    clamped: bool
    contribution_norm: float


def solve_robust(J: Array, Jb: Array, r: Array, sizes: list[int], w: Array, *, keep: list[bool] | None,
                 scale: Array | None, ss: bool, ncomp: int, clamp: float | None, eps: float, dmax: float,
                 rtol: float, use_gram: bool | str = True) -> tuple[Array, list[RobustLevelInfo]]:
    """Robust hierarchical velocity for stacked levels; returns ``(v*, per-level info)``.

    Args:
        J: (m, n) stacked Jacobians, highest level first. Jb: (m, 2). r: (m,) requested rates.
        sizes: rows per level (sum m). w: (2,) varpi.
        keep: (m,) False drops a row (dead-zone); None keeps all.
        scale: (n,) ``W^-1/2`` of the joint-rate weighting, or None.
        ss: Siciliano-Slotine regulation. ncomp: levels whose varpi is compensated.
        clamp: lower-level contribution clamp or None. eps, dmax: variable damping.
        rtol: rank threshold on the normalised rows.
        use_gram: take the Gram/Cholesky path when every lower level is one row (the same
            result, fewer operations); False forces the per-level SVD path; ``"python"``
            the Gram path without the compiled kernel (the reference the tests compare with).
    """
    n = J.shape[1]
    if scale is not None:
        J = J * scale
    if use_gram and (keep is None or all(keep)) and all(sz == 1 for sz in sizes[1:]):
        gram = _gram_full_rank_native if _native is not None and use_gram != "python" else _gram_full_rank
        fast = gram(J, Jb, r, sizes[0], w, ss, ncomp, clamp, eps, dmax, rtol)
        if fast is not None:
            v, infos_fast = fast
            return (v * scale if scale is not None else v), infos_fast
    norms = np.sqrt(np.einsum("ij,ij->i", J, J))
    nl = norms.tolist()
    inv = [1.0 / x if x > 1e-300 else 0.0 for x in nl]
    if keep is not None:
        inv = [a if k else 0.0 for a, k in zip(inv, keep, strict=True)]
    inv_a = np.array(inv)
    Jn = J * inv_a[:, None]
    Jbn = Jb * inv_a[:, None]
    rn = (r * inv_a).tolist()
    if use_gram and all(sz == 1 for sz in sizes[1:]):
        fast = _solve_gram(Jn, Jbn, rn, inv, sizes, w, ss, ncomp, clamp, eps, dmax, rtol)
        if fast is not None:
            v, infos_fast = fast
            return (v * scale if scale is not None else v), infos_fast
    Q = np.empty((n, n))
    k = 0
    v = np.zeros(n)
    Jbc: Array | None = None
    infos: list[RobustLevelInfo] = []
    row = 0
    for i, size in enumerate(sizes):
        rows = [row + j for j in range(size) if inv[row + j] != 0.0]
        row += size
        if not rows:
            infos.append(RobustLevelInfo(0, 0, 0.0, False, False, 0.0))
            continue
        lower = i > 0
        Qk = Q[:k]
        if len(rows) == 1:
            j = Jn[rows[0]]
            a = j - (Qk @ j) @ Qk if k else j
            s = math.sqrt(float(a @ a))
            if s <= rtol:
                infos.append(RobustLevelInfo(1, 0, s, lower, False, 0.0))
                continue
            u = a / s
            if lower and s < eps:
                gain, damped = s / (s * s + (1.0 - (s / eps) ** 2) * dmax * dmax), True
            else:
                gain, damped = 1.0 / s, False
            ri = rn[rows[0]] - float(j @ v) if ss else rn[rows[0]]
            c = u * (gain * ri)
            basis, svals, rank = u[None, :], [s], 1
            pinv_apply = None
            Ainv = None
        elif len(rows) == 2 and not lower:
            j0, j1 = Jn[rows[0]], Jn[rows[1]]
            a0 = j0 - (Qk @ j0) @ Qk if k else j0
            a1 = j1 - (Qk @ j1) @ Qk if k else j1
            s0 = math.sqrt(float(a0 @ a0))
            if s0 <= rtol:
                Ainv, svals, basis, damped = _svd_inverse(np.vstack((a0, a1)), False, eps, dmax, rtol)
                rank = basis.shape[0]
            else:
                q0 = a0 / s0
                l10 = float(a1 @ q0)
                b1 = a1 - l10 * q0
                s1 = math.sqrt(float(b1 @ b1))
                if s1 <= rtol * max(1.0, s0):
                    Ainv, svals, basis, damped = _svd_inverse(np.vstack((a0, a1)), False, eps, dmax, rtol)
                    rank = basis.shape[0]
                else:  # A = L [q0; q1] with L = [[s0, 0], [l10, s1]], A^+ = [q0 q1] L^-1
                    q1 = b1 / s1
                    basis = np.vstack((q0, q1))
                    Ainv = basis.T @ np.array([[1.0 / s0, 0.0], [-l10 / (s0 * s1), 1.0 / s1]])
                    Lm = [[s0, 0.0], [l10, s1]]
                    svals, damped, rank = [_smallest_singular_value(Lm, [0, 1])], False, 2
            rr = np.array([rn[rows[0]], rn[rows[1]]])
            c = Ainv @ (rr - np.array([float(j0 @ v), float(j1 @ v)]) if ss else rr)
            pinv_apply = Ainv
        else:
            Ji = Jn[rows]
            A = Ji - (Ji @ Qk.T) @ Qk if k else Ji
            Ainv, svals, basis, damped = _svd_inverse(A, lower, eps, dmax, rtol)
            rank = basis.shape[0]
            rr = np.array([rn[x] for x in rows])
            c = Ainv @ (rr - Ji @ v if ss else rr)
            pinv_apply = Ainv
        clamped = False
        cn = math.sqrt(float(c @ c))
        if lower and clamp is not None and cn > clamp:
            c = c * (clamp / cn)
            cn, clamped = clamp, True
        v = v + c
        if i < ncomp:
            Jbi = Jbn[rows]
            if pinv_apply is None:  # one row: A^+ = u / s (times the damping gain)
                resid = Jbi[0] - (Jn[rows[0]] @ Jbc if Jbc is not None else 0.0)
                add = np.outer(u * gain, resid)
            else:
                resid = Jbi - (Jn[rows] @ Jbc if Jbc is not None else 0.0)
                add = pinv_apply @ resid
            Jbc = add if Jbc is None else Jbc + add
        if rank:
            Q[k:k + rank] = basis
            k += rank
        infos.append(RobustLevelInfo(len(rows), rank, float(min(svals)), damped, clamped, cn))
    if Jbc is not None:
        v = v - Jbc @ w
    if scale is not None:
        v = v * scale
    return v, infos


def _solve_gram(Jn: Array, Jbn: Array, rn: list[float], inv: list[float], sizes: list[int], w: Array, ss: bool,
                ncomp: int, clamp: float | None, eps: float, dmax: float, rtol: float
                ) -> tuple[Array, list[RobustLevelInfo]] | None:
    """The same law through the Cholesky factor of the Gram matrix of the normalised rows.

    With the kept rows A (m, n) and ``A A^T = L L^T`` (numpy's Cholesky when the Gram matrix is
    well conditioned, else a pivot-by-pivot factorisation that skips dependent rows), the rows
    of ``Q = L^-1 A`` are the Gram-Schmidt basis of the stacked row spaces: ``L_aa`` is ``||J_a N_{0..a-1}||`` and ``q_a``
    its direction, and ``J_a q_c = L_ac``. Every level's contribution is a multiple of its
    basis vectors, so the whole recursion (13)-(14), the damping and the clamps run on floats and
    ``v = Q^T (beta - Gamma varpi) = A^T L^-T (beta - Gamma varpi)`` is one product. Used when
    every lower level is one row; returns None (use the SVD path) if the main level is rank
    deficient.
    """
    idx = [a for a, x in enumerate(inv) if x != 0.0]
    if not idx:  # every row satisfied (dead-zone) or zero: nothing to do
        return np.zeros(Jn.shape[1]), [RobustLevelInfo(0, 0, 0.0, False, False, 0.0) for _ in sizes]
    A = Jn if len(idx) == len(inv) else Jn[idx]
    Jb = (Jbn if len(idx) == len(inv) else Jbn[idx]).tolist()
    m = len(idx)
    pos = {a: i for i, a in enumerate(idx)}
    tol = max(rtol, 1e-7) ** 2  # pivots below this are dependent (the Gram matrix squares s)
    L: list[list[float]] | None = None
    try:
        Lc = np.linalg.cholesky(A @ A.T)
        L = Lc.tolist()
        if min(L[a][a] for a in range(m)) ** 2 <= tol:
            L = None
    except np.linalg.LinAlgError:
        L = None
    factored = L is not None
    if L is None:
        G = (A @ A.T).tolist()
        L = [[0.0] * m for _ in range(m)]
    piv = [factored] * m
    beta = [0.0] * m
    gam = [(0.0, 0.0)] * m
    infos: list[RobustLevelInfo] = []
    row = 0
    for lev, size in enumerate(sizes):
        lrows = [pos[a] for a in range(row, row + size) if a in pos]
        row += size
        if not lrows:
            infos.append(RobustLevelInfo(0, 0, 0.0, False, False, 0.0))
            continue
        for a in lrows if not factored else ():
            La, Ga = L[a], G[a]
            for b in range(a):
                if piv[b]:
                    Lb = L[b]
                    acc = Ga[b]
                    for c in range(b):
                        acc -= La[c] * Lb[c]
                    La[b] = acc / Lb[b]
            d = Ga[a]
            for c in range(a):
                d -= La[c] * La[c]
            if d > tol:
                La[a] = math.sqrt(d)
                piv[a] = True
            elif lev == 0:
                return None
        if lev == 0:
            # forward substitution: beta_0 = L0^-1 r0, Gamma_0 = L0^-1 Jbar_0
            for a in lrows:
                La = L[a]
                x, g1, g2 = rn[idx[a]], Jb[a][0], Jb[a][1]
                for c in range(a):
                    x -= La[c] * beta[c]
                    g1 -= La[c] * gam[c][0]
                    g2 -= La[c] * gam[c][1]
                beta[a] = x / La[a]
                gam[a] = (g1 / La[a], g2 / La[a]) if ncomp > 0 else (0.0, 0.0)
            smin = _smallest_singular_value(L, lrows)
            cn = math.sqrt(sum(beta[a] * beta[a] for a in lrows))
            infos.append(RobustLevelInfo(len(lrows), len(lrows), smin, False, False, cn))
            continue
        a = lrows[0]
        if not piv[a]:
            infos.append(RobustLevelInfo(1, 0, math.sqrt(max(0.0, d)), True, False, 0.0))  # d: its pivot
            continue
        La = L[a]
        s = La[a]
        b_a, gain, damped, clamped = _lower_level(rn[idx[a]], La, beta, a, ss, eps, dmax, clamp)
        beta[a] = b_a
        if lev < ncomp:
            g1, g2 = Jb[a]
            for c in range(a):
                g1 -= La[c] * gam[c][0]
                g2 -= La[c] * gam[c][1]
            gam[a] = (gain * g1, gain * g2)
        infos.append(RobustLevelInfo(1, 1, s, damped, clamped, abs(b_a)))
    w1, w2 = float(w[0]), float(w[1])
    coef = [beta[a] - gam[a][0] * w1 - gam[a][1] * w2 if piv[a] else 0.0 for a in range(m)]
    y = [0.0] * m  # back substitution L^T y = coef over the pivots
    for a in range(m - 1, -1, -1):
        if piv[a]:
            acc = coef[a]
            for c in range(a + 1, m):
                if piv[c]:
                    acc -= L[c][a] * y[c]
            y[a] = acc / L[a][a]
    return np.array(y) @ A, infos


def _gram_full_rank(J: Array, Jbar: Array, r: Array, mu0: int, w: Array, ss: bool, ncomp: int,
                    clamp: float | None, eps: float, dmax: float, rtol: float
                    ) -> tuple[Array, list[RobustLevelInfo]] | None:
    """:func:`_solve_gram` for the common case: every row kept, scalar lower levels and a
    positive-definite Gram matrix; None otherwise.

    Works on the unnormalised rows: with ``D = diag(1/||J_a||)``, the Cholesky factor of the
    normalised Gram matrix is ``D L`` where ``J J^T = L L^T``, so the row normalisation of
    MATH.md S.3.4 item 1 costs a few float divisions.
    """
    m = J.shape[0]
    G = J @ J.T
    L = _cholesky(G)
    if L is None:
        return None
    tol = max(rtol, 1e-7) ** 2
    dn = []
    for a, g in enumerate(G.diagonal().tolist()):
        da = 1.0 / math.sqrt(g)
        La = L[a]
        for c in range(a + 1):
            La[c] *= da
        if La[a] * La[a] <= tol:
            return None
        dn.append(da)
    rn = [x * da for x, da in zip(r.tolist(), dn, strict=True)]
    Jb = [[x * da, y * da] for (x, y), da in zip(Jbar.tolist(), dn, strict=True)]
    A = J
    comp = ncomp > 0
    # level 0 (mu0 rows): beta_0 = L0^-1 r0, Gamma_0 = L0^-1 Jbar_0 (forward substitution)
    beta: list[float] = []
    gam: list[tuple[float, float]] = []
    for a in range(mu0):
        La = L[a]
        x, g1, g2 = rn[a], Jb[a][0], Jb[a][1]
        for c in range(a):
            x -= La[c] * beta[c]
            g1 -= La[c] * gam[c][0]
            g2 -= La[c] * gam[c][1]
        beta.append(x / La[a])
        gam.append((g1 / La[a], g2 / La[a]) if comp else (0.0, 0.0))
    smin: float | Callable[[], float]
    if mu0 <= 2:
        smin = _smallest_singular_value(L, list(range(mu0)))
    else:  # an SVD: computed only if the diagnostics are read
        smin = functools.partial(_smallest_singular_value, [row[:mu0] for row in L[:mu0]], list(range(mu0)))
    infos = [RobustLevelInfo(mu0, mu0, smin, False, False, math.sqrt(sum(b * b for b in beta)))]
    for a in range(mu0, m):
        La = L[a]
        s = La[a]
        b_a, gain, damped, clamped = _lower_level(rn[a], La, beta, a, ss, eps, dmax, clamp)
        beta.append(b_a)
        if a - mu0 + 1 < ncomp:
            g1, g2 = Jb[a]
            for c in range(a):
                g1 -= La[c] * gam[c][0]
                g2 -= La[c] * gam[c][1]
            gam.append((gain * g1, gain * g2))
        else:
            gam.append((0.0, 0.0))
        infos.append(RobustLevelInfo(1, 1, s, damped, clamped, abs(b_a)))
    w1, w2 = float(w[0]), float(w[1])
    y = [0.0] * m  # back substitution L^T y = beta - Gamma varpi
    for a in range(m - 1, -1, -1):
        acc = beta[a] - gam[a][0] * w1 - gam[a][1] * w2
        for c in range(a + 1, m):
            acc -= L[c][a] * y[c]
        y[a] = acc / L[a][a]
    return np.array([ya * da for ya, da in zip(y, dn, strict=True)]) @ A, infos


def _gram_full_rank_native(J: Array, Jbar: Array, r: Array, mu0: int, w: Array, ss: bool, ncomp: int,
                           clamp: float | None, eps: float, dmax: float, rtol: float
                           ) -> tuple[Array, list[RobustLevelInfo]] | None:
    """:func:`_gram_full_rank` by ``_native.gram_full_rank`` (the same algorithm in C)."""
    m, n = J.shape
    v = np.empty(n)
    L = np.empty((m, m))
    info = np.empty(4 * (m - mu0 + 1))
    f64 = np.float64
    if not _native.gram_full_rank(m, n, np.ascontiguousarray(J, dtype=f64),  # type: ignore[union-attr]
                                  np.ascontiguousarray(Jbar, dtype=f64), np.ascontiguousarray(r, dtype=f64), mu0,
                                  np.ascontiguousarray(w, dtype=f64), bool(ss), ncomp,
                                  math.nan if clamp is None else float(clamp), eps, dmax, rtol, v, L, info):
        return None
    k = info.tolist()
    smin = k[0] if mu0 <= 2 else functools.partial(_level0_sigma_min, L, mu0)  # an SVD: only if read
    infos = [RobustLevelInfo(mu0, mu0, smin, False, False, k[3])]
    infos += [RobustLevelInfo(1, 1, k[i], k[i + 1] != 0.0, k[i + 2] != 0.0, k[i + 3]) for i in range(4, len(k), 4)]
    return v, infos


def _level0_sigma_min(L: Array, mu0: int) -> float:
    """Smallest singular value of the normalised level-0 block ``L[:mu0, :mu0]``."""
    return _smallest_singular_value(L[:mu0, :mu0].tolist(), list(range(mu0)))


def _lower_level(r: float, La: list[float], beta: list[float], a: int, ss: bool, eps: float, dmax: float,
                 clamp: float | None) -> tuple[float, float, bool, bool]:
    """``(beta_a, gain, damped, clamped)`` of a one-row lower level with pivot ``s = La[a]``.

    Variable damping below ``eps`` (MATH.md S.3.4 item 3), the Siciliano-Slotine regulation of
    the higher levels' rates when ``ss``, and the contribution clamp (item 4).
    """
    s = La[a]
    if s < eps:
        gain, damped = s / (s * s + (1.0 - (s / eps) ** 2) * dmax * dmax), True
    else:
        gain, damped = 1.0 / s, False
    if ss:
        for c in range(a):
            r -= La[c] * beta[c]
    b_a = gain * r
    if clamp is not None and abs(b_a) > clamp:
        return math.copysign(clamp, b_a), gain, damped, True
    return b_a, gain, damped, False


def _cholesky(G: Array) -> list[list[float]] | None:
    """Lower Cholesky factor of G as nested lists, or None if G is not positive definite."""
    try:
        return np.linalg.cholesky(G).tolist()
    except np.linalg.LinAlgError:
        return None


def _smallest_singular_value(L: list[list[float]], rows: list[int]) -> float:
    """Smallest singular value of the triangular block ``L[rows, rows]`` (= that of ``J_0``)."""
    if len(rows) == 1:
        return L[rows[0]][rows[0]]
    if len(rows) == 2:
        a, b = rows
        g00 = L[a][a] ** 2
        g01 = L[b][a] * L[a][a]
        g11 = L[b][a] ** 2 + L[b][b] ** 2
        tr, det = g00 + g11, g00 * g11 - g01 * g01
        return math.sqrt(max(0.0, 0.5 * (tr - math.sqrt(max(0.0, tr * tr - 4.0 * det)))))
    block = np.array([[L[a][c] for c in rows] for a in rows])
    return float(np.linalg.svd(block, compute_uv=False)[-1])


def _svd_inverse(A: Array, damp: bool, eps: float, dmax: float, rtol: float) -> tuple[Array, list[float], Array, bool]:
    """``(A^+, singular values, basis rows, damped)`` by SVD with truncation or variable damping."""
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    sl = s.tolist()
    inv = []
    damped = False
    for x in sl:
        if x <= rtol:
            inv.append(0.0)
            damped |= damp
        elif damp and x < eps:
            inv.append(x / (x * x + (1.0 - (x / eps) ** 2) * dmax * dmax))
            damped = True
        else:
            inv.append(1.0 / x)
    keep = [x > rtol for x in sl]
    return (Vt.T * np.array(inv)) @ U.T, sl, Vt[keep], damped
