"""The hot-path kernels against scipy's reference implementations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from ladips._math import log_softmax, logsumexp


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
