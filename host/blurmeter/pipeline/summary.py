"""Image-level outputs: MAQ, validity ratios and per-stage statistics (spec §1.9, §4.1, D11, D14)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["image_maq", "valid_ratios", "stage_stats", "sample_std", "sample_var"]


def sample_var(values: np.ndarray) -> float:
    """MATLAB ``var``: sample variance (N-1) of the finite values; 0 for one value, NaN for none."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan
    if v.size == 1:
        return 0.0
    return float(np.var(v, ddof=1))


def sample_std(values: np.ndarray) -> float:
    """MATLAB ``std``: square root of :func:`sample_var`."""
    var = sample_var(values)
    return math.sqrt(var) if math.isfinite(var) else math.nan


def image_maq(q: np.ndarray, mode: str = "mean-abs") -> tuple[float, float]:
    """Image MAQ and its spread over the rows with a finite ``q``.

    Parameters
    ----------
    q : ndarray
        Per-row MAQ in px (NaN = rejected).
    mode : {"mean-abs", "mean-signed"}
        D11: mean of ``|q|`` (script, reference) or of the signed ``q`` (paper).

    Returns
    -------
    maq, std : float
        Mean and sample std (MATLAB ``std``; 0 for a single row) in px; NaN when no row is finite.
    """
    q = np.asarray(q, dtype=float)
    v = q[np.isfinite(q)]
    if mode == "mean-abs":
        v = np.abs(v)
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), sample_std(v)


def _ratio(values: np.ndarray, m: int) -> float:
    return float(np.isfinite(values).sum()) / m if m else 0.0


def valid_ratios(p: np.ndarray, j_hat: np.ndarray, q: np.ndarray) -> dict:
    """Fractions of the M rows with a finite MAPE ``p`` (before the filter), ROPE ``ĵ``
    (after the threshold, before the filter) and MAQ ``q``; 0 when M = 0."""
    m = int(np.asarray(q).shape[0])
    return {"mape": _ratio(p, m), "rope": _ratio(j_hat, m), "maq": _ratio(q, m)}


def stage_stats(p: np.ndarray, j_hat: np.ndarray, q: np.ndarray) -> dict:
    """Per-stage "bias" and "variance" of one image (spec §1.9, §4.1, D14).

    Plain mean and sample variance of each stage's raw finite outputs — no
    ground truth is involved: MAPE the signed lag ``p`` (before the filter),
    ROPE the column index ``ĵ`` (after the threshold, before the filter), MAQ
    the signed ``q``.

    Returns
    -------
    dict
        ``{"mape"|"rope"|"maq": {"bias_px", "variance_px2", "valid", "n"}}``;
        ``valid`` is the finite fraction of the M rows, ``n`` the finite count.
    """
    m = int(np.asarray(q).shape[0])
    out = {}
    for name, values in (("mape", p), ("rope", j_hat), ("maq", q)):
        v = np.asarray(values, dtype=float)
        finite = v[np.isfinite(v)]
        out[name] = {
            "bias_px": float(finite.mean()) if finite.size else math.nan,
            "variance_px2": sample_var(finite),
            "valid": _ratio(v, m),
            "n": int(finite.size),
        }
    return out
