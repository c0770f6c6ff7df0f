"""The dual solvers of every learner, with one set of named tolerances
(docs/algorithms.md §2.5, §3.2, §5.1).

Every dual here is convex and smooth where it is finite, and the learners check the bounds it
promises on the result itself:

* the reduced sub-policy dual of LaDiPS (ω*(η) in closed form, its slope ξ − KL(η, ω*(η))
  increasing in η) by :func:`increasing_root`, Newton in log η safeguarded by bisection;
* the gating dual of LaDiPS, the HiREPS dual and the sub-policy dual's fallback by L-BFGS-B on their
  analytic gradients (:func:`minimise_dual`), from the starting points in order until ``accept`` —
  the caller's check of the bounds on the result — holds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy.optimize import minimize

__all__ = [
    "DUAL_STARTS",
    "ETA_MAX",
    "GRADIENT_TOL",
    "LBFGS_OPTIONS",
    "RELATIVE_GRADIENT_TOL",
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
    start), clipped to [low, high], 0 < low < high.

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


def minimise_dual(
    fun: Callable[[np.ndarray], tuple[float, np.ndarray]],
    starts: Sequence[np.ndarray | tuple[float, ...]],
    bounds: Bounds,
    accept: Callable[[np.ndarray], bool],
) -> tuple[np.ndarray | None, int, bool]:
    """Minimise a dual by L-BFGS-B from each start in turn until ``accept(x)`` holds.

    Parameters
    ----------
    fun : callable
        x -> (value, gradient); the value may be ``inf`` outside the domain.
    starts : sequence of arrays
    bounds : sequence of (low, high)
    accept : callable
        The caller's check of the result (the bounds it must satisfy).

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
    fun = _remember_last(fun)  # L-BFGS-B starts by evaluating the start the check just evaluated
    last = None
    for tries, x0 in enumerate(starts, 1):
        x0 = np.clip(np.asarray(x0, dtype=float), lower, upper)
        if not np.isfinite(fun(x0)[0]):
            continue
        res = minimize(
            fun, x0, jac=True, method="L-BFGS-B", bounds=list(bounds), options=LBFGS_OPTIONS
        )
        x = np.asarray(res.x, dtype=float)
        if not np.all(np.isfinite(x)):
            continue
        last = x
        if accept(x):
            return x, tries, True
    return last, len(starts), False
