"""Numeric helpers shared by the fast pipeline, the direct oracle and the estimators."""

from __future__ import annotations

import math

import numpy as np


def matlab_round(x):
    """Round half away from zero, as MATLAB's ``round`` does (numpy rounds half to even)."""
    x = np.asarray(x, dtype=float)
    return np.sign(x) * np.floor(np.abs(x) + 0.5)


def quantize(x, decimals: int):
    """Snap values to a ``10**-decimals`` grid before they are compared.

    The FFT autocorrelation, ``lfilter`` and cumulative-sum moving means differ
    from the plain sums of the oracle in the last bits. Exact ties (mirror ACF
    peaks, equal slopes, coinciding trend lines) would then break differently
    in the two implementations. Both paths therefore compare quantised values;
    the grid (default 1e-10) is far below any meaningful signal difference.
    """
    with np.errstate(invalid="ignore"):
        return np.round(np.asarray(x, dtype=float), decimals)


def quantize_inplace(x: np.ndarray, decimals: int) -> np.ndarray:
    """:func:`quantize` written into ``x`` itself (a float64 array), without temporaries.

    Parameters
    ----------
    x : ndarray of float64
        Values to snap; overwritten.
    decimals : int
        Grid ``10**-decimals``; must be >= 0.

    Returns
    -------
    ndarray
        ``x``, now bit-identical to ``quantize(x, decimals)``.

    Notes
    -----
    ``numpy.round`` scales by ``10**decimals``, rounds half to even and
    divides by the same factor; repeating exactly those three operations in
    place gives the same bits while sparing two array-sized allocations,
    which cost more than the arithmetic at the pipeline's sizes.
    """
    if decimals < 0:
        raise ValueError("quantize_inplace needs decimals >= 0")
    factor = float(10 ** decimals)
    np.multiply(x, factor, out=x)
    np.rint(x, out=x)
    np.divide(x, factor, out=x)
    return x


def quantize_scaled(x: np.ndarray, scale, decimals: int, out: np.ndarray | None = None) -> np.ndarray:
    """``quantize(x * scale, decimals)`` with the scaling folded into the grid multiplication.

    Parameters
    ----------
    x : ndarray of float64
        Values to scale and snap.
    scale : float or ndarray
        Factor broadcast against ``x`` (e.g. one per row, shape (M, 1)).
    decimals : int
        Grid ``10**-decimals``; must be >= 0.
    out : ndarray, optional
        Destination (may be ``x``); a new array when omitted.

    Returns
    -------
    ndarray
        Values on the same grid points ``k / 10**decimals`` that :func:`quantize`
        produces; ``k`` comes from one rounded product ``x * (scale * 10**decimals)``
        instead of two, so it can differ from ``quantize(x * scale)`` only when
        ``x * scale`` lies within round-off of a half-way point, like any other
        reordering of the arithmetic.
    """
    if decimals < 0:
        raise ValueError("quantize_scaled needs decimals >= 0")
    factor = float(10 ** decimals)
    out = np.multiply(x, np.multiply(scale, factor), out=out)
    np.rint(out, out=out)
    np.divide(out, factor, out=out)
    return out


def percentile(values: np.ndarray, q: float) -> float:
    """``np.percentile(values, q)`` (linear; ``q`` a Python number), the same float, without
    its general machinery (a third of the finder's time went into it on small arrays): the
    two order statistics around numpy's virtual index ``(n - 1) q / 100``, interpolated as
    numpy does, in the array's own precision."""
    a = values.ravel()
    n = a.size
    virtual = (n - 1) * (q / 100)
    if virtual >= n - 1:
        return float(a.max())
    lo = math.floor(virtual)
    part = np.partition(a, (lo, lo + 1))
    return float(numpy_lerp(part[lo], part[lo + 1], virtual - lo))


def median(values: np.ndarray) -> float:
    """``np.median(values)``, the same float (the middle value or the mean of the two middle
    ones, in the array's precision)."""
    a = values.ravel()
    k = a.size // 2
    if a.size % 2:
        return float(np.partition(a, k)[k])
    part = np.partition(a, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2)


def numpy_lerp(x, y, gamma: float):
    """numpy's interpolation between two order statistics (``numpy.lib._function_base_impl._lerp``):
    from the nearer end, so that its floats are numpy's."""
    diff = y - x
    return y - diff * (1 - gamma) if gamma >= 0.5 else x + diff * gamma
