"""Private: polynomial evaluation and fit metrics shared by the fits and the model."""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import polynomial as _P


def polyval(coefficients, x):
    return _P.polyval(np.asarray(x, dtype=float), np.asarray(coefficients, dtype=float))


def metrics(y, yhat) -> tuple[float, float, float, float]:
    """(R², RMSE, MAE, SS_res) of predictions ``yhat`` against ``y``."""
    e = np.asarray(y, float) - np.asarray(yhat, float)
    ss_res = float(np.sum(e ** 2))
    ss_tot = float(np.sum((np.asarray(y, float) - np.mean(y)) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan
    return r2, float(np.sqrt(np.mean(e ** 2))), float(np.mean(np.abs(e))), ss_res


def is_monotonic(coefficients, lo: float, hi: float) -> bool:
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return True
    d = polyval(_P.polyder(coefficients), np.linspace(lo, hi, 201))
    return bool(np.all(d > 0) or np.all(d < 0))

