"""MAPE — Movement Artifact Position Estimation (spec §1.5, D6–D9, D13).

Per normalised row: autocorrelation ``r`` (2N-1 lags), prominence threshold
``rho``, MATLAB ``findpeaks`` with prominence ``>= rho``, the second peak of
the stable descending sort (a signed lag ``p``) and its complement ``p̄``.

Speed: the autocorrelation comes from one real FFT of all rows. Because
``r`` is symmetric, only lags ``0..N-1`` are kept (the half ACF ``h``); the
FFT result is symmetrised explicitly (``h[l] = (a[l] + a[-l]) / 2``) and then
quantised (``_numeric.quantize``) so that the mirror peaks ``±d`` tie exactly,
as they do in the direct O(N²) sums of the oracle. When ``r[0] = 1`` is the
unique maximum of a row, a positive-lag peak's MATLAB prominence depends on
lags ``0..N-1`` only, so peaks and prominences are searched on ``h``; any
other row (and the paper's prominence definition) uses the full ``r``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft

from ._numeric import quantize
from ._peaks import joined_rows, peak_mask, prominence_at, prominence_matlab, prominence_paper

__all__ = ["autocorrelation_half", "full_from_half", "prominence_threshold", "second_peak",
           "apply_tie_rule", "tie_signs", "complement", "MapeOutput", "mape"]


def autocorrelation_half(x: np.ndarray, normalization: str = "global",
                         decimals: int = 10) -> np.ndarray:
    """Normalised autocorrelation of every row at lags ``0..N-1``.

    Parameters
    ----------
    x : ndarray, shape (M, N)
        Normalised rows (NaN rows give NaN).
    normalization : {"global", "per-lag"}
        ``"global"``: ``r[l] = a[l] / a[0]`` with ``a[l] = sum_n x[n+l] x[n]``
        (MATLAB ``xcorr(x, 'coeff')``). ``"per-lag"``: ``r[l] = a[l] /
        sqrt(sum_overlap x[n+l]^2 * sum_overlap x[n]^2)`` (paper text, D6).
    decimals : int
        Quantisation of the result (see module docstring).

    Returns
    -------
    ndarray, shape (M, N)
        ``h[:, l] = r[l] = r[-l]``. 0/0 gives NaN.
    """
    x = np.asarray(x, dtype=np.float64)
    m, n = x.shape
    size = scipy.fft.next_fast_len(2 * n - 1, real=True)
    spec = scipy.fft.rfft(x, n=size, axis=1)
    a = scipy.fft.irfft(spec.real ** 2 + spec.imag ** 2, n=size, axis=1)
    h = np.empty((m, n))
    h[:, 0] = a[:, 0]
    # Circular index size-l holds lag -l: averaging makes the mirror lags bit-equal.
    np.add(a[:, 1:n], a[:, size - 1:size - n:-1], out=h[:, 1:])
    h[:, 1:] *= 0.5
    with np.errstate(invalid="ignore", divide="ignore"):
        if normalization == "global":
            r = h
            r /= h[:, :1].copy()
        elif normalization == "per-lag":
            sq = np.cumsum(x * x, axis=1)
            total = sq[:, -1:]
            head = sq[:, ::-1]                                   # sum of x[0..N-1-l]^2
            tail = np.concatenate([total, total - sq[:, :-1]], axis=1)  # sum of x[l..N-1]^2
            r = h / np.sqrt(head * tail)
        else:
            raise ValueError(f"unknown ACF normalisation {normalization!r}")
    return quantize(r, decimals)


def full_from_half(h: np.ndarray) -> np.ndarray:
    """The full ``2N-1``-lag ACF (lags ``-(N-1)..N-1``) from the half ACF."""
    return np.concatenate([h[:, :0:-1], h], axis=1)


def prominence_threshold(h: np.ndarray, mode: str = "dynamic", alpha: float = 0.1,
                         ddof: int = 1, fixed: float = 0.1) -> np.ndarray:
    """Per-row prominence threshold ``rho`` (D7).

    ``"dynamic"``: ``alpha * std(r)``, the std over all ``2N-1`` lags (zero lag
    included) with the given ddof; a row with NaN lags gets NaN (MATLAB
    ``std``), which keeps no peak. ``"fixed"``: ``fixed`` for every row.
    """
    m, n = h.shape
    if mode == "fixed":
        return np.full(m, float(fixed))
    count = 2 * n - 1
    with np.errstate(invalid="ignore"):
        mean = (h[:, 0] + 2.0 * h[:, 1:].sum(axis=1)) / count
        dev = h - mean[:, None]
        ss = dev[:, 0] ** 2 + 2.0 * (dev[:, 1:] ** 2).sum(axis=1)
        return alpha * np.sqrt(ss / (count - ddof))


def _select_full(r: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """Lag at position 2 of the stable descending sort of the kept peaks (NaN if K < 2)."""
    m, length = r.shape
    n = (length + 1) // 2
    vals = np.where(kept, r, -np.inf)
    rows = np.arange(m)
    first = np.argmax(vals, axis=1)  # argmax returns the first index: a stable sort's order
    has_first = np.isfinite(vals[rows, first])
    vals[rows, first] = -np.inf
    second = np.argmax(vals, axis=1)
    ok = has_first & np.isfinite(vals[rows, second])
    return np.where(ok, second - (n - 1), np.nan).astype(float)


def _second_peak_half(hh: np.ndarray, rho: np.ndarray, rounds: int = 4) -> np.ndarray:
    """``-d`` for rows whose lag 0 is the unique kept maximum (MATLAB prominence).

    The stable sort puts lag 0 first and then the lowest index among the
    top-valued kept peaks, i.e. ``-d`` with the largest such ``d``. Peaks are
    tried in order of (value, lag) descending and only the tried peak's
    prominence is computed; rows still open after ``rounds`` tries get all
    their prominences at once. Either way the answer equals the full search.
    """
    m, n = hh.shape
    mask = peak_mask(hh)
    out = np.full(m, np.nan)
    vals = np.where(mask, hh, -np.inf)
    joined = joined_rows(hh)
    open_rows = np.flatnonzero(np.isfinite(vals.max(axis=1)))
    for _ in range(rounds):
        if open_rows.size == 0:
            return out
        sub = vals[open_rows]
        vmax = sub.max(axis=1)
        best = n - 1 - np.argmax((sub == vmax[:, None])[:, ::-1], axis=1)
        prom = prominence_at(joined, open_rows, best, n)
        with np.errstate(invalid="ignore"):
            ok = prom >= rho[open_rows]
        out[open_rows[ok]] = -best[ok]
        vals[open_rows[~ok], best[~ok]] = -np.inf
        open_rows = open_rows[~ok]
        open_rows = open_rows[np.isfinite(vals[open_rows].max(axis=1))] if open_rows.size else open_rows
    if open_rows.size:
        sub = hh[open_rows]
        sub_mask = np.isfinite(vals[open_rows])
        prom = prominence_matlab(sub, sub_mask)
        with np.errstate(invalid="ignore"):
            kept = sub_mask & (prom >= rho[open_rows, None])
        kv = np.where(kept, sub, -np.inf)
        vmax = kv.max(axis=1)
        d = n - 1 - np.argmax((kept & (sub == vmax[:, None]))[:, ::-1], axis=1)
        out[open_rows] = np.where(np.isfinite(vmax), -d, np.nan)
    return out


def second_peak(h: np.ndarray, rho: np.ndarray, definition: str = "matlab") -> np.ndarray:
    """The literal second peak ``p`` of every row: lag of sorted position 2, ties to the lower index.

    Parameters
    ----------
    h : ndarray, shape (M, N)
        Half ACF from :func:`autocorrelation_half`.
    rho : ndarray, shape (M,)
        Prominence thresholds; peaks with prominence ``>= rho`` are kept.
    definition : {"matlab", "paper"}
        Prominence definition (D8).

    Returns
    -------
    ndarray of float, shape (M,)
        Signed lag (``-d`` for a mirror pair, i.e. the "first" tie rule); NaN
        when fewer than two peaks are kept. :func:`apply_tie_rule` maps it to
        the configured rule.
    """
    m, n = h.shape
    p = np.full(m, np.nan)
    if n < 3:
        return p
    with np.errstate(invalid="ignore"):
        # The half search is exact when lag 0 is the unique maximum and is itself kept
        # (its prominence is h[0] - min(h[1:])); comparisons with NaN are False.
        unique_top = (h[:, 0] > np.max(h[:, 1:], axis=1)) & (
            h[:, 0] - np.min(h[:, 1:], axis=1) >= rho)
    half_rows = unique_top if definition == "matlab" else np.zeros(m, dtype=bool)
    if half_rows.all():
        p[:] = _second_peak_half(h, rho)   # the usual case: no row copy
    elif half_rows.any():
        p[half_rows] = _second_peak_half(h[half_rows], rho[half_rows])
    rest = ~half_rows & ~np.all(np.isnan(h), axis=1)
    if rest.any():
        r = full_from_half(h[rest])
        mask = peak_mask(r)
        prom = (prominence_matlab if definition == "matlab" else prominence_paper)(r, mask)
        with np.errstate(invalid="ignore"):
            kept = mask & (prom >= rho[rest, None])
        p[rest] = _select_full(r, kept)
    return p


def tie_signs(m: int, seed: int) -> np.ndarray:
    """Per-row signs (+1/-1) of the ``"random"`` tie rule: one draw per row, in row order."""
    rng = np.random.default_rng(seed)
    return np.where(rng.random(m) < 0.5, 1.0, -1.0)


def apply_tie_rule(p_first: np.ndarray, rule: str = "positive", seed: int = 0) -> np.ndarray:
    """Resolve the ``±d`` tie of the mirror ACF peaks (D13).

    ``"first"``: keep the stable-sort winner ``-d``; ``"positive"``: ``+d``
    (``|p|``, the script's absolute mode); ``"random"``: ``±d`` with a seeded
    sign per row (:func:`tie_signs`).
    """
    if rule == "first":
        return p_first.copy()
    if rule == "positive":
        return np.abs(p_first)
    if rule == "random":
        return np.abs(p_first) * tie_signs(p_first.shape[0], seed)
    raise ValueError(f"unknown tie rule {rule!r}")


def complement(p: np.ndarray, n_cols: int, rule: str = "script") -> np.ndarray:
    """Complementary lag ``p̄`` (D9).

    ``"script"``: ``sign(p) * (N - |p|)`` (same sign as ``p``);
    ``"paper"``: ``p - sign(p) * N`` (opposite sign). ``p = 0`` gives ``N``
    under both rules; NaN gives NaN.
    """
    p = np.asarray(p, dtype=float)
    s = np.sign(p)
    out = s * (n_cols - np.abs(p)) if rule == "script" else p - s * n_cols
    return np.where(p == 0, float(n_cols), out)


@dataclass
class MapeOutput:
    """MAPE results per row: ``p`` and ``p_bar`` (signed lags, px), ``rho``."""

    p: np.ndarray
    p_bar: np.ndarray
    rho: np.ndarray


def mape(x: np.ndarray, options) -> MapeOutput:
    """Run MAPE on normalised rows with the given :class:`PipelineOptions`."""
    n = x.shape[1]
    h = autocorrelation_half(x, options.acf_normalization, options.compare_decimals)
    rho = prominence_threshold(h, options.prominence_mode, options.prominence_alpha,
                               options.prominence_ddof, options.prominence_fixed)
    p = apply_tie_rule(second_peak(h, rho, options.prominence_definition),
                       options.tie_rule, options.tie_seed)
    return MapeOutput(p=p, p_bar=complement(p, n, options.complement_rule), rho=rho)
