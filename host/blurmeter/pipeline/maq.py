"""MAQ — the adaptive row filter and the quantification (spec §1.7, §1.8, D1, D3, D10).

The filter compares moving means of the filled slope-std sequence. σ is
quantised to ``compare_decimals`` and the moving sums are done on the
corresponding integers, so ``m_f > m_s`` and ``σ > m_s`` are decided exactly
(cross-multiplied), identically in the fast path and the oracle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._movmean import movsum_int
from ._numeric import matlab_round, quantize_inplace
from ._peaks import peak_mask

__all__ = ["slope_sigma", "lower_peaks", "fill_sigma", "trend_windows", "FilterOutput",
           "adaptive_filter", "quantify"]


def slope_sigma(s: np.ndarray, decimals: int = 10) -> np.ndarray:
    """Sample std (ddof 1, NaN ignored) of every slope row; NaN when < 2 finite samples.

    Two passes (mean, then squared deviations), each summed left to right
    (``cumsum``): a one-pass ``sum(s^2) - (sum s)^2 / n`` cancels on rows whose
    slopes are nearly constant (a ramp) and leaves errors far above the
    quantisation grid, and a pairwise sum rounds differently from the compiled
    kernel, which sums left to right too. NaN slopes count as absent.
    """
    m, n = s.shape
    if n == 0:
        return np.full(m, np.nan)
    finite = np.isfinite(s)
    if finite.all():
        count = np.full(m, float(n))
        dev = s - (np.cumsum(s, axis=1)[:, -1] / n)[:, None]
    else:
        count = finite.sum(axis=1).astype(np.float64)
        safe = np.where(finite, s, 0.0)          # adding 0.0 leaves a sum's bits alone
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.cumsum(safe, axis=1)[:, -1] / count
        dev = np.where(finite, s - mean[:, None], 0.0)
    np.multiply(dev, dev, out=dev)
    ss = np.cumsum(dev, axis=1)[:, -1]
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma = np.sqrt(ss / (count - 1.0))
    sigma[count < 2] = np.nan
    return quantize_inplace(sigma, decimals)


def lower_peaks(sigma: np.ndarray) -> np.ndarray:
    """0-based row indices of the lower peaks of σ (``findpeaks(-σ)``), NaN rows skipped.

    Strict local minima in MATLAB ``findpeaks`` semantics (flat minima report
    their first row, the first and last finite rows are never lower peaks).
    Degenerate (NaN) rows are left out of the sequence before the search.
    """
    rows = np.flatnonzero(np.isfinite(sigma))
    if rows.size < 3:
        return np.zeros(0, dtype=np.int64)
    mask = peak_mask(-sigma[rows][None, :])[0]
    return rows[mask]


def fill_sigma(sigma: np.ndarray, peaks: np.ndarray, rule: str = "forward") -> np.ndarray:
    """Replace σ by the σ of a lower peak (D10).

    ``"forward"`` (script): the last lower peak at or before the row; rows
    before the first lower peak take the first one. ``"nearest"`` (paper):
    the nearest lower peak, ties going to the left one.
    """
    m = sigma.shape[0]
    if peaks.size == 0:
        return np.full(m, np.nan)
    k = np.arange(m)
    left = np.searchsorted(peaks, k, side="right") - 1   # last peak <= k, -1 if none
    if rule == "forward":
        choice = np.maximum(left, 0)
    elif rule == "nearest":
        right = np.minimum(left + 1, peaks.size - 1)      # first peak > k (or the last)
        lval = peaks[np.maximum(left, 0)]
        use_right = (left < 0) | ((peaks[right] - k) < (k - lval))
        choice = np.where(use_right, right, np.maximum(left, 0))
    else:
        raise ValueError(f"unknown fill rule {rule!r}")
    return sigma[peaks[choice]]


def trend_windows(n_cols: int, options) -> tuple[int, int]:
    """Slow and fast movmean windows (D3), in rows, at least 1.

    ``"percent-of-columns"``: ``round(pct/100 * n_cols)`` (script: 401 and 100
    for 401 columns); ``"pixels"``: ``round(value)``.
    """
    def size(value: float) -> int:
        if options.trend_window_unit == "percent-of-columns":
            value = value / 100.0 * n_cols
        return max(1, int(matlab_round(value)))

    return size(options.slow_window), size(options.fast_window)


@dataclass
class FilterOutput:
    """Adaptive-filter outputs (per row unless noted).

    ``sigma_filled``, ``trend_slow``, ``trend_fast``: NaN when the filter did not
    run. ``reject_fast``: ``m_f > m_s``; ``reject_sigma``: ``m_f <= m_s`` and
    ``σ > m_s``; ``reject_all``: every row rejected because σ had no lower peak
    (``empty_lower_peaks="reject-all"``). ``lower_peaks``: 0-based row indices.
    """

    sigma: np.ndarray
    sigma_filled: np.ndarray
    trend_slow: np.ndarray
    trend_fast: np.ndarray
    reject_fast: np.ndarray
    reject_sigma: np.ndarray
    reject_all: bool
    lower_peaks: np.ndarray
    windows: tuple[int, int]


def adaptive_filter(sigma: np.ndarray, n_cols: int, options) -> FilterOutput:
    """Decide which rows the MAQ adaptive filter rejects (spec §1.7).

    A row is kept iff ``m_f <= m_s`` and ``σ <= m_s``; a comparison with NaN keeps
    the row. With no lower peak the filter is skipped (``"keep-all"``) or
    rejects every row (``"reject-all"``).
    """
    m = sigma.shape[0]
    windows = trend_windows(n_cols, options)
    nan = np.full(m, np.nan)
    none = np.zeros(m, dtype=bool)
    peaks = lower_peaks(sigma) if options.adaptive_filter else np.zeros(0, dtype=np.int64)
    if not options.adaptive_filter or peaks.size == 0:
        reject_all = options.adaptive_filter and options.empty_lower_peaks == "reject-all"
        return FilterOutput(sigma, nan, nan.copy(), nan.copy(), none, none.copy(), reject_all,
                            peaks, windows)
    filled = fill_sigma(sigma, peaks, options.sigma_fill)
    scale = 10.0 ** options.compare_decimals
    finite = np.isfinite(sigma)
    # Cross-multiplied sums reach max(σ)·10^d·M²; beyond int64 use Python integers.
    big = float(np.nanmax(np.abs(sigma))) * scale * m * m >= 2.0 ** 62
    dtype = object if big else np.int64
    filled_int = np.rint(filled * scale).astype(np.int64).astype(dtype)
    slow_sum, slow_n = movsum_int(filled_int, windows[0])
    fast_sum, fast_n = movsum_int(filled_int, windows[1])
    reject_fast = np.asarray(fast_sum * slow_n > slow_sum * fast_n, dtype=bool)
    sigma_int = np.rint(np.where(finite, sigma, 0.0) * scale).astype(np.int64).astype(dtype)
    reject_sigma = ~reject_fast & finite & np.asarray(sigma_int * slow_n > slow_sum, dtype=bool)
    slow = np.array([float(a) / float(b) for a, b in zip(slow_sum, slow_n)]) if big else slow_sum / slow_n
    fast = np.array([float(a) / float(b) for a, b in zip(fast_sum, fast_n)]) if big else fast_sum / fast_n
    return FilterOutput(sigma, filled, slow / scale, fast / scale,
                        reject_fast, reject_sigma, False, peaks, windows)


def quantify(j_hat: np.ndarray, p: np.ndarray, p_bar: np.ndarray,
             theta: float = 60.0) -> tuple[np.ndarray, np.ndarray]:
    """MAQ per row: ``q = ĵ - c`` with ``c`` the candidate of {p, p̄} nearer to ĵ.

    Ties go to ``p``; a NaN candidate is never chosen; ``|q| > θ`` becomes NaN
    (``|q| = θ`` is kept). ``ĵ`` is 1-based and the lags are used as column
    positions, exactly as the script does (spec §1.8).

    Returns
    -------
    q : ndarray
        MAQ per row in px (NaN = none).
    over_theta : ndarray of bool
        Rows lost only to the θ test.
    """
    with np.errstate(invalid="ignore"):
        dp = np.abs(p - j_hat)
        db = np.abs(p_bar - j_hat)
        use_p = np.isfinite(dp) & ~(db < dp)
        c = np.where(use_p, p, p_bar)
        q = j_hat - c
        over = np.abs(q) > theta
    q = np.where(over, np.nan, q)
    return q, over
