"""MAPE — Movement Artifact Position Estimation (spec §1.5, D6–D9, D13).

Per normalised row: autocorrelation ``r`` (2N-1 lags), prominence threshold
``rho``, MATLAB ``findpeaks`` with prominence ``>= rho``, the second peak of
the stable descending sort (a signed lag ``p``) and its complement ``p̄``.

Speed: the autocorrelation comes from OpenCV row DFTs of blocks of rows
(:func:`acf_length` picks the circular length; forward DFT, power spectrum,
inverse DFT to real values). Because ``r`` is
symmetric, only lags ``0..N-1`` are kept (the half ACF ``h``), so the mirror
lags ``±d`` are equal by construction; ``h`` is then quantised
(``_numeric.quantize``) so that it agrees with the direct O(N²) sums of the
oracle despite FFT round-off. When ``r[0] = 1`` is the
unique maximum of a row, a positive-lag peak's MATLAB prominence depends on
lags ``0..N-1`` only, so peaks and prominences are searched on ``h``; any
other row (and the paper's prominence definition) uses the full ``r``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from ._numeric import quantize_inplace, quantize_scaled
from ._peaks import peak_mask, peak_prominences, prominence_matlab, prominence_paper

__all__ = ["acf_length", "autocorrelation_half", "full_from_half", "prominence_threshold", "second_peak",
           "second_peak_full",
           "apply_tie_rule", "tie_signs", "complement", "MapeOutput", "mape"]


#: Rows per FFT block: a block's spectra stay in cache, and the temporaries stay small
#: enough to be reused by the allocator instead of being paged in afresh on every call.
_ACF_BLOCK_ROWS = 67


def acf_length(n: int) -> int:
    """Even circular FFT length ``L`` used for the lags ``0..n-1`` of rows of length ``n``.

    Parameters
    ----------
    n : int
        Row length (>= 1).

    Returns
    -------
    int
        The smallest even 5-smooth length >= ``2n - 2``. With ``L >= 2n - 1``
        no lag aliases; ``L = 2n - 2`` (401 columns: 800, much cheaper than
        810) folds lag ``-(n-1)`` onto lag ``n-1`` only, which
        :func:`autocorrelation_half` recomputes directly. Kept even (OpenCV's
        packed real spectra are simplest there and 5-smooth even lengths are fast).
    """
    length = max(2 * n - 2, 2)
    while not (length % 2 == 0 and _is_5_smooth(length)):
        length += 1
    return length


def _is_5_smooth(k: int) -> bool:
    """No prime factor above 5 (the lengths both FFT libraries handle fastest)."""
    for p in (2, 3, 5):
        while k % p == 0:
            k //= p
    return k == 1


def _raw_acf_block_scipy(x: np.ndarray, length: int, n: int) -> np.ndarray:
    """``length`` times the circular autocorrelation of each row, at lags ``0..n-1`` (pocketfft)."""
    import scipy.fft   # on first use: only the per-lag normalisation needs it

    spec = scipy.fft.rfft(x, n=length, axis=1)
    power = np.square(spec.real)
    power += np.square(spec.imag)
    # The power spectrum is real and even, so its inverse transform is a DCT-I: real in,
    # real out, only the non-negative lags.
    return scipy.fft.dct(power, type=1, axis=1, overwrite_x=True)[:, :n]


_acf_workspace = threading.local()


class _AcfBlocks:
    """``length`` times the circular autocorrelation of row blocks, at lags ``0..n-1``.

    OpenCV's row DFT (forward, ``mulSpectrums`` with the conjugate, inverse to
    real) runs about twice as fast here as scipy's real FFT plus a DCT-I on the
    same float64 data, and the results agree to ~1e-13, far below the
    comparison grid. The buffers are kept per thread and shape (:meth:`get`)
    and reused for every block of every image: fresh multi-megabyte
    temporaries cost page faults that outweigh the arithmetic at these sizes.
    """

    def __init__(self, rows: int, length: int, n: int):
        import cv2

        self.n = n
        self.padded = np.zeros((rows, length))   # columns n.. stay zero: the linear padding
        self.spec = np.empty((rows, length))
        self.power = np.empty((rows, length))
        self.acf = np.empty((rows, length))
        self._cv2 = cv2

    @classmethod
    def get(cls, rows: int, length: int, n: int) -> "_AcfBlocks":
        """The calling thread's buffers for this shape, made on first use.

        Per thread because ``sim.dataset`` analyses frames from a thread pool; a
        handful of shapes is kept, so a caller cycling through crop sizes cannot
        grow the cache without bound.
        """
        cache = getattr(_acf_workspace, "blocks", None)
        if cache is None:
            cache = _acf_workspace.blocks = {}
        key = (rows, length, n)
        blocks = cache.get(key)
        if blocks is None:
            if len(cache) >= 8:
                cache.clear()
            blocks = cache[key] = cls(rows, length, n)
        return blocks

    def __call__(self, x: np.ndarray) -> np.ndarray:
        b = x.shape[0]
        self.padded[:b, :self.n] = x
        return self.transform(b)[:, :self.n]

    def transform(self, b: int, power=None) -> np.ndarray:
        """Raw ACF (all ``length`` lags) of the first ``b`` rows already in ``padded``.

        ``power(spec, out)`` replaces ``cv2.mulSpectrums`` (spectrum times its
        conjugate) for the power spectra; the compiled path passes its own
        ``power_ccs``, which rounds the same way and is about twice as fast.
        """
        cv2 = self._cv2
        cv2.dft(self.padded[:b], self.spec[:b], flags=cv2.DFT_ROWS)
        if power is None:
            cv2.mulSpectrums(self.spec[:b], self.spec[:b], cv2.DFT_ROWS, self.power[:b], conjB=True)
        else:
            power(self.spec[:b], self.power[:b])
        cv2.idft(self.power[:b], self.acf[:b], flags=cv2.DFT_ROWS | cv2.DFT_REAL_OUTPUT)
        return self.acf[:b]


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
    if normalization not in ("global", "per-lag"):
        raise ValueError(f"unknown ACF normalisation {normalization!r}")
    x = np.asarray(x, dtype=np.float64)
    m, n = x.shape
    length = acf_length(n)
    aliased = length == 2 * n - 2
    h = np.empty((m, n))
    if normalization == "global":
        raw_acf = _AcfBlocks.get(min(m, _ACF_BLOCK_ROWS), length, n) if m else None
    else:
        # Per-lag normalisation divides the extreme lags by tiny overlap norms, which
        # magnifies round-off; pocketfft's smaller error keeps those lags on the oracle's grid.
        def raw_acf(xb):
            return _raw_acf_block_scipy(xb, length, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        for start in range(0, m, _ACF_BLOCK_ROWS):
            stop = min(start + _ACF_BLOCK_ROWS, m)
            xb = x[start:stop]
            a = raw_acf(xb)
            if aliased:
                # Circular lag n-1 holds a[n-1] + a[-(n-1)]; the true a[n-1] is one product.
                np.multiply(xb[:, n - 1], xb[:, 0], out=a[:, n - 1])
                a[:, n - 1] *= length
            if normalization == "global":
                # r = a / a[0], quantised block by block while it is still in cache; the
                # division by a[0] rides on the grid multiplication.
                quantize_scaled(a, 1.0 / a[:, :1], decimals, out=h[start:stop])
            else:
                np.divide(a, length, out=h[start:stop])
        if normalization == "per-lag":
            sq = np.cumsum(x * x, axis=1)
            total = sq[:, -1:]
            head = sq[:, ::-1]                                   # sum of x[0..N-1-l]^2
            tail = np.concatenate([total, total - sq[:, :-1]], axis=1)  # sum of x[l..N-1]^2
            h /= np.sqrt(head * tail)
            quantize_inplace(h, decimals)
    return h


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
    tail = h[:, 1:]
    with np.errstate(invalid="ignore"):
        mean = (h[:, 0] + 2.0 * tail.sum(axis=1)) / count
        # sum((r - mean)^2) = sum(r^2) - count * mean^2 over the full ACF: two reductions
        # and no deviation array. A z-scored row's full ACF sums to (sum x)^2 = 0, so the
        # mean is ~0 and the subtraction loses nothing; the clip only guards round-off.
        ss = h[:, 0] * h[:, 0] + 2.0 * np.einsum("ij,ij->i", tail, tail) - count * mean * mean
        np.maximum(ss, 0.0, out=ss)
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


def _top_peak(hh: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row: the largest masked value and the highest column holding it (-inf/any if none)."""
    n = hh.shape[1]
    vals = np.where(mask, hh, -np.inf)
    vmax = vals.max(axis=1)
    return vmax, n - 1 - np.argmax((vals == vmax[:, None])[:, ::-1], axis=1)


def _last_argmax(vals: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """Per row, the highest column where ``vals`` equals the row maximum ``vmax``."""
    rows = np.arange(vals.shape[0])
    best = np.argmax(vals, axis=1)           # the first maximum; a tie is rare
    held = vals[rows, best].copy()
    vals[rows, best] = -np.inf
    tied = np.flatnonzero(vals.max(axis=1) == vmax)
    vals[rows, best] = held
    if tied.size:
        n = vals.shape[1]
        best[tied] = n - 1 - np.argmax((vals[tied] == vmax[tied, None])[:, ::-1], axis=1)
    return best


def _second_peak_half(hh: np.ndarray, rho: np.ndarray, rounds: int = 4,
                      tail_max: np.ndarray | None = None,
                      tail_min: np.ndarray | None = None) -> np.ndarray:
    """``-d`` for rows whose lag 0 is the unique kept maximum (MATLAB prominence).

    The stable sort puts lag 0 first and then the lowest index among the
    top-valued kept peaks, i.e. ``-d`` with the largest such ``d``. Peaks are
    tried in order of (value, lag) descending and only the tried peak's
    prominence is computed; rows still open after ``rounds`` tries get all
    their prominences at once. Either way the answer equals the full search.
    The rows must hold no NaN (``second_peak`` sends only rows whose lag 0
    beats every other lag).
    """
    hh = np.ascontiguousarray(hh)
    m, n = hh.shape
    out = np.full(m, np.nan)
    if m == 0:
        return out
    mask = peak_mask(hh)
    lag0 = hh[:, 0]
    if tail_max is None:      # per-row max/min of lags 1.., when the caller has none
        tail_max, tail_min = np.max(hh[:, 1:], axis=1), np.min(hh[:, 1:], axis=1)
    lo = min(float(tail_min.min()), float(lag0.min()))
    # Non-peaks are pushed below every sample by a penalty, not by np.where (whose
    # data-dependent branches cost more than the arithmetic here): peaks keep their exact
    # value (x + 0.0) and every non-peak lands at or below lo - 1.
    penalty = 1.0 + float(lag0.max()) - lo
    vals = mask.astype(np.float64)
    vals -= 1.0
    vals *= penalty
    vals += hh
    floor = lo - 0.5
    if float(tail_max.max()) < float(lag0.min()):
        # Every row starts above every other lag of every row, so a prominence walk stops
        # at the next row's lag 0 exactly as at a row end: no separator copy is needed.
        joined, stride = hh.ravel(), n
    else:
        sep = np.empty((m, n + 1))
        sep[:, :n] = hh
        sep[:, n] = np.inf      # separators stop every walk like a row end
        joined, stride = sep.ravel(), n + 1
    rows = np.arange(m)
    sub_vals, sub_rho = vals, rho
    for _ in range(rounds):
        vmax = sub_vals.max(axis=1)
        live = vmax > floor
        if not live.all():
            rows, sub_vals, sub_rho, vmax = rows[live], sub_vals[live], sub_rho[live], vmax[live]
        if rows.size == 0:
            return out
        best = _last_argmax(sub_vals, vmax)
        prom, _, _ = peak_prominences(joined, rows * stride + best)
        with np.errstate(invalid="ignore"):
            ok = prom >= sub_rho
        out[rows[ok]] = -best[ok]
        if ok.all():
            return out
        miss = ~ok
        rows, best, sub_rho = rows[miss], best[miss], sub_rho[miss]
        sub_vals = sub_vals[miss]   # a copy: the tried peak can be struck off in place
        sub_vals[np.arange(rows.size), best] = -np.inf
    if rows.size:
        sub_h = hh[rows]
        sub_mask = sub_vals > floor
        prom = prominence_matlab(sub_h, sub_mask)
        with np.errstate(invalid="ignore"):
            kept = sub_mask & (prom >= sub_rho[:, None])
        vmax, d = _top_peak(sub_h, kept)
        out[rows] = np.where(np.isfinite(vmax), -d, np.nan)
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
    tail_max, tail_min = np.max(h[:, 1:], axis=1), np.min(h[:, 1:], axis=1)
    with np.errstate(invalid="ignore"):
        # The half search is exact when lag 0 is the unique maximum and is itself kept
        # (its prominence is h[0] - min(h[1:])); comparisons with NaN are False, and
        # np.max/np.min propagate NaN, so a row with any NaN never qualifies.
        unique_top = (h[:, 0] > tail_max) & (h[:, 0] - tail_min >= rho)
    half_rows = unique_top if definition == "matlab" else np.zeros(m, dtype=bool)
    if half_rows.all():
        p[:] = _second_peak_half(h, rho, tail_max=tail_max, tail_min=tail_min)   # no row copy
        return p
    if half_rows.any():
        p[half_rows] = _second_peak_half(h[half_rows], rho[half_rows],
                                         tail_max=tail_max[half_rows], tail_min=tail_min[half_rows])
    rest = ~half_rows
    if rest.any():
        p[rest] = second_peak_full(h[rest], rho[rest], definition)
    return p


def second_peak_full(h: np.ndarray, rho: np.ndarray, definition: str = "matlab") -> np.ndarray:
    """:func:`second_peak` by the search over all ``2N-1`` lags, for any row.

    The general case behind the half-ACF shortcut: rows with NaN, rows whose lag 0
    ties another lag, and the paper's prominence definition. All-NaN rows give NaN.
    """
    p = np.full(h.shape[0], np.nan)
    live = ~np.all(np.isnan(h), axis=1)
    if h.shape[1] < 3 or not live.any():
        return p
    r = full_from_half(h[live])
    mask = peak_mask(r)
    prom = (prominence_matlab if definition == "matlab" else prominence_paper)(r, mask)
    with np.errstate(invalid="ignore"):
        kept = mask & (prom >= rho[live, None])
    p[live] = _select_full(r, kept)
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
