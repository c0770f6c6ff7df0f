"""Feature maps: order and values of φ(x) = (1, x, upper triangle of x xᵀ) and ψ(x) = (x, 1)."""

from __future__ import annotations

import numpy as np
import pytest

from ladips import linear_features, quadratic_features
from ladips.policy import n_quadratic_features


def test_quadratic_features_order():
    x = np.array([[2.0, 3.0, 5.0]])
    expected = [1, 2, 3, 5, 4, 6, 10, 9, 15, 25]
    np.testing.assert_array_equal(quadratic_features(x)[0], expected)
    assert n_quadratic_features(3) == 10


def test_context_free_and_linear():
    assert quadratic_features(np.zeros((4, 0))).shape == (4, 1)
    np.testing.assert_array_equal(linear_features(np.array([[2.0, 3.0]])), [[2.0, 3.0, 1.0]])


def test_rejects_1d():
    with pytest.raises(ValueError, match="contexts must be a 2-D array"):
        quadratic_features(np.zeros(3))


@pytest.mark.parametrize(("n", "d"), [(1, 0), (7, 1), (9, 2), (40, 5), (500, 16), (1000, 12)])
def test_weighted_quadratic_gram_equals_the_product_of_the_features(n, d):
    from ladips.policy.features import weighted_quadratic_gram

    rng = np.random.default_rng(d)
    x, y, w = rng.standard_normal((n, d)), rng.standard_normal(n), rng.random(n)
    phi = quadratic_features(x)
    gram, rhs = weighted_quadratic_gram(x, w, y)
    expected = phi.T @ (w[:, None] * phi)
    assert gram.shape == expected.shape and gram.flags.f_contiguous
    np.testing.assert_array_equal(gram, gram.T)
    np.testing.assert_allclose(gram, expected, rtol=0, atol=1e-13 * np.abs(expected).max())
    np.testing.assert_allclose(rhs, phi.T @ (w * y), rtol=0, atol=1e-13 * np.abs(phi).max() ** 2)


def test_weighted_quadratic_gram_sums_each_distinct_moment_once():
    from math import comb

    from ladips.policy.features import _moment_plan

    for d in (1, 3, 16):
        plan, index, size = _moment_plan(d)
        assert size == comb(d + 4, 4)
        rows = d + d * (d + 1) // 2  # w z_a and w z_a z_b, each summed against pairs once
        assert sorted(set(plan[:, 0]) | set(plan[:, 1])) == list(range(rows))
        assert np.all(plan[:, 5] >= plan[:, 4])  # a pair's second row starts no earlier
        assert np.array_equal(np.unique(index), np.arange(size))  # every moment fills an entry


def test_weighted_quadratic_gram_keeps_a_nan_sample_visible():
    from ladips.policy.features import weighted_quadratic_gram

    x = np.ones((50, 4))
    x[7, 2] = np.nan
    gram, _ = weighted_quadratic_gram(x, np.full(50, 0.02), np.ones(50))
    assert np.isnan(gram[0, 3]) and np.isfinite(gram[0, 1])


def test_weighted_quadratic_gram_of_standardised_inputs():
    from ladips.policy.features import weighted_quadratic_gram

    rng = np.random.default_rng(8)
    x, y, w = 3.0 * rng.standard_normal((300, 6)) + 5.0, rng.standard_normal(300), rng.random(300)
    center, scale = x.mean(axis=0), x.std(axis=0)
    z = (x - center) / scale
    gram, rhs = weighted_quadratic_gram(x, w, y, center=center, scale=scale)
    phi = quadratic_features(z)
    expected = phi.T @ (w[:, None] * phi)
    np.testing.assert_allclose(gram, expected, rtol=0, atol=1e-13 * np.abs(expected).max())
    np.testing.assert_allclose(rhs, phi.T @ (w * y), rtol=0, atol=1e-12)
