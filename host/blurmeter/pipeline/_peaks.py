"""Vectorised MATLAB ``findpeaks`` semantics on every row of a 2-D array at once."""

from __future__ import annotations

import numpy as np


def peak_prominences(x: np.ndarray, peaks: np.ndarray):
    """``scipy.signal.peak_prominences``, imported on first use.

    Importing ``scipy.signal`` takes about 0.7 s, most of a batch worker's start-up,
    and the compiled kernels never need it.
    """
    from scipy.signal import peak_prominences as impl

    return impl(x, peaks)


def step_signs(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rising and falling steps ``v[:, i] -> v[:, i+1]`` of every row, as flat boolean arrays.

    Parameters
    ----------
    v : ndarray of float64, shape (M, N), C-contiguous

    Returns
    -------
    up, down : ndarray of bool, shape (M * N,)
        Element ``r * N + i`` is ``v[r, i+1] > v[r, i]`` (``<`` for ``down``);
        column ``N - 1`` of every row is False (there is no step after it).
        Comparisons with NaN are False in both.

    Notes
    -----
    One comparison over the whole flat buffer is several times faster than
    the same comparison of two offset 2-D views, which numpy walks row by
    row; the steps that would join one row's end to the next row's start
    are simply cleared afterwards.
    """
    m, n = v.shape
    flat = v.ravel()
    up = np.empty(m * n, dtype=bool)
    down = np.empty(m * n, dtype=bool)
    with np.errstate(invalid="ignore"):
        np.greater(flat[1:], flat[:-1], out=up[:-1])
        np.less(flat[1:], flat[:-1], out=down[:-1])
    up.reshape(m, n)[:, -1] = False
    down.reshape(m, n)[:, -1] = False
    return up, down


def peak_mask(v: np.ndarray) -> np.ndarray:
    """Boolean mask of MATLAB ``findpeaks`` peaks along axis 1.

    A peak is the first sample of a run of equal values whose previous
    distinct value is finite and strictly lower and whose next distinct value
    is finite and strictly lower. So flat tops report their first sample, the
    first and last samples (and runs touching them) are never peaks, and NaN
    neighbours break the search.
    """
    v = np.ascontiguousarray(v, dtype=np.float64)
    m, n = v.shape
    mask = np.zeros((m, n), dtype=bool)
    if n < 3 or m == 0:
        return mask
    up, down = step_signs(v)
    # Column 0 pairs with the previous row's cleared last step and column N-1 with its
    # own, so neither end can become a peak.
    np.logical_and(up[:-1], down[1:], out=mask.reshape(-1)[1:])
    # Strict comparisons miss flat tops only; redo just the rows with a step that neither
    # rises nor falls (equal neighbours, or a NaN, which the general rule also handles).
    up |= down
    plateau_rows = np.flatnonzero(~up.reshape(m, n)[:, :-1].all(axis=1))
    if plateau_rows.size:
        mask[plateau_rows] = _plateau_peak_mask(v[plateau_rows])
    return mask


def _plateau_peak_mask(v: np.ndarray) -> np.ndarray:
    m, n = v.shape
    mask = np.zeros((m, n), dtype=bool)
    cols = np.arange(n - 1)
    # For each position 0..n-2, the last index of its run of equal values.
    change = v[:, 1:] != v[:, :-1]  # NaN != NaN is True: a NaN never joins a run
    run_end = np.where(change, cols, n - 1)
    run_end = np.minimum.accumulate(run_end[:, ::-1], axis=1)[:, ::-1]
    nxt = run_end + 1  # start of the next run; n means "none"
    has_next = nxt < n
    next_val = np.take_along_axis(v, np.minimum(nxt, n - 1), axis=1)
    with np.errstate(invalid="ignore"):
        # Candidates i = 1..n-2: strict rise from v[i-1], strict drop after the run.
        rises = v[:, :-2] < v[:, 1:-1]
        falls = has_next[:, 1:] & (next_val[:, 1:] < v[:, 1:-1])
    mask[:, 1:-1] = rises & falls
    return mask


def joined_rows(v: np.ndarray) -> np.ndarray:
    """All rows in one 1-D array, each followed by a ``+inf`` separator (NaN -> ``+inf``)."""
    m, n = v.shape
    joined = np.full((m, n + 1), np.inf)
    joined[:, :n] = np.where(np.isnan(v), np.inf, v)
    return joined.ravel()


def prominence_at(joined: np.ndarray, rows: np.ndarray, cols: np.ndarray, n: int) -> np.ndarray:
    """MATLAB prominence of the peaks at (``rows[i]``, ``cols[i]``) of :func:`joined_rows` output."""
    prom, _, _ = peak_prominences(joined, rows * (n + 1) + cols)
    return prom


def prominence_matlab(v: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """MATLAB/scipy prominence of every masked peak (NaN elsewhere).

    From each peak a horizontal line extends left and right until the signal
    rises strictly above the peak, a NaN is met, or the row ends; the
    prominence is the peak height minus the higher of the two interval minima.
    All rows are processed in one call by joining them with ``+inf``
    separators (which stop every search exactly like a row end).
    """
    m, n = v.shape
    out = np.full((m, n), np.nan)
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return out
    prom, _, _ = peak_prominences(joined_rows(v), rows * (n + 1) + cols)
    out[rows, cols] = prom
    return out


def prominence_paper(v: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The paper's prominence: peak minus the higher of min(entire left side), min(entire right side).

    NaN samples are ignored by the minima (MATLAB ``min`` omits NaN).
    """
    m, n = v.shape
    out = np.full((m, n), np.nan)
    if n < 3:
        return out
    left_min = np.fmin.accumulate(v, axis=1)                     # min of v[:i+1]
    right_min = np.fmin.accumulate(v[:, ::-1], axis=1)[:, ::-1]  # min of v[i:]
    base = np.fmax(left_min[:, :-2], right_min[:, 2:])           # i = 1..n-2: v[:i] and v[i+1:]
    with np.errstate(invalid="ignore"):
        prom = v[:, 1:-1] - base
    out[:, 1:-1] = np.where(mask[:, 1:-1], prom, np.nan)
    return out
