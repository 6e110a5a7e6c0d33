"""ROPE — Reference Origin Point Estimation (spec §1.6, D2)."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from ._numeric import quantize

__all__ = ["ema", "slope", "ema_slope", "steepest_step", "rope_threshold", "RopeOutput", "rope"]

_workspace = threading.local()


def _scratch(shape: tuple[int, int]) -> np.ndarray:
    """The calling thread's float64 work array of this shape (contents undefined).

    A fresh multi-megabyte array per image costs page faults comparable to the
    recursion itself. Per thread because ``sim.dataset`` analyses frames from a
    thread pool; only a few shapes are kept, so varying crop sizes cannot grow it
    without bound.
    """
    cache = getattr(_workspace, "arrays", None)
    if cache is None:
        cache = _workspace.arrays = {}
    buf = cache.get(shape)
    if buf is None:
        if len(cache) >= 8:
            cache.clear()
        buf = cache[shape] = np.empty(shape)
    return buf


def ema(x: np.ndarray, alpha: float = 0.15) -> np.ndarray:
    """Exponential moving average along each row: ``E1 = x1``, ``Ej = a xj + (1-a) E(j-1)``."""
    from scipy.signal import lfilter   # on first use: scipy.signal is slow to import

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
    # argmax/argmin return the first occurrence, and the first NaN of a row that has
    # one, so a NaN v_hat marks exactly the rows holding a NaN: no separate NaN pass.
    idx = np.where(s[:, 0] > 0, np.argmax(s, axis=1), np.argmin(s, axis=1))
    v_hat = s[np.arange(m), idx]
    j_hat = (idx + 1).astype(float)
    j_hat[np.isnan(v_hat)] = np.nan
    return j_hat, v_hat


def ema_slope(x: np.ndarray, alpha: float = 0.15, decimals: int = 10,
              scale: np.ndarray | None = None) -> np.ndarray:
    """``slope(ema(x, alpha), decimals)`` computed by one recursion, without ``E``.

    Parameters
    ----------
    x : ndarray, shape (M, N)
        Rows to filter.
    alpha : float
        EMA factor.
    decimals : int
        Quantisation grid of the result (>= 0).
    scale : ndarray, shape (M,), optional
        Per-row factor: the slopes of ``x * scale[:, None]`` (the EMA is
        linear). NaN gives NaN slopes.

    Returns
    -------
    ndarray, shape (M, N-1)
        ``s_j = E(j+1) - E(j)``, quantised.

    Notes
    -----
    The differences obey their own recursion
    ``D_j = alpha (x_j - x_(j-1)) + (1-alpha) D_(j-1)`` with ``D_2 = alpha (x_2 - x_1)``
    (``E1 = x1``). It runs over the columns with all rows side by side
    (transposed), one multiply and one add per column (never fused, see the
    loop), which beats ``lfilter``'s per-sample loop; the row scale and the quantisation grid factor are
    applied to the increments first, so the result only needs rounding. It
    agrees with the two-step form to round-off (about 1e-16 of the slope
    scale), far below the quantisation grid. Blocked forms of the recursion
    (small lower-triangular matrix products per block of columns plus a carry)
    were measured slower than this loop at 401 columns: BLAS runs far from
    peak on such thin products, and the carry costs extra passes over the array.
    """
    x = np.asarray(x)
    m, n = x.shape
    if n < 2:
        return np.zeros((m, 0))
    if decimals < 0:
        raise ValueError("ema_slope needs decimals >= 0")
    factor = float(10 ** decimals)
    # uint8 steps are exact in int16 at an eighth of the float64 traffic; the cast then
    # rides on the transposing gain multiplication, which gives the same bits as
    # transposing, differencing and scaling in float64 one after the other.
    step = np.int16 if x.dtype == np.uint8 else np.float64
    u = np.subtract(x[:, 1:], x[:, :-1], dtype=step)
    gain = np.full(m, alpha * factor) if scale is None else alpha * factor * np.asarray(scale, dtype=np.float64)
    d = _scratch((n - 1, m))
    with np.errstate(invalid="ignore"):
        np.multiply(u.T, gain, out=d)              # row scale: one factor per column here
    keep = 1.0 - alpha
    # The column views are made once up front: indexing d[j] inside the loop costs
    # about as much as the arithmetic itself.
    cols = list(d)
    tmp = np.empty(m)
    for prev, cur in zip(cols[:-1], cols[1:]):
        # A multiply and an add, each rounded: BLAS axpy would be one call, but it fuses
        # them (FMA) on some CPUs and not on others, and the compiled kernel does not
        # fuse, so this is the form that gives the same bits everywhere.
        np.multiply(prev, keep, out=tmp)
        np.add(cur, tmp, out=cur)
    np.rint(d, out=d)
    np.divide(d, factor, out=d)
    return np.ascontiguousarray(d.T)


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
    s = ema_slope(x, options.ema_alpha, options.compare_decimals)
    j_raw, v_hat = steepest_step(s)
    j_hat, t = rope_threshold(j_raw, v_hat, options.rope_tau, options.rope_rule)
    return RopeOutput(j_hat_raw=j_raw, j_hat=j_hat, v_hat=v_hat, slope=s, threshold=t)
