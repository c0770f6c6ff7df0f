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
