"""The KL- and entropy-bounded categorical step (learners/categorical.py, docs/algorithms.md §11.5)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ladips.learners.categorical import categorical_step

TOL = 1e-3


@given(seed=st.integers(0, 2**31 - 1), K=st.integers(2, 6), bonus=st.sampled_from([0.0, 1.0]))
def test_categorical_step_respects_its_bounds_and_improves(seed, K, bonus):
    rng = np.random.default_rng(seed)
    log_q = np.log(rng.dirichlet(np.ones(K)))
    r = 3.0 * rng.standard_normal(K)
    q = np.exp(log_q)
    h_q = -(q @ log_q)
    log_p = categorical_step(
        log_q, r, kl_bound=0.01, entropy_bound=0.99 * h_q, bonus=bonus, tol=TOL
    )
    assert log_p is not None
    p = np.exp(log_p)
    assert p.sum() == pytest.approx(1.0)
    assert p @ (log_p - log_q) <= 0.01 * (1 + TOL)
    assert -(p @ log_p) >= 0.99 * h_q - TOL
    assert p @ r - bonus * (p @ log_p) >= q @ r - bonus * (q @ log_q) - 1e-9


def test_an_entropy_bound_above_log_k_has_no_solution():
    log_q = np.log(np.full(3, 1 / 3))
    out = categorical_step(
        log_q, np.array([1.0, 0.0, -1.0]), kl_bound=0.01, entropy_bound=2.0, bonus=0.0, tol=TOL
    )
    assert out is None


def test_a_loose_kl_bound_moves_the_weights_toward_the_best_component():
    log_q = np.log(np.full(3, 1 / 3))
    log_p = categorical_step(
        log_q, np.array([1.0, 0.0, -1.0]), kl_bound=0.5, entropy_bound=0.0, bonus=0.0, tol=TOL
    )
    assert log_p is not None
    p = np.exp(log_p)
    assert p[0] > p[1] > p[2]
    assert p @ (log_p - log_q) == pytest.approx(0.5, rel=1e-2)


@pytest.mark.parametrize("scale", [1e-30, 1e-6, 1e6, 1e20, 1e60])
def test_the_step_is_the_same_at_any_reward_scale(scale):
    """max Σ π r + b H has the same maximiser for (s r + a, s b): the step on rewards of any
    magnitude (with the bonus in the same units) moves the weights as on unit-scale rewards."""
    rng = np.random.default_rng(3)
    log_q = np.log(rng.dirichlet(np.ones(5)))
    r = rng.standard_normal(5)
    h_q = -(np.exp(log_q) @ log_q)
    kwargs = dict(kl_bound=0.01, entropy_bound=0.99 * h_q, tol=TOL)
    unit = categorical_step(log_q, r, bonus=0.3, **kwargs)
    scaled = categorical_step(log_q, scale * r - 7.0 * scale, bonus=0.3 * scale, **kwargs)
    assert unit is not None and scaled is not None
    np.testing.assert_allclose(scaled, unit, rtol=1e-6, atol=1e-9)
    assert np.exp(unit) @ (unit - log_q) == pytest.approx(0.01, rel=1e-2)  # the bound is active
