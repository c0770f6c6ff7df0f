"""The hot-path kernels against scipy's reference implementations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from ladips._math import (
    log_softmax,
    logsumexp,
    normalised_exp,
    responsibility_weights,
    symmetric_eigh,
)


@pytest.mark.parametrize("axis", [None, 0, 1])
@pytest.mark.parametrize("keepdims", [False, True])
def test_logsumexp_matches_scipy(axis, keepdims):
    a = np.random.default_rng(0).standard_normal((6, 4)) * 300
    a[2, :] = -np.inf
    a[3, 1] = -np.inf
    with np.errstate(divide="ignore"):
        ref = special.logsumexp(a, axis=axis, keepdims=keepdims)
    np.testing.assert_allclose(logsumexp(a, axis=axis, keepdims=keepdims), ref, rtol=1e-14)


@pytest.mark.parametrize("order", ["C", "F"])
@pytest.mark.parametrize("axis", [-1, 2])
def test_logsumexp_over_the_last_axis_matches_scipy(order, axis):
    a = np.random.default_rng(3).standard_normal((50, 20, 8)) * 300
    a[0, 0, :] = -np.inf
    a[1, 2, 3] = -np.inf
    a[2, 0, 5] = np.inf
    a[3, 1, :] = np.nan
    a[4, 4, 2] = np.nan
    a = np.asarray(a, order=order)
    with np.errstate(divide="ignore", invalid="ignore"):
        ref = special.logsumexp(a, axis=axis, keepdims=True)
    for keepdims in (False, True):
        got = logsumexp(a, axis=axis, keepdims=keepdims)
        np.testing.assert_allclose(got, ref if keepdims else ref[..., 0], rtol=1e-14)
    got = logsumexp(a, axis=axis)
    assert got[0, 0] == -np.inf and got[2, 0] == np.inf
    assert np.isnan(got[3, 1]) and np.isnan(got[4, 4]) and np.isfinite(got[1, 2])


def test_log_softmax_matches_scipy():
    a = np.random.default_rng(1).standard_normal((5, 3)) * 1e3
    np.testing.assert_allclose(log_softmax(a, axis=1), special.log_softmax(a, axis=1), atol=1e-12)


@pytest.mark.parametrize("order", ["C", "F"])
@pytest.mark.parametrize("power", [1.0, 0.5, 0.0])
def test_responsibility_weights_match_scipy(order, power):
    rng = np.random.default_rng(2)
    a = rng.standard_normal((300, 7)) * 300
    a[2, :] = -np.inf  # no component: responsibility 0
    a[3, 1] = a[4, 5] = -np.inf  # outside one component's group
    a = np.asarray(a, order=order)
    scale = rng.random(300)
    for j in range(7):
        got, total, ess = responsibility_weights(a, j, power, scale)
        with np.errstate(divide="ignore", invalid="ignore"):
            log_resp = a[:, j] - special.logsumexp(a, axis=1)
        log_resp[2] = -np.inf
        finite = np.isfinite(log_resp)
        ref = np.zeros(300)
        ref[finite] = np.exp(power * (log_resp[finite] - log_resp[finite].max())) * scale[finite]
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-300)
        assert np.array_equal(got == 0, ref == 0) and total == pytest.approx(ref.sum(), rel=1e-13)
        assert ess == pytest.approx(ref.sum() ** 2 / np.sum(ref**2), rel=1e-12)
    none, total, ess = responsibility_weights(np.full((4, 2), -np.inf), 0, 1.0, np.ones(4))
    assert total == 0.0 and ess == 0.0 and not none.any()


def _normalised_exp_numpy(logw):
    """normalised_exp along axis 0 the plain numpy way (the reference of the compiled columns)."""
    top = np.max(logw, axis=0, keepdims=True)
    w = np.exp(logw - np.where(np.isfinite(top), top, 0.0))
    total = np.sum(w, axis=0, keepdims=True)
    return np.where(total > 0, w / np.where(total > 0, total, 1.0), 1.0 / logw.shape[0])


@pytest.mark.parametrize("order", ["C", "F"])
def test_normalised_exp_columns_equal_numpy(order):
    a = np.random.default_rng(4).standard_normal((300, 8)) * 300
    a[:, 1] = -np.inf  # no weight anywhere: uniform
    a[:, 2] = -800.0  # all underflowing: still normalised
    a[5, 3] = np.nan  # a NaN: uniform, as numpy's max gives it
    a[7, 4] = np.inf  # +inf: NaN at it, as numpy gives it
    a[:3, 5] = -np.inf
    a = np.asarray(a, order=order)
    with np.errstate(invalid="ignore", over="ignore"):
        ref = _normalised_exp_numpy(a)
    got = normalised_exp(a)
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=0)
    assert np.array_equal(np.isnan(got), np.isnan(ref))
    finite = np.isfinite(got).all(axis=0)
    np.testing.assert_allclose(got[:, finite].sum(axis=0), 1.0, rtol=1e-13)
    np.testing.assert_allclose(normalised_exp(a[:, [0]].T, axis=1), ref[:, [0]].T, rtol=1e-13)


def test_symmetric_eigh_gives_numpys_numbers():
    rng = np.random.default_rng(5)
    for d in (1, 3, 15, 16):
        b = rng.standard_normal((d, d))
        a = b + b.T
        w, v = symmetric_eigh(a)
        w_ref, v_ref = np.linalg.eigh(a)
        np.testing.assert_array_equal(w, w_ref)
        np.testing.assert_array_equal(v, v_ref)
