"""The shared argument checks name the argument and the problem."""

import numpy as np
import pytest

from ladips._validation import check_array, check_count, check_positive, check_rng
from ladips.tasks import PlanarReaching, TableTennis


@pytest.mark.parametrize("value", [1, 3, 7.0, np.int64(2)])
def test_check_count_accepts_integers_from_one(value):
    out = check_count(value, "n")
    assert out == value and type(out) is int


@pytest.mark.parametrize(
    "value", [0, -2, 2.5, True, np.True_, float("nan"), float("inf"), "3", None]
)
def test_check_count_refuses_with_the_name(value):
    with pytest.raises(ValueError, match=r"^threads must be an integer ≥ 1, got"):
        check_count(value, "threads")


def test_check_positive_array_and_rng():
    assert check_positive(0, "x", allow_zero=True) == 0.0
    with pytest.raises(ValueError, match=r"^x must be finite and > 0"):
        check_positive(0, "x")
    with pytest.raises(ValueError, match=r"^a must have shape \(n, 2\)"):
        check_array(np.zeros(3), "a", (None, 2))
    with pytest.raises(ValueError, match=r"^a contains NaN or inf at index \(1,\)"):
        check_array([0.0, np.nan], "a")
    with pytest.raises(ValueError, match=r"^rng must be a numpy\.random\.Generator"):
        check_rng(0)


@pytest.mark.parametrize(
    ("task", "option"),
    [
        (PlanarReaching, {"threads": 0}),
        (PlanarReaching, {"substeps": 1.5}),
        (TableTennis, {"threads": True}),
    ],
)
def test_tasks_use_it(task, option):
    name = next(iter(option))
    with pytest.raises(ValueError, match=f"^{name} must be an integer ≥ 1"):
        task(**option)
