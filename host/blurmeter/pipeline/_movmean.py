"""MATLAB ``movmean`` window rules, on exact integer sums."""

from __future__ import annotations

import numpy as np


def window_bounds(length: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Inclusive 0-based [lo, hi] of each window: odd k centred; even k has k/2 before and
    k/2-1 after; truncated ("shrink") at both ends."""
    before = k // 2 if k % 2 == 0 else (k - 1) // 2
    after = k // 2 - 1 if k % 2 == 0 else (k - 1) // 2
    i = np.arange(length)
    return np.maximum(i - before, 0), np.minimum(i + after, length - 1)


def movsum_int(values: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Windowed sums of an integer vector (int64, or object for Python ints) and the counts (exact)."""
    lo, hi = window_bounds(values.shape[0], k)
    cs = np.concatenate([np.zeros(1, dtype=values.dtype), np.cumsum(values, dtype=values.dtype)])
    return cs[hi + 1] - cs[lo], (hi - lo + 1).astype(np.int64)


def movmean(values: np.ndarray, k: int) -> np.ndarray:
    """Float moving mean with MATLAB's window rules (for display and general use)."""
    values = np.asarray(values, dtype=np.float64)
    lo, hi = window_bounds(values.shape[0], k)
    cs = np.concatenate([[0.0], np.cumsum(values)])
    return (cs[hi + 1] - cs[lo]) / (hi - lo + 1)
