r"""The KL- and entropy-bounded step on a categorical distribution (docs/algorithms.md §11.5).

SVSL's weight step on π(o); a piece that any learner of a categorical distribution can use.
"""

from __future__ import annotations

import numpy as np

from .._math import logsumexp
from ._dual import DUAL_STARTS, ETA_MAX, minimise_dual

__all__ = ["categorical_step"]


def _categorical(log_q: np.ndarray, r: np.ndarray, eta: float, tau: float) -> np.ndarray:
    a = (r + eta * log_q) / tau
    return a - logsumexp(a)


def categorical_step(
    log_q: np.ndarray,
    r: np.ndarray,
    *,
    kl_bound: float,
    entropy_bound: float,
    bonus: float,
    tol: float,
) -> np.ndarray | None:
    r"""max_π Σ π_o r_o + b H(π) s.t. KL(π ‖ q) ≤ ε, H(π) ≥ β′ (docs/algorithms.md §11.5).

    π ∝ q^{η/τ} exp(r/τ), τ = η + ω + b, with (η, ω) ≥ 0 the minimiser of the dual
    g = η ε − ω β′ + τ log Σ_o exp((r_o + η log q_o)/τ); ∂g/∂η = ε − KL, ∂g/∂ω = H − β′.
    The dual is solved on the standardised r_o (centred, divided by their standard deviation s,
    and b by s), which has the same maximiser, so that its box of η holds for any reward scale.

    Returns
    -------
    log π : array, shape (K,), or None if no start gives a π that meets both bounds.
    """
    spread = float(np.std(r))
    scale = spread if spread > 0 else 1.0
    r, bonus = (r - r.mean()) / scale, bonus / scale

    def measures(p: np.ndarray) -> tuple[np.ndarray, float, float]:
        log_p = _categorical(log_q, r, p[0], p[0] + p[1] + bonus)
        probs = np.exp(log_p)
        return log_p, float(probs @ (log_p - log_q)), float(-(probs @ log_p))

    def dual(p: np.ndarray) -> tuple[float, np.ndarray]:
        tau = p[0] + p[1] + bonus
        if not tau > 0:
            return np.inf, np.zeros(2)
        _, kl, entropy = measures(p)
        lz = float(logsumexp((r + p[0] * log_q) / tau))
        g = p[0] * kl_bound - p[1] * entropy_bound + tau * lz
        return g, np.array([kl_bound - kl, entropy - entropy_bound])

    def accept(p: np.ndarray) -> bool:
        _, kl, entropy = measures(p)
        return kl <= kl_bound * (1 + tol) and entropy >= entropy_bound - tol

    found, _, ok = minimise_dual(dual, DUAL_STARTS, [(1e-12, ETA_MAX), (0.0, ETA_MAX)], accept)
    return measures(found)[0] if ok and found is not None else None
