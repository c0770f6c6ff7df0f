"""The dual solvers of every learner, with one set of named tolerances
(docs/algorithms.md §2.5, §3.2, §5.1).

Every dual here is convex and smooth where it is finite, and the learners check the bounds it
promises on the result itself:

* the reduced sub-policy dual of LaDiPS (ω*(η) in closed form, its slope ξ − KL(η, ω*(η))
  increasing in η) by :func:`increasing_root`, Newton in log η safeguarded by bisection;
* the gating dual of LaDiPS, two variables with an analytic Hessian, by a projected Newton method
  with a backtracking line search in the box of its bounds (:func:`box_newton`);
* the HiREPS dual and the sub-policy dual's fallback (and the gating dual's, should Newton fail) by
  L-BFGS-B on their analytic gradients;

both through :func:`minimise_dual`, from the starting points in order until ``accept`` — the caller's
check of the bounds on the result — holds.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.optimize import minimize

__all__ = [
    "DUAL_STARTS",
    "ETA_MAX",
    "GRADIENT_TOL",
    "LBFGS_OPTIONS",
    "RELATIVE_GRADIENT_TOL",
    "box_newton",
    "increasing_root",
    "minimise_dual",
    "root_tolerance",
]

GRADIENT_TOL = 1e-9
"""The reduced sub-policy dual's root is accepted when |ξ − KL| is below this (nats) or below
``RELATIVE_GRADIENT_TOL`` · ξ, whichever is smaller: far inside the learners' check tolerance (10⁻³
relative), and above the round-off of a KL evaluated from log-determinants of −300."""
RELATIVE_GRADIENT_TOL = 1e-6
"""… relative to ξ, for bounds ξ < 10⁻³ (:func:`root_tolerance`)."""
STEP_TOL = 1e-13
"""… or when its bracket is narrower than this in log η."""
MAX_LOG_STEP = 3.0
"""A Newton step changes η by a factor of at most e^3 (the slope behaves like log η far away)."""
MAX_ITER = 100
LBFGS_OPTIONS = {"ftol": 1e-15, "gtol": 1e-11, "maxiter": 2000, "maxls": 50}
"""L-BFGS-B options of every dual it solves (HiREPS's feature-matching gradient must reach 10⁻⁶
and below, which sets the strictness)."""

NEWTON_GRADIENT_TOL = 1e-10
""":func:`box_newton` stops when every free variable's derivative is below this (a gating dual's
derivatives are ε − KL and H − α, in nats)."""
NEWTON_MAX_ITER = 100
ARMIJO = 1e-4
"""Sufficient decrease of :func:`box_newton`'s line search, g(x + t d) ≤ g(x) + ``ARMIJO`` ∇gᵀ(Δx) …"""
ROUND_OFF = 1e-13
"""… up to this times |g| (near the optimum a step's decrease is below the dual's round-off)."""
MAX_LINE_SEARCH = 60

ETA_MAX = 1e8
"""Upper bound of the multipliers η, ω of LaDiPS's duals."""
DUAL_STARTS = ((1.0, 1.0), (10.0, 10.0), (0.1, 0.1), (100.0, 100.0), (0.01, 0.01))
"""The fixed starting points (η, ω) of LaDiPS's two-variable duals, after the warm start."""

Bounds = Sequence[tuple[float | None, float | None]]


def _limits(bounds: Bounds) -> tuple[np.ndarray, np.ndarray]:
    lower = np.array([-np.inf if b[0] is None else b[0] for b in bounds], dtype=float)
    upper = np.array([np.inf if b[1] is None else b[1] for b in bounds], dtype=float)
    return lower, upper


def root_tolerance(bound: float) -> float:
    """The tolerance on |ξ − KL| of the reduced dual's root for the KL bound ξ = ``bound``:
    min(``GRADIENT_TOL``, ``RELATIVE_GRADIENT_TOL`` · ξ)."""
    return min(GRADIENT_TOL, RELATIVE_GRADIENT_TOL * bound)


def increasing_root(
    fun: Callable[[float], tuple[float, float]],
    x0: float,
    low: float,
    high: float,
    tol: float = GRADIENT_TOL,
) -> float:
    """The root of an increasing function on [low, high] > 0, by Newton's method in log x safeguarded
    by bisection (a reduced dual's derivative: its minimiser).

    ``fun``: x -> (r(x), r′(x)), r increasing; a non-finite value (no domain there, e.g. Λ not
    positive definite) counts as the r > 0 side and is never returned. ``x0``: the start (a warm
    start), clipped to [low, high], 0 < low < high. Where a Newton step from r > 0 would leave the
    box below, ``low`` is tried next (a root at ``low``, an inactive KL bound, is then found in one
    step instead of one step of ``MAX_LOG_STEP`` per e-fold; not so above, where a slope that is
    flat near ``low`` would send the search to ``high``); from ``low`` (a warm start at the bound)
    with r < 0 and a step longer than ``MAX_LOG_STEP``, the middle of the box in log x is next.

    Returns ``low`` if r(low) ≥ 0, ``high`` if r(high) ≤ 0, else a point with |r| ≤ ``tol`` or a
    bracket narrower than ``STEP_TOL`` (relative).
    """
    lo, hi = math.log(low), math.log(high)
    a = min(max(math.log(max(x0, low)), lo), hi)
    a_neg, a_pos = lo, hi  # r(a_neg) < 0 < r(a_pos) once known; the ends until then
    known_neg = known_pos = False
    for _ in range(MAX_ITER):
        x = math.exp(a)
        r, dr = fun(x)
        if not math.isfinite(r):
            a_pos, known_pos = a, True
        elif abs(r) <= tol:
            return x
        elif r < 0:
            a_neg, known_neg = a, True
            if a >= hi:
                return high
        else:
            a_pos, known_pos = a, True
            if a <= lo:
                return low
        if known_neg and known_pos and a_pos - a_neg <= STEP_TOL:
            return math.exp(a if math.isfinite(r) else a_neg)  # never a point without a value
        step = -r / (x * dr) if math.isfinite(r) and math.isfinite(dr) and dr > 0 else math.nan
        if math.isfinite(step) and not known_neg and a + step <= lo:
            a = lo  # Newton puts the root below the box: try its end (r(low) ≥ 0 ends the search)
            continue
        if a <= lo and r < 0 and not known_pos and not step <= MAX_LOG_STEP:
            a = 0.5 * (lo + hi)  # from low up: the middle of the box in log x, not e^3 by e^3
            continue
        step = min(max(step, -MAX_LOG_STEP), MAX_LOG_STEP) if math.isfinite(step) else math.nan
        candidate = a + step
        if (
            not math.isfinite(candidate)
            or not (a_neg < candidate < a_pos)
            or (not known_neg and candidate <= lo)
        ):
            if known_neg and known_pos:
                candidate = 0.5 * (a_neg + a_pos)  # bisection
            elif known_neg:
                candidate = min(a_neg + MAX_LOG_STEP, hi)
            elif known_pos:
                candidate = max(a_pos - MAX_LOG_STEP, lo)
        a = candidate
    return math.exp(a)


def _newton_direction(
    grad: tuple[float, float], hess: np.ndarray, free: tuple[bool, bool]
) -> tuple[float, float]:
    """The Newton step −H_FF⁻¹ ∇g_F on the free variables F (0 on the others) of a two-variable
    problem; where H_FF is not positive definite (or its step is no descent direction) the step
    −∂g/∂x_i / H_ii per free variable (−∂g/∂x_i where H_ii is not positive)."""
    (g0, g1), h00, h01, h11 = grad, float(hess[0, 0]), float(hess[0, 1]), float(hess[1, 1])
    if free[0] and free[1]:
        det = h00 * h11 - h01 * h01
        if h00 > 0 and det > 0:
            d0, d1 = (h01 * g1 - h11 * g0) / det, (h01 * g0 - h00 * g1) / det
            if math.isfinite(d0) and math.isfinite(d1) and d0 * g0 + d1 * g1 < 0:
                return d0, d1
    d0 = (-g0 / h00 if h00 > 0 else -g0) if free[0] else 0.0
    d1 = (-g1 / h11 if h11 > 0 else -g1) if free[1] else 0.0
    return d0, d1


def _clip(v: float, low: float, high: float) -> float:
    return min(max(v, low), high)


def _free(x: float, grad: float, low: float, high: float) -> bool:
    """A variable is free unless fixed (low = high) or at a bound its derivative points out of."""
    return not (low == high or (x <= low and grad > 0) or (x >= high and grad < 0))


def box_newton(
    fun: Callable[[np.ndarray], tuple[float, np.ndarray, np.ndarray]],
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    tol: float = NEWTON_GRADIENT_TOL,
) -> np.ndarray | None:
    """Minimise a smooth convex function of two variables in the box [lower, upper] by projected
    Newton steps (Bertsekas 1982) with a backtracking (Armijo) line search.

    A variable at a bound whose derivative points out of the box is held there; the others take
    the Newton step of their block of the Hessian (a scaled gradient step where that block is not
    positive definite), and the step's point is projected onto the box. The step is shortened so
    that no variable moves by more than max(x, 1)·(e^``MAX_LOG_STEP`` − 1): a dual's multipliers
    span many decades, and a nearly singular Hessian gives huge steps (which the line search's
    halvings would never bring back inside the box).

    Parameters
    ----------
    fun : callable
        x (2,) -> (value, gradient (2,), Hessian (2, 2)); the value may be inf or NaN outside the
        domain (the line search then shortens the step).
    x0, lower, upper : arrays, shape (2,)
        The start (clipped to the box) and the bounds (lower = upper fixes a variable).
    tol : float
        Stop when every free variable's derivative is at most ``tol`` in magnitude.

    Returns
    -------
    x : array, shape (2,), or None
        The last point (converged or not: the caller checks it), None if ``fun`` is not finite at
        the start.
    """
    lo, hi = (float(lower[0]), float(lower[1])), (float(upper[0]), float(upper[1]))
    x = (_clip(float(x0[0]), lo[0], hi[0]), _clip(float(x0[1]), lo[1], hi[1]))
    f, grad_a, hess = fun(np.array(x))
    if not math.isfinite(f):
        return None
    grow = math.expm1(MAX_LOG_STEP)
    for _ in range(NEWTON_MAX_ITER):
        grad = (float(grad_a[0]), float(grad_a[1]))
        if not (math.isfinite(grad[0]) and math.isfinite(grad[1])):
            break
        free = (_free(x[0], grad[0], lo[0], hi[0]), _free(x[1], grad[1], lo[1], hi[1]))
        if all(abs(grad[i]) <= tol for i in (0, 1) if free[i]):
            break
        d = _newton_direction(grad, hess, free)
        t = min([1.0] + [max(x[i], 1.0) * grow / abs(d[i]) for i in (0, 1) if d[i] != 0])
        for _ in range(MAX_LINE_SEARCH):
            x_t = (_clip(x[0] + t * d[0], lo[0], hi[0]), _clip(x[1] + t * d[1], lo[1], hi[1]))
            f_t, grad_t, hess_t = fun(np.array(x_t))
            decrease = grad[0] * (x_t[0] - x[0]) + grad[1] * (x_t[1] - x[1])
            if math.isfinite(f_t) and f_t <= f + ARMIJO * decrease + ROUND_OFF * abs(f):
                break
            t *= 0.5
        else:
            break  # no decrease along d: at the optimum up to round-off
        if x_t == x:
            break
        x, f, grad_a, hess = x_t, f_t, grad_t, hess_t
    return np.array(x)


def _remember_last(
    fun: Callable[[np.ndarray], tuple[float, np.ndarray]],
) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
    """``fun`` with its last point and value kept: called again at the same point, it returns the
    kept value (copies, so that the caller may change them) instead of evaluating again."""
    memo: list = [None, None]

    def remembered(x: np.ndarray) -> tuple[float, np.ndarray]:
        key = np.asarray(x, dtype=float).tobytes()
        if memo[0] != key:
            memo[:] = key, fun(x)
        value, grad = memo[1]
        return value, np.array(grad, copy=True)

    return remembered


def _lbfgsb(
    fun: Callable[[np.ndarray], tuple[float, np.ndarray]], bounds: Bounds
) -> Callable[[np.ndarray], np.ndarray | None]:
    """x0 -> L-BFGS-B's minimiser of ``fun`` from x0 (None if ``fun`` is not finite at x0)."""
    fun = _remember_last(fun)  # L-BFGS-B starts by evaluating the start the check just evaluated

    def solve(x0: np.ndarray) -> np.ndarray | None:
        if not np.isfinite(fun(x0)[0]):
            return None
        res = minimize(
            fun, x0, jac=True, method="L-BFGS-B", bounds=list(bounds), options=LBFGS_OPTIONS
        )
        return np.asarray(res.x, dtype=float)

    return solve


def minimise_dual(
    fun: Callable[[np.ndarray], tuple[Any, ...]],
    starts: Sequence[np.ndarray | tuple[float, ...]],
    bounds: Bounds,
    accept: Callable[[np.ndarray], bool],
    *,
    newton: bool = False,
) -> tuple[np.ndarray | None, int, bool]:
    """Minimise a dual by L-BFGS-B (or :func:`box_newton`) from each start in turn until
    ``accept(x)`` holds.

    Parameters
    ----------
    fun : callable
        x -> (value, gradient), or with ``newton`` (value, gradient, Hessian); the value may be
        ``inf`` outside the domain.
    starts : sequence of arrays
    bounds : sequence of (low, high)
    accept : callable
        The caller's check of the result (the bounds it must satisfy).
    newton : bool
        Minimise by :func:`box_newton` (``fun`` gives the Hessian) instead of L-BFGS-B.

    Returns
    -------
    x : array or None
        The first accepted solution, else the last finite one tried (None if none was).
    tries : int
        Starting points used.
    ok : bool
        Whether ``x`` was accepted.
    """
    lower, upper = _limits(bounds)
    solve: Callable[[np.ndarray], np.ndarray | None]
    if newton:
        solve = functools.partial(box_newton, fun, lower=lower, upper=upper)
    else:
        solve = _lbfgsb(fun, bounds)
    last = None
    for tries, x0 in enumerate(starts, 1):
        x = solve(np.clip(np.asarray(x0, dtype=float), lower, upper))
        if x is None or not np.all(np.isfinite(x)):
            continue
        last = x
        if accept(x):
            return x, tries, True
    return last, len(starts), False
