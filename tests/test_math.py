"""The hot-path kernels against scipy's reference implementations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from ladips._math import log_responsibility, log_softmax, logsumexp


@pytest.mark.parametrize("axis", [None, 0, 1])
@pytest.mark.parametrize("keepdims", [False, True])
def test_logsumexp_matches_scipy(axis, keepdims):
    a = np.random.default_rng(0).standard_normal((6, 4)) * 300
    a[2, :] = -np.inf
    a[3, 1] = -np.inf
    with np.errstate(divide="ignore"):
        ref = special.logsumexp(a, axis=axis, keepdims=keepdims)
    np.testing.assert_allclose(logsumexp(a, axis=axis, keepdims=keepdims), ref, rtol=1e-14)


def test_log_softmax_matches_scipy():
    a = np.random.default_rng(1).standard_normal((5, 3)) * 1e3
    np.testing.assert_allclose(log_softmax(a, axis=1), special.log_softmax(a, axis=1), atol=1e-12)


@pytest.mark.parametrize("order", ["C", "F"])
def test_log_responsibility_matches_scipy(order):
    a = np.random.default_rng(2).standard_normal((300, 7)) * 300
    a[2, :] = -np.inf  # no component: responsibility 0 (log −inf)
    a[3, 1] = a[4, 5] = -np.inf  # outside one component's group
    a = np.asarray(a, order=order)
    for j in range(7):
        got = log_responsibility(a, j)
        with np.errstate(divide="ignore", invalid="ignore"):
            ref = a[:, j] - special.logsumexp(a, axis=1)
        ref[2] = -np.inf
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-12)
        assert np.array_equal(np.isneginf(got), np.isneginf(ref))
