"""The dot's ink coverage for ``blur-length``: find the dot, and divide out everything that is not it.

A small card on a rod puts more than the dot into the paper's crop: the card's
own edges (smeared by the same motion), the background beyond them, their
shadow, the rod. Taking every dark pixel for the marker then takes the card's
smear for the dot's (the smear "reaches the edge of the crop"). Two steps keep
the dot alone:

* **the dot** is the connected region darker than half the paper's level that
  holds the crop's centre (the paper's crop is centred on the marker): the
  card's edges lie beyond the dot's smear by the card's margin, so at half
  level they never join it;
* **the level without the dot** is a product ``g(y)·b(x)``: ``b`` is the
  column profile of the rows just above and below the dot (card paper, the
  card's smeared edges, the shadow and background beyond them, all of which
  run across the motion's rows), ``g`` the row gain read from the columns
  beside the dot (uneven light, vignetting, exposure level, rolling-shutter
  flicker bands); where the bands hold no edge (paper alone), ``b`` is their
  quadratic course across the columns (their fine structure is their own
  texture, not the dot's). The coverage is then ``c = (g·b − I) / (g·p)``
  with ``p`` the card paper's own level: the dot's ink, whatever else is in
  the rows.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from ..pipeline._numeric import median, percentile

__all__ = ["find_dot", "dot_coverage", "coverage_noise"]

#: Half the paper's level: ink (4 % reflectance on 85 % paper) is far below, a shadow or a
#: grey background usually above; the dot's half-level region is its own outline.
_CORE_LEVEL = 0.5
#: Columns kept clear of the dot's core on each side when reading the row gains: half the
#: longest smear the rig makes (90 px at 1 m/s and 1/55 s) and the lens blur.
_SMEAR_PAD_PX = 60
#: Rows of paper above and below the window from which the column profile is read.
_BAND_ROWS = 40
#: Columns averaged in the column profile (its noise is common to every row of the window).
_PROFILE_COLS = 9
#: Largest noise (of the paper level, after a 6x6 mean) at which the dot is still looked for:
#: 8x the outside renderer's lab frames, 2.5x a sigma = 0.05 noise ladder step (read within 1 px).
_MAX_NOISE = 0.05


def find_dot(lin: np.ndarray, margin_px: int):
    """The dot's core (half-level region holding the crop's centre) and its bounding box.

    Parameters
    ----------
    lin : numpy.ndarray
        The crop in linear light (2-D float).
    margin_px : int
        Rows of paper kept above and below the core in the measuring window.

    Returns
    -------
    (core_box, None) or (None, reason)
        ``core_box`` is ``(r0, r1, c0, c1)`` (inclusive) of the chosen dark region.
    """
    h, w = lin.shape
    # At half resolution (2x2 means, then 3x3: a 6x6 mean): the dot is 120 px across, and the
    # connected regions cost a quarter.
    half = cv2.resize(np.asarray(lin, dtype=np.float32), (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    smooth = cv2.blur(half, (3, 3))
    # The finder's order statistics (numpy's floats, without np.percentile's general machinery).
    paper = percentile(smooth[::2, ::2], 90)
    if not paper > 0:
        return None, "the crop is black: no paper to measure the marker against"
    # Noise from differences 3 px apart down the columns (independent after the 3x3 mean): the
    # smear's ramps and the card's edges run along the rows, so they barely move the median,
    # unlike the spread of the pixel values themselves.
    diff = smooth[3::2, ::2] - smooth[:-3:2, ::2]
    noise = 1.4826 * median(np.abs(diff)) / np.sqrt(2.0) / paper
    if noise > _MAX_NOISE:
        return None, (f"the crop is too noisy to find the marker (noise {noise:.0%} of the paper's "
                      f"level after smoothing)")
    core = (smooth < _CORE_LEVEL * paper).astype(np.uint8)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(core, connectivity=8)
    if n <= 1:
        return None, "no dark marker in the crop (nothing below half the paper's level)"
    hh, hw = smooth.shape
    label = int(labels[hh // 2, hw // 2])
    if label == 0:
        # The centre is paper: the nearest sizeable dark region (the marker sits off the crop's
        # centre in a misaligned dataset; the refusals below still judge it).
        big = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= 25]
        if not big:
            return None, "no dark marker in the crop (no dark region of 100 px or more)"
        label = min(big, key=lambda i: float(np.hypot(*(centroids[i] - (hw / 2, hh / 2)))))
    hx, hy, hcw, hch, _ = (int(v) for v in stats[label])
    touches = hx == 0 or hy == 0 or hx + hcw >= hw or hy + hch >= hh
    x, y, cw, ch = 2 * hx, 2 * hy, 2 * hcw, 2 * hch
    if ch < 5 or cw < 5:
        return None, "no dark marker in the crop (the dark region near the centre is a few pixels)"
    r0, r1, c0, c1 = y, min(y + ch, h) - 1, x, min(x + cw, w) - 1
    if touches or r0 - margin_px - _BAND_ROWS < 0 or r1 + margin_px + _BAND_ROWS >= h:
        return None, (f"the marker's smear reaches the edge of the {w}×{h} crop (rows {r0}–{r1}, "
                      f"columns {c0}–{c1}): its length cannot be measured")
    return (r0, r1, c0, c1), None


@functools.lru_cache(maxsize=8)
def _quadratic_projector(n: int) -> np.ndarray:
    """The n × n least-squares projection onto quadratics in the column (the hat matrix of
    ``np.polyfit(x, ·, 2)`` on n equally spaced points): one product per call instead of a
    polyfit's SVD, for every crop of one width."""
    x = np.linspace(-1.0, 1.0, n)
    basis = np.stack([x * x, x, np.ones(n)], axis=1)
    return basis @ np.linalg.pinv(basis)


def _quadratic_course(profiles: np.ndarray) -> np.ndarray:
    """Each row of ``profiles`` replaced by its least-squares quadratic across the columns."""
    return profiles @ _quadratic_projector(profiles.shape[1]).T


def _row_median(x: np.ndarray) -> np.ndarray:
    """Each row's median (``x`` is a temporary, reordered in place; finite values).

    ``np.median``'s own values, at under half its time on the flat field's ~250 × 100 gathers:
    it also partitions for the last element (to find NaNs, which a crop in linear light over a
    positive level has none of) and takes the mean of the middle two through ``np.mean``."""
    h = x.shape[1] // 2
    if x.shape[1] % 2:
        x.partition(h, axis=1)
        return x[:, h].copy()
    x.partition((h - 1, h), axis=1)
    return (x[:, h - 1] + x[:, h]) / 2


def _running_mean(x: np.ndarray, k: int) -> np.ndarray:
    k = max(1, min(k, x.size))
    pad = np.pad(x, (k // 2, k - 1 - k // 2), mode="edge")
    return np.convolve(pad, np.full(k, 1.0 / k), mode="valid")


def _running_mean_2d(x: np.ndarray, k: int) -> np.ndarray:
    return cv2.blur(x.astype(np.float64)[None, :], (k, 1), borderType=cv2.BORDER_REFLECT)[0]


def dot_coverage(lin: np.ndarray, core_box, margin_px: int, gain_rows: int = 15, info: dict | None = None):
    """The dot's ink coverage over a window around its smear.

    Parameters
    ----------
    lin : numpy.ndarray
        The crop in linear light.
    core_box : tuple
        ``(r0, r1, c0, c1)`` from :func:`find_dot`.
    margin_px : int
        Paper kept around the smear in the window.
    gain_rows : int
        Rows over which the row gains are smoothed (flicker bands are hundreds of rows apart).
    info : dict, optional
        Filled with what :func:`coverage_noise` needs to carry the flat field's own noise into a
        fit's uncertainty: the columns the row gains were read from, the bands' blend weights of
        the window's rows, whether the bands held an edge, the window's first column, the crop's
        width.

    Returns
    -------
    (c, window, None) or (None, None, reason)
        ``c`` is the coverage (0 on paper, about 0.95 under full ink) over ``window`` =
        ``(y0, y1, x0, x1)`` (half-open); ``window`` bounds the smear with ``margin_px`` of paper.
    """
    h, w = lin.shape
    r0, r1, c0, c1 = core_box
    y0, y1 = r0 - margin_px, r1 + margin_px + 1
    top, bottom = y0 - _BAND_ROWS, y1 + _BAND_ROWS
    region = lin[top:bottom].astype(np.float64)
    band = np.r_[0:_BAND_ROWS, region.shape[0] - _BAND_ROWS:region.shape[0]]
    m0, m1 = max(c0 - _SMEAR_PAD_PX, 0), min(c1 + _SMEAR_PAD_PX + 1, w)
    # Up to 100 columns each side: the light nearest the dot, and no more work than that.
    side = np.r_[max(0, m0 - 100):m0, m1:min(w, m1 + 100)]
    if side.size < 20:
        return None, None, "the dark region fills most of the crop: no paper beside the marker to flat-field by"
    # g(y)·b(x): alternate the row gains (from the columns beside the dot) and the column
    # profile (from the rows above and below it); medians, so grain, texture and the card's
    # slightly slanted edges do not pull them.
    g = _row_median(region[:, side[::2]])
    if not np.all(g > 0):
        return None, None, "the crop has black rows"
    nb = region.shape[0]
    above, below = slice(0, _BAND_ROWS), slice(nb - _BAND_ROWS, nb)
    # Linear in y between the bands' centres: light that falls off along a slant is followed, not
    # only what is the same in every row.
    t = ((np.arange(nb) - (_BAND_ROWS - 1) / 2.0) / (nb - _BAND_ROWS))[:, None]
    shift = None
    for _ in range(2):
        # Means (not medians: half the noise) of 9 columns: the profile's own noise is common
        # to every row of the window and would pass into the row marginal whole.
        prof = [_running_mean_2d((region[rows] / g[rows, None]).mean(axis=0), _PROFILE_COLS)
                for rows in (above, below)]
        if shift is None:
            edged = _has_edge(prof)
            shift = _profile_shift(prof[0], prof[1]) if edged else 0.0
        if not edged:
            # Paper alone: the profiles' fine structure is the bands' own texture, not the texture
            # under the dot; only the light's smooth course across the columns is common to them.
            prof = list(_quadratic_course(np.stack(prof)))
        level0 = _slanted_level(prof, t[:, 0], shift)
        if not np.all(level0 > 0):
            return None, None, "the crop has black columns above or below the marker"
        b = level0.mean(axis=0)
        # Every 2nd column: the median's noise is smoothed over the rows anyway, at half the cost.
        bright = side[::2][b[side[::2]] >= 0.6 * b[side].max()]
        if bright.size < 10:
            bright = side
        g = _running_mean(_row_median(region[:, bright] / level0[:, bright]), gain_rows)
    # Only the window's rows (between the bands) are measured: the level and coverage there alone.
    win_rows = slice(_BAND_ROWS, region.shape[0] - _BAND_ROWS)
    g_win = g[win_rows]
    level = g_win[:, None] * level0[win_rows]
    # The dot's ink takes (paper − ink) off the card paper's level, wherever the card's own edge
    # is: divide by the paper's level, a straight line through the bright columns near the dot.
    near = np.arange(m0, m1)
    paper_cols = near[b[near] >= 0.92 * b[near].max()]
    if paper_cols.size >= 10:
        slope, icpt = np.polyfit(paper_cols.astype(float), b[paper_cols], 1)
        paper = icpt + slope * np.arange(w)
    else:
        paper = np.full(w, float(b[near].max()))
    c_rows = (level - region[win_rows]) / (g_win[:, None] * paper[None, :])
    # The smear's ends along the rows: from the core outwards to where the row marginal falls
    # to 1 % of its peak (the lens' and the smear's tails end there), then the margin.
    hm = c_rows[:, m0:m1].sum(axis=0)
    hm = _running_mean(hm, 3)
    thr = 0.01 * float(hm.max())
    left, right = c0 - m0, c1 - m0
    while left > 0 and hm[left] > thr:
        left -= 1
    while right < hm.size - 1 and hm[right] > thr:
        right += 1
    x0, x1 = m0 + left - margin_px, m0 + right + margin_px + 1
    if x0 < 0 or x1 > w or (left == 0 and m0 == 0) or (right == hm.size - 1 and m1 == w):
        return None, None, (f"the marker's smear reaches the edge of the {w}×{h} crop (rows {r0}–{r1}, "
                            f"columns {m0 + left}–{m0 + right}): its length cannot be measured")
    if not np.all(paper[x0:x1] > 0):
        return None, None, "not enough paper around the marker to flat-field by"
    if info is not None:
        # The bands' own coverage over the window's columns (paper alone: its noise).
        bands = [(g[rows, None] * level0[rows, x0:x1] - region[rows, x0:x1]) / (g[rows, None] * paper[None, x0:x1])
                 for rows in (above, below)]
        info.update(gain_cols=int(bright.size), gain_rows=int(gain_rows), blend=t[win_rows, 0].copy(),
                    edged=bool(edged), x0=int(x0), width=int(w), noise=_block_noise(bands))
    return _level_residual(c_rows[:, x0:x1], info), (y0, y1, x0, x1), None


#: Largest slant of the card's edges read between the two bands (px of shift over the rows between
#: them): a 2.5° card over 250 rows is 11 px, a 30 ms rolling shutter at 1 m/s 25 px more.
_MAX_SHIFT_PX = 40.0


#: Steepest step of a band's column profile (fraction of its median level per px, after the
#: 9-column mean) from which the bands hold an edge whose slant is followed: a small card's edges
#: step by 0.77-11 % per px (every lab, harsh and clean design frame of the outside renderer), bands
#: of paper alone (texture and noise) by 0.17-0.34 % (its large card) and 0.12-0.24 % (the project's
#: simulator, default and harsh scenes).
_MIN_EDGE_STEP = 0.005


def _has_edge(prof) -> bool:
    """Whether either band's column profile holds an edge (a card's, a shadow's) to follow.

    Without one the cross-correlation of the profiles' gradients peaks at random on the paper's
    texture (-19 to +34 px on the project's simulator's paper-only frames): there is no slant to
    read, and following it costs two affine warps per pass for nothing.
    """
    return any(float(np.abs(np.diff(p)).max()) >= _MIN_EDGE_STEP * median(p) for p in prof)


def _profile_shift(above: np.ndarray, below: np.ndarray) -> float:
    """How far (px, sub-pixel) the column profile below the dot lies right of the one above it.

    The card's edges, its shadow and the paper's smeared texture slant across the rows: the card
    is turned on the rod by up to a few degrees, and a rolling shutter shears everything that
    moves (later rows further along the motion). The shift is the peak of the cross-correlation
    of the two profiles' gradients (their edges), refined by a parabola through it.
    """
    da, db = np.diff(above), np.diff(below)
    da, db = da - da.mean(), db - db.mean()
    n = 1 << int(np.ceil(np.log2(2 * da.size)))
    xc = np.fft.irfft(np.fft.rfft(db, n) * np.conj(np.fft.rfft(da, n)), n)
    lag = np.r_[0:n // 2, -(n - n // 2):0]
    ok = np.abs(lag) <= _MAX_SHIFT_PX
    i = int(np.flatnonzero(ok)[np.argmax(xc[ok])])
    if not xc[i] > 0:
        return 0.0
    y_m, y_0, y_p = xc[(i - 1) % n], xc[i], xc[(i + 1) % n]
    den = y_m - 2 * y_0 + y_p
    frac = 0.5 * (y_m - y_p) / den if den < 0 else 0.0
    return float(lag[i] + np.clip(frac, -0.5, 0.5))


def _slanted_level(prof, t: np.ndarray, shift: float) -> np.ndarray:
    """The column profile of every row: each band's profile moved along its slant to the row
    (``t`` = 0 at the upper band's centre, 1 at the lower one's), blended linearly in ``t``.

    Blending the two bands in place instead gives the rows between them a ramp made of two
    half-ramps wherever an edge slants: 2-5 % of the paper's level at a card edge's corner
    beside the smear of a fast dot under a rolling shutter, which the fit reads as a longer smear.
    """
    above, below = prof
    if abs(shift) < 0.05:
        # No slant to follow (a resting card, a global shutter): the blend in place.
        return above[None, :] * (1.0 - t)[:, None] + below[None, :] * t[:, None]
    # The upper profile moved by shift·t, the lower one by −shift·(1 − t).
    return (_shifted(above, shift * t) * (1.0 - t)[:, None] + _shifted(below, -shift * (1.0 - t)) * t[:, None])


def _shifted(profile: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """``profile(x − s)`` for each of the shifts ``s`` (one row each, linear in the row): linear
    interpolation, the end values held beyond the ends. One affine warp of the profile repeated
    down the rows (float32; OpenCV's 1/32 px interpolation steps move a card edge's ramp by
    < 2e-4 of the paper's level): a tenth of a gather's time on a 250 × 400 region."""
    rows = shifts.size
    step = float(shifts[-1] - shifts[0]) / (rows - 1) if rows > 1 else 0.0
    tiled = np.ascontiguousarray(np.broadcast_to(profile.astype(np.float32), (rows, profile.size)))
    # dst(x, y) = src(x − shifts[0] − step·y, y)
    warp = np.array([[1.0, -step, -float(shifts[0])], [0.0, 1.0, 0.0]])
    out = cv2.warpAffine(tiled, warp, (profile.size, rows), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_REPLICATE)
    return out.astype(np.float64)


#: Side of the blocks whose means measure the noise at the scale the fit sees it: JPEG's own block.
_NOISE_BLOCK = 8


def _block_noise(bands) -> float:
    """The paper's noise per pixel at the scale of blocks (``_NOISE_BLOCK`` px square), in coverage
    units: ``side × (robust spread of the block means)``, so that ``noise² × area`` is the variance
    of a mean over an area of many blocks whatever the noise's correlation within a block (JPEG,
    demosaicing, the paper's texture, sharpening). It is the per-pixel spread for white noise."""
    b = _NOISE_BLOCK
    means = []
    for band in bands:
        rows, cols = (band.shape[0] // b) * b, (band.shape[1] // b) * b
        if rows and cols:
            m = band[:rows, :cols].reshape(rows // b, b, cols // b, b).mean(axis=(1, 3))
            means.append((m - np.median(m)).ravel())
    if not means:
        return float("nan")
    m = np.concatenate(means)
    return float(b * 1.4826 * np.median(np.abs(m - np.median(m))))


def _level_residual(c: np.ndarray, info: dict | None = None) -> np.ndarray:
    """``c`` less a quadratic fitted to its paper (the ring around the smear).

    The product level leaves a smooth residue where the light is not a product of a row and
    a column function (a slanted gradient, a hot spot): ~0.5 % of the paper's level on the
    outside renderer's frames, a pedestal under both marginals that the fit reads as a longer
    smear (about 1 px at 80 px). ``info`` (optional) keeps the ring and the basis.
    """
    basis = _pedestal_normal(c)
    if info is not None:
        info["pedestal"] = basis
    if basis is None:
        return c
    ring, pa, pb, normal = basis
    rhs = pa[:3] @ (ring * c) @ pb[:, :3]   # Σ a^p b^q c
    coef = np.linalg.solve(normal, np.array([rhs[p_, q_] for p_, q_ in _POWERS]))
    return c - _quadratic(coef, pa, pb)


def _pedestal_normal(c: np.ndarray):
    """The ring around the smear (what lies 4 px beyond any coverage above 3 %, as a 0/1 float
    mask), the powers a^0..a^4 of the rows and b^0..b^4 of the columns (a, b in [-1, 1)) and the
    quadratic's normal matrix over the ring; None where the ring has under 200 pixels.

    The least squares over the ring's pixels, its sums taken as moments of the ring's mask:
    the basis is a product of powers of a (the row) and b (the column), so every sum of
    a^p·b^q over the ring is one small matrix product, with no gather of its pixels.
    """
    ink = cv2.dilate((cv2.blur(c.astype(np.float32), (5, 5)) > 0.03).astype(np.uint8), np.ones((9, 9), np.uint8))
    ring = 1.0 - ink.astype(np.float64)
    if ring.sum() < 200:
        return None
    nr, nc = c.shape
    ya = np.arange(nr) * (2.0 / nr) - 1.0
    xb = np.arange(nc) * (2.0 / nc) - 1.0
    pa, pb = np.vander(ya, 5, increasing=True).T, np.vander(xb, 5, increasing=True)   # a^0..a^4
    mom = pa @ ring @ pb                    # mom[p, q] = Σ a^p b^q over the ring
    normal = np.array([[mom[p1 + p2, q1 + q2] for p2, q2 in _POWERS] for p1, q1 in _POWERS])
    return ring, pa, pb, normal + 1e-9 * np.eye(6)


#: The quadratic's terms a^p·b^q: 1, a, b, a², ab, b².
_POWERS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))


def _quadratic(coef, pa, pb) -> np.ndarray:
    """Σ coef_i a^p_i b^q_i over the window (rows a, columns b)."""
    return sum(w * np.outer(pa[p_], pb[:, q_]) for w, (p_, q_) in zip(coef, _POWERS))


def coverage_noise(influence: np.ndarray, c: np.ndarray, sigma: float, info: dict) -> float:
    """Standard deviation of ``Σ influence · c`` (a fitted quantity's linear response to the
    coverage, ``influence`` = ∂q/∂c over the window) under the frame's noise, ``sigma`` per pixel
    (coverage units, the paper's own).

    The noise reaches ``c`` three ways, each carried through the flat field as it was made
    (:func:`dot_coverage`): the window's own pixels; the row gains (medians over
    ``info["gain_cols"]`` columns beside the dot, a running mean over ``gain_rows`` rows), whose
    error multiplies a whole row's paper, ``(1 − c)``; and the column profiles of the bands above
    and below (means over ``_BAND_ROWS`` rows and ``_PROFILE_COLS`` columns, or their quadratic
    course where they hold no edge), blended down the rows. The ring's quadratic (the pedestal
    :func:`_level_residual` takes off) removes part of each: ``influence`` is first carried back
    through it. Pixels are taken as independent; where the noise is correlated (JPEG, the
    paper's texture) ``sigma`` should be the block-scale one.
    """
    q = np.asarray(influence, dtype=float)
    basis = info["pedestal"] if "pedestal" in info else _pedestal_normal(c)
    if basis is not None:
        # The pedestal is linear in c: c − ring-fitted quadratic. Its transpose takes from q, on
        # the ring, the quadratic whose coefficients solve the normal equations for Σ basis·q.
        ring, pa, pb, normal = basis
        moments = pa[:3] @ q @ pb[:, :3]
        beta = np.linalg.solve(normal, np.array([moments[p_, q_] for p_, q_ in _POWERS]))
        q = q - ring * _quadratic(beta, pa, pb)
    var = float((q * q).sum())
    paper = q * np.clip(1.0 - c, 0.0, 1.0)
    rows = paper.sum(axis=1)
    k = max(1, int(info["gain_rows"]))
    smoothed_rows = np.convolve(rows, np.full(k, 1.0 / k), mode="full")
    var += 0.5 * np.pi / max(int(info["gain_cols"]), 1) * float((smoothed_rows ** 2).sum())
    t = np.asarray(info["blend"], dtype=float)[:, None]
    for weights in (1.0 - t, t):
        f = np.zeros(int(info["width"]))
        f[info["x0"]:info["x0"] + c.shape[1]] = (paper * weights).sum(axis=0)
        if info["edged"]:
            g = np.convolve(f, np.full(_PROFILE_COLS, 1.0 / _PROFILE_COLS), mode="full")
            var += float((g ** 2).sum()) / _BAND_ROWS
        else:
            xs = np.linspace(-1.0, 1.0, f.size)
            Xq = np.stack([np.ones_like(xs), xs, xs * xs])
            proj = Xq @ f
            var += float(proj @ np.linalg.solve(Xq @ Xq.T, proj)) / _BAND_ROWS
    return float(sigma * np.sqrt(var))
