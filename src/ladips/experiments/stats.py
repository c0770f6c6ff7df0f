"""Bootstrap confidence intervals over trials (rliable-style bands), vectorised.

Two statistics: the mean, and the interquartile mean (IQM: the mean of the middle 50% of the trials,
rliable's recommended aggregate), which a few stalled trials cannot dominate.

>>> import numpy as np
>>> values = np.random.default_rng(0).normal(size=(20, 5))          # 20 trials, 5 iterations
>>> mean, low, high = bootstrap_ci(values, np.random.default_rng(1))
>>> bool(np.all((low <= mean) & (mean <= high)))
True
"""

from __future__ import annotations

import warnings

import numpy as np

from .._validation import check_rng

__all__ = ["STATISTICS", "bootstrap_ci", "interquartile_mean"]

STATISTICS = ("mean", "iqm")


def interquartile_mean(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """Interquartile mean along ``axis``: the mean after trimming ⌊m/4⌋ entries from each end of the
    m finite ones (``scipy.stats.trim_mean(x, 0.25)`` on the finite entries; NaN ignored)."""
    values = np.moveaxis(np.asarray(values, dtype=float), axis, 0)
    ordered = np.sort(values, axis=0)  # NaN sorts last
    m = np.sum(np.isfinite(values), axis=0)
    k = m // 4
    rank = np.arange(values.shape[0]).reshape((-1,) + (1,) * (values.ndim - 1))
    keep = (rank >= k) & (rank < m - k)
    with np.errstate(invalid="ignore"):  # a column without finite entries gives NaN
        return np.where(keep, ordered, 0.0).sum(axis=0) / np.sum(keep, axis=0)


def bootstrap_ci(
    values: np.ndarray,
    rng: np.random.Generator,
    *,
    statistic: str = "mean",
    n_boot: int = 2000,
    level: float = 0.95,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A statistic over trials and its percentile-bootstrap confidence interval.

    Parameters
    ----------
    values : array, shape (n_trials, ...)
        One row per trial (e.g. a learning curve per row). NaN entries are ignored.
    rng : numpy.random.Generator
        Drives the resampling of trials.
    statistic : {"mean", "iqm"}
        The mean, or the interquartile mean over trials.
    n_boot : int
        Bootstrap resamples.
    level : float
        Coverage of the interval, in (0, 1).

    Returns
    -------
    estimate, low, high : arrays, shape values.shape[1:]
        The statistic of the trials and the interval's bounds. With one trial the interval is the
        point.
    """
    values = np.asarray(values, dtype=float)
    if values.ndim < 1 or values.shape[0] < 1:
        raise ValueError(
            f"values must have shape (n_trials, ...) with n_trials ≥ 1, got {values.shape}"
        )
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if statistic not in STATISTICS:
        raise ValueError(f"statistic must be one of {', '.join(STATISTICS)}, got {statistic!r}")
    if int(n_boot) != n_boot or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer, got {n_boot}")
    rng = check_rng(rng)
    n = values.shape[0]
    idx = rng.integers(0, n, size=(int(n_boot), n))
    with warnings.catch_warnings():  # all-NaN columns give NaN, which is the right answer
        warnings.simplefilter("ignore", RuntimeWarning)
        reduce = np.nanmean if statistic == "mean" else interquartile_mean
        mean = reduce(values, axis=0)
        means = reduce(values[idx], axis=1)  # (n_boot, ...)
        tail = 100 * (1 - level) / 2
        low, high = np.nanpercentile(means, [tail, 100 - tail], axis=0)
    # the percentile interval of a skewed statistic can miss the point estimate by rounding only
    return mean, np.minimum(low, mean), np.maximum(high, mean)
