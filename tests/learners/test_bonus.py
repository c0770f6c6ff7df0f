"""The MORE step with a fixed entropy bonus and the covariance clipping (learners/bonus.py,
docs/algorithms.md §11.3–§11.4)."""

from __future__ import annotations

import numpy as np
import pytest

from ladips.learners.bonus import BonusProblem, clip_covariance, more_step
from ladips.learners.subpolicy import SubpolicyProblem


def test_more_step_with_an_entropy_bonus_maximises_reward_plus_bonus_entropy():
    # max E[−a θ²] + b H over N(m, s²): s² = b / (2a), m = 0 (no binding KL bound)
    rng = np.random.default_rng(0)
    a, b = 3.0, 0.6
    theta = rng.normal(0.3, 1.0, (400, 1))
    result = more_step(
        np.array([[0.3]]),
        np.eye(1),
        theta,
        -a * theta[:, 0] ** 2,
        np.ones((400, 1)),
        kl_bound=100.0,
        entropy_bound=-50.0,
        bonus=b,
        ridge=1e-10,
        tol=1e-3,
        warm=np.ones(2),
    )
    assert result is not None
    (mean, cov), (eta, _) = result
    assert cov[0, 0] == pytest.approx(b / (2 * a), rel=1e-6)
    assert mean[0, 0] == pytest.approx(0.0, abs=1e-6)
    assert eta < 1e-6


def test_the_bonus_floors_omega_and_the_problem_without_bonus_is_the_sub_policy_step():
    rng = np.random.default_rng(3)
    from ladips.learners.subpolicy import fit_quadratic_model

    z = rng.normal(size=(60, 3))
    model = fit_quadratic_model(z, -np.sum(z**2, axis=1), np.full(60, 1 / 60), 1e-10)
    A, L = np.zeros((2, 2)), np.eye(2)
    psi = np.concatenate([z[:, 2:], np.ones((60, 1))], axis=1)
    base = SubpolicyProblem.build(A, L, model, psi.T @ psi / 60, 0.1, -10.0)
    plain = BonusProblem(**vars(base))
    floored = BonusProblem(**vars(base), bonus=7.0)
    logdet = 0.0
    for eta in (0.1, 1.0, 10.0):
        assert plain.omega_star(logdet, eta) == base.omega_star(logdet, eta)
        assert floored.omega_star(logdet, eta) >= 7.0


def test_clipping_happens_only_inside_both_bounds():
    mean, old = np.zeros(2), (np.zeros(2), np.eye(2), 0.0)
    wide = np.diag([1.0, 1.2])
    kept, clipped = clip_covariance(
        mean, wide, old, std_range=(0.5, 2.0), kl_bound=1.0, entropy_bound=-10.0, tol=1e-3
    )
    assert not clipped and kept is wide
    narrow = np.diag([1.0, 0.9])
    out, clipped = clip_covariance(
        mean, narrow, old, std_range=(0.0001, 0.9), kl_bound=1.0, entropy_bound=-10.0, tol=1e-3
    )
    assert clipped
    np.testing.assert_allclose(np.linalg.eigvalsh(out), [0.81, 0.81])
    # the clipped covariance breaks the entropy bound: the step's own is kept
    h = 0.5 * (np.linalg.slogdet(narrow)[1] + 2 * (np.log(2 * np.pi) + 1))
    out, clipped = clip_covariance(
        mean, narrow, old, std_range=(0.0001, 0.9), kl_bound=1.0, entropy_bound=h, tol=1e-6
    )
    assert not clipped and out is narrow
    # … or the KL bound
    out, clipped = clip_covariance(
        mean, narrow, old, std_range=(0.0001, 0.5), kl_bound=0.01, entropy_bound=-10, tol=1e-6
    )
    assert not clipped and out is narrow
