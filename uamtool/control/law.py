"""The hierarchical task-priority law with roll/pitch compensation, eqs. (13)-(16) (docs/math.md S.3).

Input: a stack of levels, highest priority first, each with ``J_i`` (mu_i, n), ``Jbar_i``
(mu_i, 2) and a requested rate ``r_i = Lambda_i sigma~_i (+ feed-forward)``, and the measured
uncontrolled rates ``varpi`` (2,). The algorithm of docs/math.md S.3.1::

    N <- I_n; v_reg <- 0; Jbar_c <- 0 (n x 2)
    for i = 0..eta:
        A  <- J_i N                       # N = N_{0|...|i-1}, augmented projector (15)-(16)
        paper (13):  v_reg <- v_reg + A^+ r_i
        SS:          v_reg <- v_reg + A^+ (r_i - J_i v_reg)
        Jbar_c <- A^+ Jbar_i + (I - A^+ J_i) Jbar_c          # (14)
        N <- I - J_aug^+ J_aug with J_aug = [J_0; ...; J_i]
    v* = v_reg - Jbar_c varpi

``mode="exact"`` is that, with Moore-Penrose inverses (singular-value truncation, rtol 1e-10)
and no clamp: the properties of docs/math.md S.3.2 hold to rounding. It is the oracle, written
as the formulas read. ``mode="robust"`` (default) adds the regularisation of docs/math.md
S.3.4/S.3.6/S.3.7: exact row normalisation, dropping rows flagged satisfied (dead-zone), no
damping on level 0, variable-damping least squares on the projected Jacobians of lower levels, a
clamp on each lower-level contribution, varpi compensation on the first ``comp_levels`` levels
only, and optional joint-rate weighting. Every regularisation of level i lives in
``range(N_{0..i-1})``, so higher levels stay exact.

The robust law is one routine, :func:`robust_law`, on the stacked arrays: it keeps the
augmented projector as an orthonormal basis ``Q`` of the higher levels' row space
(``N = I - Q^T Q``), takes one SVD of each projected level ``J_i N`` (one-sided Jacobi, no LAPACK
call) and inverts its singular values with :func:`inverse_singular_value`, the one damped inverse
of the package. It is compiled with numba (the same Python source; ``NUMBA_DISABLE_JIT=1`` runs it interpreted).
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple, Protocol

import numba
import numpy as np
from numpy.typing import ArrayLike

from uamtool.control.tasks.base import TaskValue
from uamtool.errors import InputError
from uamtool.geometry import Array

__all__ = ["Level", "LevelDiagnostics", "PriorityResult", "inverse_singular_value", "priority_velocity", "robust_law",
           "solve_priority", "solve_stacked", "weight_scale"]

Mode = Literal["exact", "robust"]
Variant = Literal["paper", "siciliano-slotine"]


class Level:
    """One priority level of the stack (read-only by convention).

    Attributes:
        J: (mu, n) task Jacobian w.r.t. ``v = [o_b_dot, omega_z, q_dot]``.
        Jbar: (mu, 2) Jacobian w.r.t. ``varpi = [omega_x, omega_y]``.
        error: (mu,) ``sigma~ = sigma* - sigma``.
        gain: ``lambda`` (scalar) or ``Lambda`` ((mu,) diagonal or (mu, mu)), 1/s.
        feedforward: (mu,) optional; the requested rate is ``Lambda sigma~ - feedforward``
            (pass ``dsigma/dt`` of a moving target, docs/math.md S.3.8).
        rate: (mu,) optional; when given it replaces ``Lambda sigma~ - feedforward`` (e.g. the
            cruise-saturated rate of S.3.8).
        satisfied: (mu,) optional booleans; in robust mode these rows are dropped (the
            dead-zone of docs/math.md S.3.4 item 2).
        name: label for the diagnostics.
        values: the task values of a level made by :meth:`of` (empty otherwise). Such a level
            makes ``J``, ``Jbar``, ``error``, ``feedforward`` and ``rate`` from them on first
            access, and :func:`solve_priority` stacks the values' ``jacobian`` buffers directly.
    """

    __slots__ = ("_J", "_Jbar", "_error", "_feedforward", "_rate", "gain", "name", "satisfied", "values")

    def __init__(self, J: ArrayLike, Jbar: ArrayLike, error: ArrayLike, gain: float | ArrayLike = 1.0,
                 feedforward: ArrayLike | None = None, rate: ArrayLike | None = None,
                 satisfied: ArrayLike | None = None, name: str = "") -> None:
        self._J, self._Jbar, self._error, self.gain = J, Jbar, error, gain
        self._feedforward, self._rate, self.satisfied, self.name = feedforward, rate, satisfied, name
        self.values: tuple[TaskValueLike, ...] = ()

    @classmethod
    def of(cls, *values: TaskValueLike, gain: float | ArrayLike = 1.0, satisfied: ArrayLike | None = None,
           name: str = "") -> Level:
        """The level of one or more evaluated tasks (:class:`~uamtool.control.tasks.TaskValue`), stacked.

        ``J``, ``Jbar`` and ``sigma~ = -value`` are the tasks' rows one after the other, and the
        feed-forward is their ``dsigma_dt`` (docs/math.md S.3.8). With a scalar gain the requested
        rate is ``-gain value - dsigma_dt``. Nothing is stacked here: the arrays are made on first
        access, and :func:`solve_priority` reads the values themselves.
        """
        if cls is not Level:
            lvl = cls(None, None, None, gain, None, None, satisfied, name)
            lvl.values = values
            return lvl
        lvl = _new_level(Level)  # the attributes of __init__ set here: one call fewer per level
        lvl._J = lvl._Jbar = lvl._error = lvl._feedforward = lvl._rate = None
        lvl.gain, lvl.satisfied, lvl.name, lvl.values = gain, satisfied, name, values
        return lvl

    @property
    def J(self) -> ArrayLike:
        if self._J is None:
            self._J = self.values[0].J if len(self.values) == 1 else np.concatenate([tv.J for tv in self.values])
        return self._J

    @property
    def Jbar(self) -> ArrayLike:
        if self._Jbar is None:
            vals = self.values
            self._Jbar = vals[0].Jbar if len(vals) == 1 else np.concatenate([tv.Jbar for tv in vals])
        return self._Jbar

    @property
    def error(self) -> ArrayLike:
        if self._error is None:
            self._error = -self._stacked_value()
        return self._error

    @property
    def feedforward(self) -> ArrayLike | None:
        if self._feedforward is None and self.values:
            vals = self.values
            self._feedforward = vals[0].dsigma_dt if len(vals) == 1 else np.concatenate([tv.dsigma_dt for tv in vals])
        return self._feedforward

    @property
    def rate(self) -> ArrayLike | None:
        if self._rate is None and self.values and _is_scalar(self.gain):
            self._rate = np.array(_scalar_gain_rates(self.values, float(self.gain), []))
        return self._rate

    def _stacked_value(self) -> Array:
        vals = self.values
        return vals[0].value if len(vals) == 1 else np.concatenate([tv.value for tv in vals])

    def requested_rate(self) -> Array:
        """``r_i`` (mu,): ``rate`` if given, else ``Lambda sigma~ - feedforward``."""
        r = self.rate
        if r is not None:
            return r if type(r) is np.ndarray and r.ndim == 1 and r.dtype == np.float64 else (
                np.asarray(r, dtype=float).reshape(-1))
        err = np.asarray(self.error, dtype=float).reshape(-1)
        g = self.gain
        if isinstance(g, (int, float)):
            r = err * g
        else:
            g = np.asarray(g, dtype=float)
            r = g @ err if g.ndim == 2 else g * err
        ff = self.feedforward
        if ff is not None:
            r = r - np.asarray(ff, dtype=float).reshape(-1)
        return r

    def __repr__(self) -> str:
        return (f"Level(J={self.J!r}, Jbar={self.Jbar!r}, error={self.error!r}, gain={self.gain!r}, "
                f"feedforward={self.feedforward!r}, rate={self.rate!r}, satisfied={self.satisfied!r}, "
                f"name={self.name!r})")


_new_level = object.__new__


def _is_scalar(gain: object) -> bool:
    """Whether a gain is one number (a Python int or float)."""
    g = type(gain)
    return g is float or g is int


def _scalar_gain_rates(values: tuple[TaskValueLike, ...], gain: float, out: list[float]) -> list[float]:
    """The requested rates ``-gain value - dsigma_dt`` of task values with one gain, row by row (floats),
    appended to ``out`` (returned).

    A scalar task contributes ``-gain sigma - dsigma_dt`` in float arithmetic, a vector one its
    rows; :attr:`Level.rate` and :func:`solve_priority` both take the rates from here.
    """
    k = -gain
    for tv in values:
        if type(tv) is TaskValue and tv.scalar:
            out.append(tv.sigma * k - tv.feedforward)  # type: ignore[operator]
        else:
            out.extend((np.asarray(tv.value, dtype=float) * k - np.asarray(tv.dsigma_dt, dtype=float)).tolist())
    return out


class LevelDiagnostics(NamedTuple):
    """What the law did at one level.

    Attributes:
        name: the level's name.
        rows: rows used (after the dead-zone).
        rank: numerical rank of the projected Jacobian ``J_i N`` (normalised rows in robust mode).
        sigma_min: smallest singular value of ``J_i N`` (normalised rows in robust mode; for a
            scalar task, the sine of the angle between J_i and the higher tasks' row space),
            0 when no row is left.
        requested: (mu,) requested rate ``r_i`` (task units per s).
        achieved: (mu,) ``J_i v* + Jbar_i varpi`` of the final command.
        damped: whether damping acted (a singular value below ``dls_eps``).
        clamped: whether the contribution clamp acted.
        contribution_norm: ``||c_i||`` of the level's regulation contribution after the clamp.
    """

    name: str
    rows: int
    rank: int
    sigma_min: float
    requested: Array
    achieved: Array
    damped: bool
    clamped: bool
    contribution_norm: float


class PriorityResult:
    """Command and per-level diagnostics of :func:`solve_priority`.

    Attributes:
        v: (n,) the command ``v*``.
        levels: one :class:`LevelDiagnostics` per level (built on first access; empty when the
            law ran with ``diagnostics=False``).
    """

    __slots__ = ("_args", "_levels", "_make", "v")

    def __init__(self, v: Array, levels: tuple[LevelDiagnostics, ...] | None = None,
                 _args: tuple[object, ...] | None = None, _make: object = None) -> None:
        self.v = v
        self._levels = levels
        self._args = _args
        self._make = _make  # what builds the levels from _args (None: _diagnostics)

    @property
    def levels(self) -> tuple[LevelDiagnostics, ...]:
        if self._levels is None:
            make = _diagnostics if self._make is None else self._make
            self._levels = () if self._args is None else make(*self._args)  # type: ignore[operator]
            self._args = self._make = None
        return self._levels

    def __repr__(self) -> str:
        return f"PriorityResult(v={self.v!r}, levels={self.levels!r})"


def _diagnostics(J: Array, Jbar: Array, rate: Array, sizes: list[int], w: Array, v: Array, info: Array,
                 names: list[str] | None) -> tuple[LevelDiagnostics, ...]:
    """Per-level diagnostics from the law's ``info`` rows ``(rows, rank, sigma_min, damped, clamped, ||c||)``."""
    achieved = J @ v + Jbar @ w
    diags = []
    row = 0
    for i, (size, (rows, rank, smin, damped, clamped, cn)) in enumerate(zip(sizes, info.tolist(), strict=True)):
        diags.append(LevelDiagnostics("" if names is None else names[i], int(rows), int(rank), smin,
                                      rate[row:row + size], achieved[row:row + size], damped != 0.0, clamped != 0.0,
                                      cn))
        row += size
    return tuple(diags)


def _block_diagnostics(blocks: tuple[Array, ...], rate: Array, sizes: list[int], w: Array, v: Array, info: Array,
                       levels: tuple[Level, ...]) -> tuple[LevelDiagnostics, ...]:
    """:func:`_diagnostics` of :func:`solve_priority`'s ``[J | Jbar]`` row blocks and levels."""
    S = np.concatenate(blocks)
    n = S.shape[1] - 2
    return _diagnostics(S[:, :n], S[:, n:], rate, sizes, w, v, info, [lvl.name for lvl in levels])


def priority_velocity(levels: list[Level] | tuple[Level, ...], varpi: ArrayLike, mode: Mode = "robust",
                      variant: Variant = "paper", **options: object) -> Array:
    """The command ``v*`` (n,) of eqs. (13)-(16); see :func:`solve_priority` for the options."""
    return solve_priority(levels, varpi, mode=mode, variant=variant, **options).v  # type: ignore[arg-type]


def solve_priority(levels: list[Level] | tuple[Level, ...], varpi: ArrayLike, mode: Mode = "robust",
                   variant: Variant = "paper", *, comp_levels: int | None = None, clamp: float | None = 0.2,
                   dls_eps: float = 0.05, dls_max: float = 0.05, rank_rtol: float = 1e-10,
                   weights: ArrayLike | None = None, diagnostics: bool = True) -> PriorityResult:
    """Hierarchical task-priority velocity with varpi compensation (eqs. 13-16, docs/math.md S.3.1).

    A level made by :meth:`Level.of` with a scalar gain is read from its task values directly (their
    ``jacobian`` buffers and float rates, no stacked arrays in between); any other level from its
    ``J``, ``Jbar`` and :meth:`Level.requested_rate`. Both give the same command to the bit.

    Args:
        levels: the stack, highest priority first. All J have the same n columns.
        varpi: (2,) measured ``[omega_x, omega_y]`` in the world frame (rad/s).
        mode: ``"exact"``: Moore-Penrose inverses with singular-value truncation (rtol
            ``rank_rtol``), compensation on every level, no normalisation, damping, clamp or
            weighting (the unit tests of docs/math.md S.3.2). ``"robust"``: the regularisation of
            docs/math.md S.3.4 (see the module docstring).
        variant: ``"paper"`` (eq. 13) or ``"siciliano-slotine"`` (docs/math.md S.3.3, which also
            removes the higher->lower coupling of independent tasks).
        comp_levels: compensate varpi (recursion 14) on the first ``comp_levels`` levels only.
            None means every level in exact mode and 1 (the main task) in robust mode
            (docs/math.md S.3.7).
        clamp: robust mode: ``c_i <- c_i min(1, clamp/||c_i||)`` for levels >= 1 (SI units of v);
            None disables it.
        dls_eps: robust mode: singular values of the normalised ``J_i N`` (i >= 1) below this
            get variable damping ``d^2 = (1 - (s/eps)^2) dls_max^2``.
        dls_max: robust mode: the maximum damping factor.
        rank_rtol: singular values below ``rank_rtol`` (times the largest row norm) count as 0
            for the inverses and the augmented projector.
        weights: robust mode: (n,) positive diagonal W of ``min v^T W v`` (docs/math.md S.3.6),
            e.g. 10 on the joint rates; None means W = I.
        diagnostics: whether to fill :attr:`PriorityResult.levels`.

    Returns:
        The :class:`PriorityResult` with ``v`` (n,).

    Raises:
        InputError: on inconsistent shapes or an unknown mode/variant.
    """
    if not levels:
        raise InputError("priority law: the stack is empty")
    first = levels[0].values
    n = first[0].jacobian.shape[1] - 2 if first and type(first[0]) is TaskValue else np.shape(levels[0].J)[-1]
    width = n + 2
    blocks: list[Array] = []  # [J | Jbar] row blocks, top level first
    rates: list[float] = []
    sizes: list[int] = []
    keep: list[bool] | None = None
    for i, lvl in enumerate(levels):
        values, gain = lvl.values, lvl.gain
        mu = 0
        if values and (type(gain) is float or type(gain) is int):  # task values: their buffers, float rates
            for tv in values:
                # a TaskValue's buffer as it is (numba types it; the width guards the compiled reads)
                b = tv.jacobian if type(tv) is TaskValue else None
                if b is None or b.ndim != 2 or b.shape[1] != width:
                    b = _block(tv.J, tv.Jbar, n, i, lvl.name)
                blocks.append(b)
                mu += b.shape[0]
            _scalar_gain_rates(values, float(gain), rates)
        else:
            b = _block(lvl.J, lvl.Jbar, n, i, lvl.name)
            r = lvl.requested_rate()
            mu = b.shape[0]
            if r.shape != (mu,):
                raise InputError(f"priority law: level {i} ({lvl.name}): J has {mu} rows and the rate {r.shape}")
            blocks.append(b)
            rates += r.tolist()
        if lvl.satisfied is not None or keep is not None:
            keep = ([True] * (len(rates) - mu) if keep is None else keep) + (
                [True] * mu if lvl.satisfied is None else [not bool(x) for x in np.ravel(lvl.satisfied)])
        sizes.append(mu)
    m = len(rates)
    r_all = np.array(rates)
    if mode != "robust":
        S = np.concatenate(blocks)
        return solve_stacked(S[:, :n], S[:, n:], r_all, sizes, varpi, mode=mode, variant=variant,
                             names=[lvl.name for lvl in levels],
                             keep=keep, comp_levels=comp_levels, clamp=clamp, dls_eps=dls_eps, dls_max=dls_max,
                             rank_rtol=rank_rtol, weights=weights, diagnostics=diagnostics)
    options = _robust_options(variant, comp_levels, clamp, dls_eps, dls_max, rank_rtol)
    v, info = np.empty(n), np.empty((len(sizes), 6))
    w = varpi.copy() if type(varpi) is np.ndarray and varpi.shape == (2,) and varpi.dtype is _F64 else (
        np.array(varpi, dtype=float).reshape(2))
    if keep is None:
        keep_a = _ALL if m <= _ALL.shape[0] else np.ones(m, dtype=np.bool_)
    else:
        if len(keep) != m:
            raise InputError(f"priority law: {len(keep)} satisfied flags for {m} rows")
        keep_a = np.array(keep, dtype=np.bool_)
    row_blocks = tuple(blocks)
    _stack_robust(row_blocks, keep_a, weight_scale(weights, n), w, *options, r_all, _sizes_array(sizes), v, info)
    if not diagnostics:
        return PriorityResult(v, ())
    return PriorityResult(v, None, (row_blocks, r_all, sizes, w, v, info, tuple(levels)), _block_diagnostics)


_F64 = np.dtype(np.float64)


def _block(J: ArrayLike, Jbar: ArrayLike, n: int, i: int, name: str) -> Array:
    """``[J | Jbar]`` (mu, n + 2) of level ``i`` as one C-contiguous float array.

    Raises:
        InputError: if the shapes disagree.
    """
    J = np.asarray(J, dtype=float)
    Jb = np.asarray(Jbar, dtype=float)
    if J.ndim == 1 and J.shape[0] == n:
        J = J.reshape(1, n)
    if Jb.ndim == 1 and Jb.shape[0] == 2:
        Jb = Jb.reshape(1, 2)
    if J.ndim != 2 or J.shape[1] != n or Jb.shape != (J.shape[0], 2):
        raise InputError(f"priority law: level {i} ({name}): J {J.shape} and Jbar {Jb.shape} do not fit {n} "
                         f"controlled velocities and the same number of rows")
    return np.concatenate((J, Jb), axis=1)


_sizes: dict[tuple[int, ...], Array] = {}


def _sizes_array(sizes: list[int]) -> Array:
    """``sizes`` as an int64 array, one per stack shape (cached)."""
    key = tuple(sizes)
    a = _sizes.get(key)
    if a is None:
        if len(_sizes) > 256:
            _sizes.clear()
        a = _sizes[key] = np.array(sizes, dtype=np.int64)
    return a


def _robust_options(variant: str, comp_levels: int | None, clamp: float | None, dls_eps: float, dls_max: float,
                    rank_rtol: float) -> tuple[bool, int, float, float, float, float]:
    """``(ss, ncomp, clamp, eps, dmax, rtol)`` of :func:`robust_law` from the options of :func:`solve_priority`.

    Raises:
        InputError: on an unknown variant.
    """
    ss = variant == "siciliano-slotine"
    if not ss and variant != "paper":
        raise InputError(f"priority law: variant must be 'paper' or 'siciliano-slotine', got {variant!r}")
    return (ss, 1 if comp_levels is None else int(comp_levels), math.inf if clamp is None else float(clamp),
            float(dls_eps), float(dls_max), float(rank_rtol))


@numba.njit(cache=True)
def _stack_robust(blocks: tuple[Array, ...], keep: Array, scale: Array, w: Array, ss: bool, ncomp: int, clamp: float,
                  eps: float, dmax: float, rtol: float, r: Array, sizes: Array, v: Array, info: Array) -> None:
    """Stack the ``[J | Jbar]`` row blocks into ``J`` and ``Jbar`` and run :func:`robust_law` on them and the
    rates ``r`` (one compiled call: no Python-level stacking)."""
    m, n = r.shape[0], v.shape[0]
    J, Jb = np.empty((m, n)), np.empty((m, 2))
    row = 0
    for i in range(len(blocks)):
        B = blocks[i]
        for a in range(B.shape[0]):
            for j in range(n):
                J[row, j] = B[a, j]
            Jb[row, 0], Jb[row, 1] = B[a, n], B[a, n + 1]
            row += 1
    robust_law(J, Jb, r, sizes, keep, scale, w, ss, ncomp, clamp, eps, dmax, rtol, v, info)


def solve_stacked(J: Array, Jbar: Array, rate: Array, sizes: list[int], varpi: ArrayLike, mode: Mode = "robust",
                  variant: Variant = "paper", *, names: list[str] | None = None, keep: ArrayLike | None = None,
                  comp_levels: int | None = None, clamp: float | None = 0.2, dls_eps: float = 0.05,
                  dls_max: float = 0.05, rank_rtol: float = 1e-10, weights: ArrayLike | None = None,
                  diagnostics: bool = True) -> PriorityResult:
    """:func:`solve_priority` on levels already stacked: ``J`` (m, n), ``Jbar`` (m, 2), ``rate`` (m,).

    Args:
        sizes: rows per level, highest priority first (``sum(sizes) == m``).
        names: level names for the diagnostics.
        keep: (m,) robust mode: False drops the row (the dead-zone).
        Other arguments: as :func:`solve_priority`.
    """
    if mode != "robust" and mode != "exact":
        raise InputError(f"priority law: mode must be 'exact' or 'robust', got {mode!r}")
    ss, ncomp, clamp_, eps, dmax, rtol = _robust_options(variant, comp_levels, clamp, dls_eps, dls_max, rank_rtol)
    if not (type(J) is np.ndarray and J.dtype == np.float64 and J.flags.c_contiguous):
        J = np.ascontiguousarray(J, dtype=float)
    m, n = J.shape
    if not sizes or sum(sizes) != m:
        raise InputError(f"priority law: level sizes {sizes} do not add up to the {m} stacked rows")
    if not (type(Jbar) is np.ndarray and Jbar.dtype == np.float64 and Jbar.flags.c_contiguous):
        Jbar = np.ascontiguousarray(Jbar, dtype=float)
    if not (type(rate) is np.ndarray and rate.dtype == np.float64 and rate.flags.c_contiguous):
        rate = np.ascontiguousarray(rate, dtype=float)
    w = np.array(varpi, dtype=float).reshape(2)
    if mode == "exact":
        ncomp = len(sizes) if comp_levels is None else int(comp_levels)
        v, info = _solve_exact(J, Jbar, rate, sizes, w, ss, ncomp, rank_rtol)
    else:
        keep_a = _ALL if keep is None and m <= _ALL.shape[0] else np.ones(m, dtype=np.bool_) if keep is None else (
            np.asarray(keep, dtype=np.bool_))
        v, info = np.empty(n), np.empty((len(sizes), 6))
        robust_law(J, Jbar, rate, np.array(sizes, dtype=np.int64), keep_a, weight_scale(weights, n), w, ss, ncomp,
                   clamp_, eps, dmax, rtol, v, info)
    if not diagnostics:
        return PriorityResult(v, ())
    return PriorityResult(v, None, (J, Jbar, rate, sizes, w, v, info, names))


_ALL = np.ones(64, dtype=np.bool_)  # keep every row (the law reads only the first m; writable: one compiled type)

_scale_cache: list[tuple[object, bytes, Array]] = []


def weight_scale(weights: ArrayLike | None, n: int) -> Array:
    """``W^-1/2`` (n,) of the joint-rate weighting (ones for None), cached for the last weights array.

    Raises:
        InputError: if a weight is not positive.
    """
    if weights is None:
        return np.ones(n)
    if isinstance(weights, np.ndarray) and _scale_cache:
        obj, key, scale = _scale_cache[0]
        if obj is weights and key == weights.tobytes():
            return scale
    wv = np.asarray(weights, dtype=float).reshape(n)
    if not np.all(wv > 0.0):
        raise InputError(f"priority law: weights must be > 0, got {wv}")
    scale = 1.0 / np.sqrt(wv)
    if isinstance(weights, np.ndarray):
        _scale_cache[:] = [(weights, weights.tobytes(), scale)]
    return scale


@numba.njit(cache=True)
def inverse_singular_value(s: float, eps: float, dmax: float) -> tuple[float, bool]:
    """``(1/s, False)``, or ``(s/(s^2 + d^2), True)`` with ``d^2 = (1 - (s/eps)^2) dmax^2`` for ``s < eps``.

    The variable damping of docs/math.md S.3.4 item 3; ``eps = 0`` gives the plain inverse. The
    one inverse of a singular value used by both modes of the law.
    """
    if s < eps:
        return s / (s * s + (1.0 - (s / eps) ** 2) * dmax * dmax), True
    return 1.0 / s, False


def _solve_exact(J_all: Array, Jb_all: Array, r_all: Array, sizes: list[int], w: Array, ss: bool, ncomp: int,
                 rank_rtol: float) -> tuple[Array, Array]:
    """Eqs. (13)-(16) literally: Moore-Penrose inverses with truncation, N from the SVD of J_aug."""
    n = J_all.shape[1]
    N = np.eye(n)
    v = np.zeros(n)
    Jbc = np.zeros((n, 2))
    info = np.zeros((len(sizes), 6))
    row = 0
    for i, size in enumerate(sizes):
        J, Jb, r = J_all[row:row + size], Jb_all[row:row + size], r_all[row:row + size]
        row += size
        # A^+ of A = J_i N: singular values above rtol inverted, the others dropped
        U, svals, Vt = np.linalg.svd(J @ N, full_matrices=False)
        tol = rank_rtol * max(1.0, float(np.abs(J).max()))
        inv = np.array([inverse_singular_value(s, 0.0, 0.0)[0] if s > tol else 0.0 for s in svals.tolist()])
        Ainv = (Vt.T * inv) @ U.T
        c = Ainv @ (r - J @ v if ss else r)
        v = v + c
        if i < ncomp:
            Jbc = Ainv @ Jb + Jbc - (Ainv @ J) @ Jbc  # (14)
        _, s, Vt_aug = np.linalg.svd(J_all[:row], full_matrices=False)
        Vk = Vt_aug[s > rank_rtol * max(float(s[0]), 1e-300)]
        N = np.eye(n) - Vk.T @ Vk  # (15)-(16)
        info[i] = (size, np.count_nonzero(inv), svals.min(), 0.0, 0.0, math.sqrt(float(c @ c)))
    return v - Jbc @ w, info


@numba.njit(cache=True)
def _svd(A: Array) -> tuple[Array, Array, Array]:
    """Thin SVD ``A = U diag(s) Vt`` of a short matrix (mu <= n): :func:`_svd_into` on a copy."""
    mu = A.shape[0]
    B, U, s = A.copy(), np.empty((mu, mu)), np.empty(mu)
    _svd_into(B, mu, U, s)
    return U, s, B


@numba.njit(cache=True)
def _svd_into(B: Array, mu: int, U: Array, s: Array) -> None:
    """Thin SVD of the first ``mu`` rows of ``B`` in place, by one-sided Jacobi on its rows:
    ``B[:mu]`` becomes ``Vt``, ``U[:mu, :mu]`` and ``s[:mu]`` are filled.

    Plane rotations of row pairs (accumulated in ``U``) until every pair is orthogonal to rounding;
    then ``s`` are the row norms and ``Vt`` the normalised rows (zero rows for ``s = 0``). For the
    few rows of a task level this is cheaper than a LAPACK call and as accurate.
    """
    n = B.shape[1]
    for a in range(mu):
        for b in range(mu):
            U[a, b] = 1.0 if a == b else 0.0
    for _ in range(60):  # sweeps; quadratic convergence, a handful suffice
        rotated = False
        for p in range(mu - 1):
            for r in range(p + 1, mu):
                alpha = beta = gamma = 0.0
                for j in range(n):
                    alpha += B[p, j] * B[p, j]
                    beta += B[r, j] * B[r, j]
                    gamma += B[p, j] * B[r, j]
                if abs(gamma) <= 1e-15 * math.sqrt(alpha * beta) or gamma == 0.0:
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                sn = c * t
                for j in range(n):
                    bp, br = B[p, j], B[r, j]
                    B[p, j], B[r, j] = c * bp - sn * br, sn * bp + c * br
                for j in range(mu):
                    up, ur = U[j, p], U[j, r]
                    U[j, p], U[j, r] = c * up - sn * ur, sn * up + c * ur
        if not rotated:
            break
    for a in range(mu):
        norm = 0.0
        for j in range(n):
            norm += B[a, j] * B[a, j]
        norm = math.sqrt(norm)
        s[a] = norm
        if norm > 0.0:
            for j in range(n):
                B[a, j] /= norm


@numba.njit(cache=True)
def robust_law(J: Array, Jb: Array, r: Array, sizes: Array, keep: Array, scale: Array, w: Array, ss: bool,
               ncomp: int, clamp: float, eps: float, dmax: float, rtol: float, v_out: Array, info: Array) -> None:
    """The robust law (docs/math.md S.3.4-S.3.7) on stacked levels, into ``v_out`` and ``info``.

    The compiled routine behind :func:`solve_stacked` (``mode="robust"``), for callers that keep
    their stacked arrays ready (the controller); it checks nothing. The products are loops into
    work arrays allocated once per call (a small-matrix BLAS call, or an array per product, costs
    more than the arithmetic).

    Args:
        J: (m, n) stacked Jacobians, highest level first. Jb: (m, 2). r: (m,) requested rates.
        sizes: (levels,) rows per level. keep: (m,) False drops a row (dead-zone).
        scale: (n,) ``W^-1/2`` of the joint-rate weighting (S.3.6). w: (2,) varpi.
        ss: Siciliano-Slotine regulation. ncomp: levels whose varpi is compensated (S.3.7).
        clamp: lower-level contribution clamp (inf: none). eps, dmax: variable damping.
        rtol: rank threshold on the normalised rows.

    Outputs (arguments, because returning new arrays from compiled code costs more than the work):
        v_out: (n,) ``v*``.
        info: (levels, 6) rows used, rank, smallest singular value of the normalised ``J_i N``,
            damped, clamped and the contribution norm of each level.
    """
    m, n = J.shape
    info[:] = 0.0
    Q = np.zeros((n, n))  # rows 0..k-1: orthonormal basis of the higher levels' row space, N = I - Q^T Q
    k = 0
    v = np.zeros(n)
    Jbc = np.zeros((n, 2))
    big = 1
    for i in range(sizes.shape[0]):
        big = max(big, sizes[i])
    # work arrays of a level: its normalised rows Jn, Jbn, rn; A = J_i N (becomes Vt), U, s of the SVD;
    # the inverses of s, A^+ (n, mu), P = Jn Q^T, t (mu), the contribution c and T = Jbn - Jn Jbc
    Jn, Jbn, rn = np.empty((big, n)), np.empty((big, 2)), np.empty(big)
    A, U, s, inv = np.empty((big, n)), np.empty((big, big)), np.empty(big), np.empty(big)
    Ainv, P, t, c, T = np.empty((n, big)), np.empty((big, n)), np.empty(big), np.empty(n), np.empty((big, 2))
    first = 0
    for i in range(sizes.shape[0]):
        # the level's kept rows, in the weighted coordinates and normalised (S.3.4 items 1-2)
        mu = 0
        for a in range(first, first + sizes[i]):
            norm = 0.0
            for j in range(n):
                x = J[a, j] * scale[j]
                norm += x * x
            norm = math.sqrt(norm)
            if keep[a] and norm > 1e-300:
                for j in range(n):
                    Jn[mu, j] = (J[a, j] * scale[j]) / norm
                Jbn[mu, 0], Jbn[mu, 1] = Jb[a, 0] / norm, Jb[a, 1] / norm
                rn[mu] = r[a] / norm
                mu += 1
        first += sizes[i]
        if mu == 0:
            continue
        if k:  # J_i N = Jn - (Jn Q^T) Q
            for a in range(mu):
                for b in range(k):
                    acc = 0.0
                    for j in range(n):
                        acc += Jn[a, j] * Q[b, j]
                    P[a, b] = acc
            for a in range(mu):
                for j in range(n):
                    acc = 0.0
                    for b in range(k):
                        acc += P[a, b] * Q[b, j]
                    A[a, j] = Jn[a, j] - acc
        else:
            for a in range(mu):
                for j in range(n):
                    A[a, j] = Jn[a, j]
        _svd_into(A, mu, U, s)  # A <- Vt
        lower = i > 0
        damped = False
        rank = 0
        for a in range(mu):
            if s[a] > rtol:
                inv[a], d = inverse_singular_value(s[a], eps if lower else 0.0, dmax)
                damped |= d
                for j in range(n):
                    Q[k + rank, j] = A[a, j]
                rank += 1
            else:
                inv[a] = 0.0
                damped |= lower
        for j in range(n):  # A^+ = Vt^T diag(inv) U^T
            for b in range(mu):
                acc = 0.0
                for a in range(mu):
                    acc += (A[a, j] * inv[a]) * U[b, a]
                Ainv[j, b] = acc
        for a in range(mu):  # the level's request: rn, or rn - Jn v (Siciliano-Slotine)
            if ss:
                acc = 0.0
                for j in range(n):
                    acc += Jn[a, j] * v[j]
                t[a] = rn[a] - acc
            else:
                t[a] = rn[a]
        cn = 0.0
        for j in range(n):  # c = A^+ t
            acc = 0.0
            for b in range(mu):
                acc += Ainv[j, b] * t[b]
            c[j] = acc
            cn += acc * acc
        cn = math.sqrt(cn)
        clamped = lower and cn > clamp  # S.3.4 item 4
        if clamped:
            f = clamp / cn
            for j in range(n):
                c[j] *= f
            cn = clamp
        for j in range(n):
            v[j] += c[j]
        if i < ncomp:  # (14): Jbc += A^+ (Jbn - Jn Jbc)
            for a in range(mu):
                for col in range(2):
                    acc = 0.0
                    for j in range(n):
                        acc += Jn[a, j] * Jbc[j, col]
                    T[a, col] = Jbn[a, col] - acc
            for j in range(n):
                for col in range(2):
                    acc = 0.0
                    for b in range(mu):
                        acc += Ainv[j, b] * T[b, col]
                    Jbc[j, col] += acc
        k += rank
        info[i, 0], info[i, 1], info[i, 2] = mu, rank, s[:mu].min()
        info[i, 3], info[i, 4], info[i, 5] = damped, clamped, cn
    for j in range(n):  # v* = (v - Jbc varpi) W^-1/2
        acc = 0.0
        acc += Jbc[j, 0] * w[0]
        acc += Jbc[j, 1] * w[1]
        v_out[j] = (v[j] - acc) * scale[j]
