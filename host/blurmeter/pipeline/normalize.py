"""Inversion and row normalisation (spec §1.3, §1.4, D12)."""

from __future__ import annotations

import numpy as np

__all__ = ["invert", "zscore_rows", "center_rows", "flat_rows"]


def invert(grey: np.ndarray) -> np.ndarray:
    """Photometric inversion ``255 - x`` (uint8 stays uint8, float stays float).

    After the row z-score this is only a sign flip of every row.
    """
    if grey.dtype == np.uint8:
        return np.uint8(255) - grey
    return 255.0 - np.asarray(grey, dtype=np.float64)


def flat_rows(x: np.ndarray) -> np.ndarray:
    """Boolean mask of constant rows (exact: max == min), which cannot be z-scored."""
    x = np.asarray(x)
    return x.max(axis=1) == x.min(axis=1)


def zscore_rows(x: np.ndarray, ddof: int = 1, flat: str = "nan") -> np.ndarray:
    """Normalise every row to zero mean and unit standard deviation.

    Parameters
    ----------
    x : ndarray, shape (M, N)
        Rows to normalise (any real dtype).
    ddof : int
        1: sample std (script, reference); 0: population std (paper text).
    flat : {"nan", "zero"}
        What a constant row becomes: all NaN (script's 0/0) or all zero (paper).

    Returns
    -------
    ndarray of float64, shape (M, N)
    """
    x = np.asarray(x)
    deg = flat_rows(x)   # on the input dtype: uint8 rows are 8x cheaper to scan than float
    # The float64 mean of integer rows is exact, so subtracting it straight from the input
    # dtype gives the bits of converting first, without the converted copy.
    z = np.subtract(x, x.mean(axis=1, dtype=np.float64, keepdims=True), dtype=np.float64)
    std = np.sqrt(np.einsum("ij,ij->i", z, z) / (x.shape[1] - ddof))[:, None]
    std[deg] = 1.0
    z /= std
    z[deg] = np.nan if flat == "nan" else 0.0
    return z


def center_rows(x: np.ndarray, ddof: int = 1, flat: str = "nan") -> tuple[np.ndarray, np.ndarray]:
    """The two factors of :func:`zscore_rows`: centred rows and the per-row ``1 / std``.

    Parameters
    ----------
    x : ndarray, shape (M, N)
        Rows to normalise (any real dtype).
    ddof : int
        As in :func:`zscore_rows`.
    flat : {"nan", "zero"}
        As in :func:`zscore_rows`: a constant row gets factor NaN or 0.

    Returns
    -------
    centred : ndarray of float64, shape (M, N)
        ``x - mean`` per row (exactly the numerator of :func:`zscore_rows`).
    inv_std : ndarray of float64, shape (M,)
        ``1 / std`` per row, so that ``centred * inv_std[:, None]`` is the z-score
        up to round-off.

    Notes
    -----
    The normalised ACF is invariant to the row scale and the EMA slope is
    linear in it, so the pipeline feeds ``centred`` to MAPE and applies
    ``inv_std`` to the slopes only: the z-scored matrix itself is never needed.
    """
    x = np.asarray(x)
    n = x.shape[1]
    if x.dtype == np.uint8:
        # An exact integer sum divided once is the float64 mean bit for bit, and cheaper.
        total = x.sum(axis=1, dtype=np.int64)
        centred = x.astype(np.float64)
        centred -= (total / n)[:, None]
        inv_std, deg = _uint8_inv_std(x, total, ddof)
    else:
        deg = flat_rows(x)
        centred = np.subtract(x, x.mean(axis=1, dtype=np.float64, keepdims=True), dtype=np.float64)
        ss = np.einsum("ij,ij->i", centred, centred)
        with np.errstate(divide="ignore"):
            inv_std = 1.0 / np.sqrt(ss / (n - ddof))
    inv_std[deg] = np.nan if flat == "nan" else 0.0
    return centred, inv_std


def _uint8_inv_std(x: np.ndarray, total: np.ndarray, ddof: int) -> tuple[np.ndarray, np.ndarray]:
    """``1 / std`` of integer rows from exact integer moments, and the constant-row mask.

    ``n * sum(x^2) - sum(x)^2`` is an exact integer (``n`` times the sum of squared
    deviations), so the variance is one correctly rounded division instead of a sum
    whose rounding depends on the summation order. Any implementation that follows
    this formula (the compiled ``center_rows`` does) gets the same bits on every machine.
    """
    n = x.shape[1]
    squares = np.einsum("ij,ij->i", x, x, dtype=np.int64)   # integer: exact in any order
    num = n * squares - total * total                       # < 2^53 for rows below ~10^4 px
    with np.errstate(divide="ignore"):
        inv_std = 1.0 / np.sqrt(num / float(n * (n - ddof)))
    return inv_std, num == 0
