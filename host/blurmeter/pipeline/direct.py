"""A deliberately direct implementation of the row stages: the test oracle.

Everything here follows the spec's wording literally, one row and one sample
at a time: per-lag autocorrelation sums (O(M·N²)), the full ``2N-1``-lag ACF,
a straightforward ``findpeaks`` with plateau handling, prominence by walking
left and right, Python's stable ``sorted`` for the second peak, an explicit
EMA loop, exact fractions for the moving means. It shares only the
quantisation grid (``_numeric.quantize``), MATLAB rounding and the seeded
random tie signs with the fast path, so that agreement is meaningful.

It is slow (seconds for a 401×401 crop): use it in tests, never in production.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from ._numeric import matlab_round, quantize
from .crop import apply_crop, crop_box, find_marker
from .grey import to_grey
from .mape import tie_signs
from .options import PipelineOptions
from .result import RowOutputs

__all__ = ["analyze_rows", "analyze_image", "findpeaks", "prominence"]

NAN = math.nan


def _isnan(v: float) -> bool:
    return v != v


def findpeaks(v: list[float]) -> list[int]:
    """MATLAB ``findpeaks`` peak indices (0-based), no prominence limit.

    Walk the runs of equal values; a run is a peak when the previous run and
    the next run are both finite and strictly lower. The first run and the
    last run are never peaks; a NaN run breaks the search.
    """
    runs = []  # (start, value)
    i = 0
    n = len(v)
    while i < n:
        j = i
        while j + 1 < n and not _isnan(v[i]) and v[j + 1] == v[i]:
            j += 1
        runs.append((i, v[i]))
        i = j + 1
    peaks = []
    for k in range(1, len(runs) - 1):
        start, value = runs[k]
        prev, nxt = runs[k - 1][1], runs[k + 1][1]
        if _isnan(value) or _isnan(prev) or _isnan(nxt):
            continue
        if prev < value and nxt < value:
            peaks.append(start)
    return peaks


def prominence(v: list[float], i: int, definition: str = "matlab") -> float:
    """Prominence of the peak at ``i``.

    ``"matlab"``: walk left and right while the signal stays <= the peak (a
    strictly higher sample, a NaN or the end stops the walk) and subtract the
    higher of the two minima. ``"paper"``: minima over the entire left side
    and the entire right side (NaN ignored).
    """
    peak = v[i]
    if definition == "paper":
        left = [x for x in v[:i] if not _isnan(x)]
        right = [x for x in v[i + 1:] if not _isnan(x)]
        base = max(min(left) if left else NAN, min(right) if right else NAN)
        return peak - base
    left_min = peak
    j = i - 1
    while j >= 0 and not _isnan(v[j]) and v[j] <= peak:
        left_min = min(left_min, v[j])
        j -= 1
    right_min = peak
    j = i + 1
    while j < len(v) and not _isnan(v[j]) and v[j] <= peak:
        right_min = min(right_min, v[j])
        j += 1
    return peak - max(left_min, right_min)


def _zscore(row: list[float], ddof: int, flat: str) -> list[float] | None:
    n = len(row)
    if max(row) == min(row):
        return None if flat == "nan" else [0.0] * n
    mean = math.fsum(row) / n
    sd = math.sqrt(math.fsum((x - mean) ** 2 for x in row) / (n - ddof))
    return [(x - mean) / sd for x in row]


def _acf(z: list[float] | None, n: int, normalization: str, decimals: int) -> list[float]:
    """Full ACF, index k is lag k - (n - 1)."""
    if z is None:
        return [NAN] * (2 * n - 1)
    a = [math.fsum(z[k + lag] * z[k] for k in range(n - lag)) for lag in range(n)]
    half = []
    for lag in range(n):
        if normalization == "global":
            den = a[0]
        else:
            den = math.sqrt(math.fsum(z[k] ** 2 for k in range(n - lag))
                            * math.fsum(z[k] ** 2 for k in range(lag, n)))
        half.append(a[lag] / den if den != 0 else NAN)
    half = [float(quantize(x, decimals)) for x in half]
    return half[:0:-1] + half


def _rho(r: list[float], options: PipelineOptions) -> float:
    if options.prominence_mode == "fixed":
        return options.prominence_fixed
    if any(_isnan(x) for x in r):
        return NAN
    mean = math.fsum(r) / len(r)
    return options.prominence_alpha * math.sqrt(
        math.fsum((x - mean) ** 2 for x in r) / (len(r) - options.prominence_ddof))


def _second_peak(r: list[float], rho: float, n: int, definition: str) -> float:
    kept = [(r[i], i - (n - 1)) for i in findpeaks(r)
            if prominence(r, i, definition) >= rho]
    ordered = sorted(kept, key=lambda t: -t[0])  # stable: equal values keep index order
    return float(ordered[1][1]) if len(ordered) >= 2 else NAN


def _complement(p: float, n: int, rule: str) -> float:
    if _isnan(p):
        return NAN
    if p == 0:
        return float(n)
    sign = 1.0 if p > 0 else -1.0
    return sign * (n - abs(p)) if rule == "script" else p - sign * n


def _rope(z: list[float] | None, n: int, options: PipelineOptions):
    if z is None:
        return NAN, NAN, [NAN] * (n - 1)
    a = options.ema_alpha
    e = [z[0]]
    for x in z[1:]:
        e.append(a * x + (1.0 - a) * e[-1])
    s = [float(quantize(e[j + 1] - e[j], options.compare_decimals)) for j in range(n - 1)]
    pick = max if s[0] > 0 else min
    target = pick(s)
    idx = s.index(target)  # first occurrence
    return float(idx + 1), target, s


def _std(values: list[float]) -> float:
    vals = [x for x in values if not _isnan(x)]
    if len(vals) < 2:
        return NAN
    mean = math.fsum(vals) / len(vals)
    return math.sqrt(math.fsum((x - mean) ** 2 for x in vals) / (len(vals) - 1))


def _window(i: int, length: int, k: int) -> range:
    before = k // 2 if k % 2 == 0 else (k - 1) // 2
    after = k // 2 - 1 if k % 2 == 0 else (k - 1) // 2
    return range(max(0, i - before), min(length - 1, i + after) + 1)


def _windows(n_cols: int, options: PipelineOptions) -> tuple[int, int]:
    out = []
    for value in (options.slow_window, options.fast_window):
        if options.trend_window_unit == "percent-of-columns":
            value = value / 100.0 * n_cols
        out.append(max(1, int(matlab_round(value))))
    return out[0], out[1]


def analyze_rows(grey: np.ndarray, options: PipelineOptions) -> RowOutputs:
    """Row stages on a cropped grey image, one row and one sample at a time."""
    g = np.asarray(grey, dtype=np.float64)
    m, n = g.shape
    rows = [[(255.0 - x) if options.invert else x for x in row] for row in g.tolist()]
    zs = [_zscore(row, options.zscore_ddof, options.flat_rows) for row in rows]
    signs = tie_signs(m, options.tie_seed)

    p, pbar, rho, jraw, vhat, slopes = [], [], [], [], [], []
    for i, z in enumerate(zs):
        r = _acf(z, n, options.acf_normalization, options.compare_decimals)
        rr = _rho(r, options)
        first = _second_peak(r, rr, n, options.prominence_definition) if z is not None else NAN
        if _isnan(first) or options.tie_rule == "first":
            lag = first
        elif options.tie_rule == "positive":
            lag = abs(first)
        else:
            lag = abs(first) * signs[i]
        p.append(lag)
        pbar.append(_complement(lag, n, options.complement_rule))
        rho.append(rr)
        j, v, s = _rope(z, n, options)
        jraw.append(j)
        vhat.append(v)
        slopes.append(s)

    mags = [abs(v) for v in vhat if not _isnan(v)]
    jhat = list(jraw)
    if mags:
        t = options.rope_tau * max(mags)
        for i, v in enumerate(vhat):
            strong = (not _isnan(v)) and abs(v) > t
            if (options.rope_rule == "script" and strong) or (options.rope_rule == "paper" and not strong):
                jhat[i] = NAN
    else:
        jhat = [NAN] * m

    sigma = [float(quantize(_std(s), options.compare_decimals)) for s in slopes]
    finite_rows = [i for i in range(m) if not _isnan(sigma[i])]
    lows = [finite_rows[k] for k in findpeaks([-sigma[i] for i in finite_rows])]
    filled = [NAN] * m
    slow = [NAN] * m
    fast = [NAN] * m
    reject_fast = [False] * m
    reject_sigma = [False] * m
    reject_all = False
    if options.adaptive_filter and not lows:
        reject_all = options.empty_lower_peaks == "reject-all"
    elif options.adaptive_filter:
        for k in range(m):
            before = [pk for pk in lows if pk <= k]
            after = [pk for pk in lows if pk >= k]
            if options.sigma_fill == "forward":
                src = before[-1] if before else lows[0]
            else:
                left = before[-1] if before else None
                right = after[0] if after else None
                if left is None:
                    src = right
                elif right is None or (k - left) <= (right - k):
                    src = left
                else:
                    src = right
            filled[k] = sigma[src]
        scale = 10 ** options.compare_decimals
        ints = [int(round(x * scale)) for x in filled]
        ws, wf = _windows(n, options)
        for k in range(m):
            sw, fw = _window(k, m, ws), _window(k, m, wf)
            ms = Fraction(sum(ints[i] for i in sw), len(sw))
            mf = Fraction(sum(ints[i] for i in fw), len(fw))
            slow[k] = float(ms) / scale
            fast[k] = float(mf) / scale
            if mf > ms:
                reject_fast[k] = True
            elif not _isnan(sigma[k]) and int(round(sigma[k] * scale)) > ms:
                reject_sigma[k] = True

    q, codes = [], []
    for k in range(m):
        lost_filter = reject_all or reject_fast[k] or reject_sigma[k]
        j = NAN if lost_filter else jhat[k]
        cands = [] if lost_filter else [c for c in (p[k], pbar[k]) if not _isnan(c)]
        value = NAN
        over = False
        if not _isnan(j) and cands:
            c = cands[0]
            if len(cands) == 2 and abs(cands[1] - j) < abs(cands[0] - j):
                c = cands[1]
            value = j - c
            if abs(value) > options.theta:
                value, over = NAN, True
        q.append(value)
        if not _isnan(value):
            codes.append("")
        elif zs[k] is None:
            codes.append("degenerate")
        elif _isnan(p[k]):
            codes.append("mape")
        elif _isnan(jhat[k]):
            codes.append("rope-threshold")
        elif reject_all:
            codes.append("filter-no-lower-peak")
        elif reject_fast[k]:
            codes.append("filter-fast-trend")
        elif reject_sigma[k]:
            codes.append("filter-sigma")
        else:
            codes.append("theta" if over else "mape")

    arr = lambda xs: np.array(xs, dtype=float)  # noqa: E731
    return RowOutputs(p=arr(p), p_bar=arr(pbar), rho=arr(rho), j_hat=arr(jhat), j_hat_raw=arr(jraw),
                      v_hat=arr(vhat), q=arr(q), sigma=arr(sigma), sigma_filled=arr(filled),
                      trend_slow=arr(slow), trend_fast=arr(fast),
                      rejected_by=np.array(codes, dtype="<U20"))


def analyze_image(image, options: PipelineOptions | None = None) -> RowOutputs:
    """Crop and grey-convert like :func:`blurmeter.pipeline.analyze`, then run :func:`analyze_rows`."""
    opts = options if options is not None else PipelineOptions()
    h, w = np.asarray(image).shape[:2]
    center = find_marker(image, anchor=opts.crop_auto, motion=opts.crop_motion) \
        if opts.crop_center == "auto" else None
    grey = to_grey(apply_crop(np.asarray(image), crop_box(w, h, opts, center)))
    return analyze_rows(grey, opts)
