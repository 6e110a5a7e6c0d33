"""ROPE — Reference Origin Point Estimation (spec §1.6, D2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from ._numeric import quantize

__all__ = ["ema", "slope", "steepest_step", "rope_threshold", "RopeOutput", "rope"]


def ema(x: np.ndarray, alpha: float = 0.15) -> np.ndarray:
    """Exponential moving average along each row: ``E1 = x1``, ``Ej = a xj + (1-a) E(j-1)``."""
    x = np.asarray(x, dtype=np.float64)
    # lfilter's state before the first sample is (1-a) * E0 with E0 = x1, so E1 = x1.
    zi = (1.0 - alpha) * x[:, :1]
    out, _ = lfilter([alpha], [1.0, -(1.0 - alpha)], x, axis=1, zi=zi)
    return out


def slope(e: np.ndarray, decimals: int = 10) -> np.ndarray:
    """Forward difference ``s_j = E(j+1) - E(j)``, j = 1..N-1, quantised for comparisons."""
    return quantize(np.diff(e, axis=1), decimals)


def steepest_step(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First-slope-sign rule: ``max(s)`` if ``s1 > 0`` else ``min(s)``.

    Returns
    -------
    j_hat : ndarray of float
        1-based index into ``s`` (the left pixel of the steepest EMA step);
        first occurrence on ties; NaN for NaN rows.
    v_hat : ndarray of float
        The slope value there.
    """
    m = s.shape[0]
    bad = np.isnan(s).any(axis=1)
    safe = np.where(np.isnan(s), 0.0, s) if bad.any() else s
    # argmax of -s is the first index of min(s): one pass serves both branches of the rule.
    flip = np.where(safe[:, 0] > 0, 1.0, -1.0)
    idx = np.argmax(safe * flip[:, None], axis=1)
    v_hat = safe[np.arange(m), idx]
    j_hat = (idx + 1).astype(float)
    j_hat[bad] = np.nan
    v_hat[bad] = np.nan
    return j_hat, v_hat


def rope_threshold(j_hat: np.ndarray, v_hat: np.ndarray, tau: float = 0.8,
                   rule: str = "script") -> tuple[np.ndarray, float]:
    """Apply the image-wide threshold ``T = tau * max|v̂|`` (NaN ignored).

    ``"script"`` sets ``ĵ`` to NaN where ``|v̂| > T`` (the strongest rows go);
    ``"paper"`` keeps only rows with ``|v̂| > T``.

    Returns
    -------
    j_hat : ndarray
        Thresholded copy.
    T : float
        The threshold (NaN when every ``v̂`` is NaN).
    """
    mag = np.abs(v_hat)
    finite = np.isfinite(mag)
    if not finite.any():
        return np.full_like(j_hat, np.nan), float("nan")
    t = tau * float(mag[finite].max())
    with np.errstate(invalid="ignore"):
        drop = mag > t if rule == "script" else ~(mag > t)
    out = j_hat.copy()
    out[drop] = np.nan
    return out, t


@dataclass
class RopeOutput:
    """ROPE per row: ``j_hat`` before/after the threshold, ``v_hat``, the slope rows, ``T``."""

    j_hat_raw: np.ndarray
    j_hat: np.ndarray
    v_hat: np.ndarray
    slope: np.ndarray
    threshold: float


def rope(x: np.ndarray, options) -> RopeOutput:
    """Run ROPE on normalised rows with the given :class:`PipelineOptions`."""
    s = slope(ema(x, options.ema_alpha), options.compare_decimals)
    j_raw, v_hat = steepest_step(s)
    j_hat, t = rope_threshold(j_raw, v_hat, options.rope_tau, options.rope_rule)
    return RopeOutput(j_hat_raw=j_raw, j_hat=j_hat, v_hat=v_hat, slope=s, threshold=t)
