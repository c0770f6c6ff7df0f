"""Small numerical kernels used on hot paths (plain numpy; scipy's versions carry array-API overhead
that costs more than the arithmetic for the (500, 10) arrays of an update)."""

from __future__ import annotations

import numpy as np

__all__ = ["log_softmax", "logsumexp"]


def logsumexp(a: np.ndarray, axis: int | None = None, keepdims: bool = False) -> np.ndarray:
    """log Σ exp(a) along ``axis`` (all entries if None), stable for large and −inf entries (a row of all −inf gives −inf)."""
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):  # a slice of only −inf gives −inf
        out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    if keepdims:
        return out
    return np.squeeze(out) if axis is None else np.squeeze(out, axis=axis)


def log_softmax(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """a − logsumexp(a) along ``axis``."""
    return a - logsumexp(a, axis=axis, keepdims=True)
