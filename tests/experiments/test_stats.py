import numpy as np
import pytest

from ladips.experiments import bootstrap_ci
from ladips.experiments.stats import interquartile_mean


def test_band_covers_the_mean_and_shrinks_with_more_trials():
    rng = np.random.default_rng(0)
    widths = []
    for n in (5, 20, 80):
        values = rng.normal(1.0, 2.0, size=(n, 30))
        mean, low, high = bootstrap_ci(values, np.random.default_rng(1))
        np.testing.assert_array_equal(mean, values.mean(axis=0))
        assert np.all(low <= mean) and np.all(mean <= high)
        widths.append(np.mean(high - low))
    assert widths[0] > widths[1] > widths[2]
    # ≈ 2 · 1.96 σ/√n for n = 80
    assert widths[2] == pytest.approx(2 * 1.96 * 2.0 / np.sqrt(80), rel=0.25)


def test_coverage_of_the_true_mean_is_near_95_percent():
    rng = np.random.default_rng(2)
    values = rng.normal(0.0, 1.0, size=(20, 1000))  # 20 trials × 1000 independent experiments
    _, low, high = bootstrap_ci(values, np.random.default_rng(3), n_boot=500)
    coverage = np.mean((low <= 0.0) & (high >= 0.0))
    assert 0.88 <= coverage <= 0.98  # percentile bootstrap with 20 trials: a little under 95%


def test_single_trial_nan_and_reproducibility():
    mean, low, high = bootstrap_ci(np.array([[1.0, 2.0]]), np.random.default_rng(0))
    np.testing.assert_array_equal([mean, low, high], [[1, 2]] * 3)
    values = np.array([[1.0, np.nan], [3.0, np.nan], [2.0, np.nan]])
    mean, low, high = bootstrap_ci(values, np.random.default_rng(0))
    assert mean[0] == 2.0 and np.isnan(mean[1]) and np.isnan(high[1])
    a = bootstrap_ci(values[:, :1], np.random.default_rng(5))
    b = bootstrap_ci(values[:, :1], np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"level": 1.0}, "level"), ({"n_boot": 0}, "n_boot"), ({"values": np.zeros(0)}, "values")],
)
def test_bad_arguments(kwargs, message):
    args = {"values": np.zeros((3, 2)), "rng": np.random.default_rng(0), **kwargs}
    with pytest.raises(ValueError, match=message):
        bootstrap_ci(**args)


def test_interquartile_mean_ignores_a_few_stalled_trials():
    values = np.zeros((20, 3))
    values[:2] = -1e3  # two stalled trials
    estimate, low, high = bootstrap_ci(values, np.random.default_rng(0), statistic="iqm")
    np.testing.assert_array_equal(estimate, 0.0)
    assert np.all(low == 0.0) and np.all(high == 0.0)
    mean, mean_low, _ = bootstrap_ci(values, np.random.default_rng(0))
    assert np.all(mean == -100.0) and np.all(mean_low < -100.0)
    np.testing.assert_allclose(interquartile_mean(np.arange(8.0)[:, None])[0], 3.5)
    with pytest.raises(ValueError, match="statistic must be one of"):
        bootstrap_ci(values, np.random.default_rng(0), statistic="median")


def test_interquartile_mean_equals_scipys_trimmed_mean():
    from scipy.stats import trim_mean

    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 4, 7, 20):
        x = rng.standard_normal((n, 3))
        np.testing.assert_allclose(interquartile_mean(x), trim_mean(x, 0.25, axis=0))
    x = rng.standard_normal((9, 2))
    x[[0, 4], 1] = np.nan
    np.testing.assert_allclose(
        interquartile_mean(x)[1], trim_mean(x[np.isfinite(x[:, 1]), 1], 0.25)
    )
