"""Bootstrap confidence intervals of the mean over trials (rliable-style bands), vectorised.

>>> import numpy as np
>>> values = np.random.default_rng(0).normal(size=(20, 5))          # 20 trials, 5 iterations
>>> mean, low, high = bootstrap_mean(values, np.random.default_rng(1))
>>> bool(np.all((low <= mean) & (mean <= high)))
True
"""

from __future__ import annotations

import warnings

import numpy as np

from .._validation import check_rng

__all__ = ["bootstrap_mean"]


def bootstrap_mean(
    values: np.ndarray,
    rng: np.random.Generator,
    *,
    n_boot: int = 2000,
    level: float = 0.95,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over trials and its percentile-bootstrap confidence interval.

    Parameters
    ----------
    values : array, shape (n_trials, ...)
        One row per trial (e.g. a learning curve per row). NaN entries are ignored.
    rng : numpy.random.Generator
        Drives the resampling of trials.
    n_boot : int
        Bootstrap resamples.
    level : float
        Coverage of the interval, in (0, 1).

    Returns
    -------
    mean, low, high : arrays, shape values.shape[1:]
        The sample mean and the interval's bounds. With one trial the interval is the point.
    """
    values = np.asarray(values, dtype=float)
    if values.ndim < 1 or values.shape[0] < 1:
        raise ValueError(
            f"values must have shape (n_trials, ...) with n_trials ≥ 1, got {values.shape}"
        )
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if int(n_boot) != n_boot or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer, got {n_boot}")
    rng = check_rng(rng)
    n = values.shape[0]
    idx = rng.integers(0, n, size=(int(n_boot), n))
    with warnings.catch_warnings():  # all-NaN columns give NaN, which is the right answer
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(values, axis=0)
        means = np.nanmean(values[idx], axis=1)  # (n_boot, ...)
        tail = 100 * (1 - level) / 2
        low, high = np.nanpercentile(means, [tail, 100 - tail], axis=0)
    # the percentile interval of a skewed statistic can miss the point estimate by rounding only
    return mean, np.minimum(low, mean), np.maximum(high, mean)
