"""Numeric helpers shared by the fast pipeline and the direct oracle."""

from __future__ import annotations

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
