"""Where the marker is: a round dark blob with a bright surround, and what else the crop holds.

:func:`locate_marker` finds the printed dot (resting or smeared along the motion) in a
frame or a crop. It replaces the first marker finder, which took the compact blob of
largest darkness mass below *half the frame's median*: on a rig photographed against a
dark wall the median is the wall, the dot is not darker than it by the 30 grey levels
asked, and the darkest compact thing left is the LCD module's bezel 500 px below the
card (issue 15). Here darkness is local: a candidate must be darker than its own
surround (a ring around it), so the white card around the dot is its background
whatever the wall is, and it must look like the dot:

* **round ends in both directions.** The dot, resting or smeared, is a disc, a stadium
  (disc swept along the motion) or, at the half level of a tone-mapped smear, a disc
  squeezed along the motion: every one of them is narrower near its top and bottom
  rows than at its middle row, and shorter near its left and right columns than at its
  middle column. The LCD's bezel and PCB, the rod, a card edge, a shadow band are
  rectangles or bands: full width to their last row. At 10 % of the blob's height from
  its top and bottom the dot's row width is at most 0.80 of its widest row (disc 0.60,
  a 1 m/s stadium 0.76), a blurred rectangle's 0.95 or more; hence 0.88;
* **compact**: it fills 0.55-0.93 of its bounding box (disc 0.785, stadium up to 0.87,
  a rectangle 0.95-1), with an aspect of at most 3 (the 1 m/s smear of the paper's rig
  is 1.65 times as wide as high);
* **inside the picture**: it does not touch the border (a dark wall around a card
  touches it; a dot cut by the crop's edge is not measured either);
* **neutral**, in RGB frames: ink is black, a blue LCD panel or a green PCB is not.

Of the candidates found at five grey levels between the darkest pixel and the bright
end, the one of largest contrast-weighted area (``(surround - dark) * area``) is the
marker; its centre is then measured at full resolution as the midpoint of its
half-contrast crossings along the middle row band and the middle column band: the
marker's centre at mid-exposure, for a smear of any length (a box-smeared disc is
symmetric about it).

:func:`crop_clutter` answers the other question of a crop: does it hold the marker
*alone*, as the paper's method assumes (docs/method.md)? It is the fraction of the crop
outside the marker's neighbourhood whose grey level is far from the crop's background
(a card edge with the wall beyond it, the rod, a shadow, the LCD).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ._numeric import median, numpy_lerp, percentile
from ._smear_centre import smear_centre_x, srgb_to_linear

__all__ = ["MarkerFind", "locate_marker", "crop_clutter", "ROUND_END_MAX", "CLUTTER_LEVEL"]

#: Largest row width (column height) 10 % of the blob's height (width) from its ends, as a
#: fraction of its widest row (tallest column), for a blob to count as round (see above).
ROUND_END_MAX = 0.88
#: Fill of the bounding box a round blob has (disc 0.785, stadium <= 0.87; rectangle >= 0.95).
FILL_RANGE = (0.55, 0.93)
#: Widest aspect (width / height or height / width) of the marker's blob.
MAX_ASPECT = 3.0
#: Grey levels at which candidates are cut: fractions of the way from the darkest to the bright end.
LEVELS = (0.12, 0.25, 0.4, 0.55, 0.7)
#: Fraction of the marker's contrast a pixel outside the marker must differ from the crop's
#: background by to count as clutter (vignetting and the light gradient stay below ~0.1).
CLUTTER_LEVEL = 0.3


@dataclass(frozen=True)
class MarkerFind:
    """The marker found in an image.

    Attributes
    ----------
    x, y : float
        1-based (column, row) of the marker's centre at mid-exposure (the convention of
        ``crop_center``).
    box : (int, int, int, int)
        ``(left, top, width, height)`` of its blob at half contrast, 0-based
        full-resolution px.
    surround, dark : float
        Grey levels (0..255) of the ring around the blob and of its darkest part.
    step : int
        Subsampling step the candidates were found at.
    """

    x: float
    y: float
    box: tuple
    surround: float
    dark: float
    step: int

    @property
    def contrast(self) -> float:
        """``surround - dark`` in grey levels."""
        return self.surround - self.dark


def _neutral_grey(image, step: int, max_chroma: float):
    """The subsampled grey image (float32, 0..255) and a mask of coloured (not-ink) pixels."""
    import cv2

    from .grey import to_grey

    sub = np.ascontiguousarray(image[::step, ::step])
    grey = np.asarray(to_grey(sub), dtype=np.float32)
    coloured = None
    if sub.ndim == 3 and sub.shape[2] >= 3:
        planes = cv2.split(np.ascontiguousarray(sub[:, :, :3]))
        chroma = cv2.subtract(cv2.max(cv2.max(planes[0], planes[1]), planes[2]),
                              cv2.min(cv2.min(planes[0], planes[1]), planes[2])).astype(np.float32)
        if sub.dtype == np.uint16:
            chroma /= 257.0
        elif sub.dtype.kind == "f" and float(sub.max()) <= 1.0:
            chroma *= 255.0
        coloured = cv2.GaussianBlur(chroma, (5, 5), 0) >= max_chroma
    return grey, coloured


def _round_ends(mask: np.ndarray) -> bool:
    """True when ``mask`` (a blob's bounding box) narrows towards both pairs of ends."""
    h, w = mask.shape
    if h < 5 or w < 5:
        return False
    widths, heights = mask.sum(axis=1), mask.sum(axis=0)
    k_row, k_col = max(1, int(round(0.1 * h))), max(1, int(round(0.1 * w)))
    row_end = max(widths[k_row], widths[h - 1 - k_row]) / max(1, widths.max())
    col_end = max(heights[k_col], heights[w - 1 - k_col]) / max(1, heights.max())
    return row_end <= ROUND_END_MAX and col_end <= ROUND_END_MAX


def _ring_level(smooth: np.ndarray, x0: int, y0: int, w: int, h: int) -> float:
    """Median grey level of a ring of a third of the blob's size around its bounding box."""
    pad = max(2, int(round(0.33 * max(w, h))))
    H, W = smooth.shape
    ya, yb, xa, xb = max(0, y0 - pad), min(H, y0 + h + pad), max(0, x0 - pad), min(W, x0 + w + pad)
    region = smooth[ya:yb, xa:xb]
    inner = np.zeros(region.shape, dtype=bool)
    inner[y0 - ya:y0 - ya + h, x0 - xa:x0 - xa + w] = True
    # Every other pixel: the smoothed ring's median is the same, at a quarter of the cost.
    ring = region[::2, ::2][~inner[::2, ::2]]
    return median(ring) if ring.size else math.nan


def locate_marker(image: np.ndarray, *, min_contrast: float = 30.0, max_chroma: float = 40.0,
                  step: int | None = None) -> MarkerFind | None:
    """Find the marker: a round, dark, neutral blob darker than its surround.

    Parameters
    ----------
    image : ndarray
        2-D grey or H×W×3 RGB frame or crop (uint8, uint16 or float on 0..255).
    min_contrast : float
        Least ``surround - dark`` (grey levels, 0..255 scale; for uint16 frames of the
        bits in use) of the marker.
    max_chroma : float
        RGB only: pixels whose channel spread is at least this are not ink.
    step : int, optional
        Subsampling step of the candidate search (default 1 under 200 px, up to 4).

    Returns
    -------
    MarkerFind or None
        None when nothing in the image is a round dark blob with that contrast.
    """
    import cv2

    h, w = image.shape[:2]
    white = 255.0                      # the grey level of code value 1 (to_grey's 0..255 scale)
    if image.dtype == np.uint16:
        bits = max(8, int(image.max()).bit_length())
        depth = (2 ** bits - 1) / 65535.0
        min_contrast, max_chroma = min_contrast * depth, max_chroma * depth
        white *= depth
    if step is None:
        step = max(1, min(4, min(h, w) // 200))
    grey, coloured = _neutral_grey(image, step, max_chroma)
    if grey.shape[0] < 8 or grey.shape[1] < 8:
        return None
    smooth = cv2.GaussianBlur(grey, (5, 5), 0)
    darkest = float(smooth.min())
    bright = percentile(smooth, 99)
    if bright - darkest < min_contrast:
        return None
    H, W = smooth.shape
    best, best_score = None, 0.0
    seen: set = set()
    for f in LEVELS:
        dark = smooth < darkest + f * (bright - darkest)
        if coloured is not None:
            dark &= ~coloured
        count, labels, stats, _ = cv2.connectedComponentsWithStats(dark.astype(np.uint8), connectivity=8)
        for label in range(1, count):
            x0, y0, bw, bh, area = (int(stats[label, k]) for k in (
                cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT,
                cv2.CC_STAT_AREA))
            if area < 20 or x0 == 0 or y0 == 0 or x0 + bw >= W or y0 + bh >= H:
                continue
            if max(bw, bh) > MAX_ASPECT * min(bw, bh):
                continue
            fill = area / float(bw * bh)
            if not FILL_RANGE[0] <= fill <= FILL_RANGE[1]:
                continue
            key = (x0 // 2, y0 // 2, bw // 2, bh // 2)
            if key in seen:
                continue
            seen.add(key)
            mask = labels[y0:y0 + bh, x0:x0 + bw] == label
            if not _round_ends(mask):
                continue
            surround = _ring_level(smooth, x0, y0, bw, bh)
            inside = smooth[y0:y0 + bh, x0:x0 + bw][mask]
            contrast = surround - percentile(inside, 5)
            if not contrast >= min_contrast:
                continue
            score = contrast * area
            if score > best_score:
                best, best_score = (x0, y0, bw, bh, surround), score
    if best is None:
        return None
    x0, y0, bw, bh, _ = best
    found = _refine(image, (x0 * step, y0 * step, bw * step, bh * step), step)
    return _flicker_centre(image, found, white) if found is not None else None


def _crossings(profile: np.ndarray, level: float):
    """First and last sub-pixel positions where ``profile`` crosses below/above ``level``."""
    below = np.flatnonzero(profile < level)
    if below.size == 0 or below[0] == 0 or below[-1] == profile.size - 1:
        return None
    i, j = int(below[0]), int(below[-1])
    first = i - (level - profile[i]) / (profile[i - 1] - profile[i])
    last = j + (level - profile[j]) / (profile[j + 1] - profile[j])
    return float(first), float(last)


def _rank_value(cum: np.ndarray, k: int) -> float:
    """The ``k``-th smallest (0-based) of the grey levels whose cumulative counts are ``cum``."""
    return float(np.searchsorted(cum, k, side="right"))


def _levels_median(counts: np.ndarray) -> float:
    """``np.median`` of the grey levels counted in ``counts`` (a histogram of 0..255), the same
    float: the middle value, or the mean of the two middle ones."""
    cum = np.cumsum(counts)
    n = int(cum[-1])
    if n % 2:
        return _rank_value(cum, n // 2)
    return (_rank_value(cum, n // 2 - 1) + _rank_value(cum, n // 2)) / 2.0


def _levels_percentile(counts: np.ndarray, q: float) -> float:
    """``np.percentile(values, q)`` (linear) of the grey levels counted in ``counts``, the same
    float: numpy's virtual index ``(n - 1) q / 100`` and its interpolation between the two
    order statistics around it."""
    cum = np.cumsum(counts)
    n = int(cum[-1])
    virtual = (n - 1) * (q / 100)
    lo = math.floor(virtual)
    if virtual >= n - 1:
        return _rank_value(cum, n - 1)
    return numpy_lerp(_rank_value(cum, lo), _rank_value(cum, lo + 1), virtual - lo)


def _refine(image, box, step: int) -> MarkerFind | None:
    """Centre of the blob in ``box`` (full resolution, 0-based) from its half-contrast crossings."""
    from .grey import to_grey

    left, top, width, height = box
    H, W = image.shape[:2]
    pad = max(4, int(round(0.3 * max(width, height)))) + 2 * step
    xa, xb, ya, yb = max(0, left - pad), min(W, left + width + pad), max(0, top - pad), min(H, top + height + pad)
    grey = to_grey(np.ascontiguousarray(image[ya:yb, xa:xb]))
    patch = np.asarray(grey, dtype=np.float64)
    inside = (slice(top - ya, top - ya + height), slice(left - xa, left - xa + width))
    if grey.dtype == np.uint8:
        # 8-bit grey: the ring's median and the core's 1st percentile from histograms (the
        # core is a rectangle, the ring the rest), the same floats as numpy's order statistics.
        every = np.bincount(grey.ravel(), minlength=256)
        in_core = np.bincount(np.ascontiguousarray(grey[inside]).ravel(), minlength=256)
        in_ring = every - in_core
        if not in_ring.any():
            return None
        surround, dark = _levels_median(in_ring), _levels_percentile(in_core, 1)
    else:
        inner = np.zeros(patch.shape, dtype=bool)
        inner[inside] = True
        ring = patch[~inner]
        if ring.size == 0:
            return None
        surround = float(np.median(ring))
        dark = float(np.percentile(patch[inner], 1))
    level = (surround + dark) / 2.0
    cx, cy = left - xa + width / 2.0, top - ya + height / 2.0
    # Two passes: the bands are centred on the estimate of the previous pass.
    for _ in range(2):
        band_r = max(1, int(round(height / 8)))
        band_c = max(1, int(round(width / 8)))
        r0, c0 = int(round(cy)), int(round(cx))
        row = patch[max(0, r0 - band_r): r0 + band_r + 1].mean(axis=0)
        col = patch[:, max(0, c0 - band_c): c0 + band_c + 1].mean(axis=1)
        xs, ys = _crossings(row, level), _crossings(col, level)
        if xs is None or ys is None:
            return None
        cx, cy = (xs[0] + xs[1]) / 2.0, (ys[0] + ys[1]) / 2.0
    # The box at the half level, whatever grey level the candidate was cut at.
    half = (int(math.floor(xa + xs[0])), int(math.floor(ya + ys[0])),
            max(1, int(math.ceil(xs[1] - xs[0]))), max(1, int(math.ceil(ys[1] - ys[0]))))
    return MarkerFind(x=xa + cx + 1.0, y=ya + cy + 1.0, box=half,
                      surround=surround, dark=dark, step=step)


def _flicker_centre(image, found: MarkerFind, white: float) -> MarkerFind:
    """``found`` with its centre along the motion from a fit of the smear's ramps, where the light
    was uneven over the exposure (``_smear_centre``); unchanged in steady light or at rest."""
    from .grey import to_grey

    left, top, width, height = found.box
    H, W = image.shape[:2]
    cy = int(round(found.y - 1.0))
    band = max(2, int(round(height / 10)))
    # Beyond the half-contrast box by its size: the smear's feet lie up to 2/3 of a smear
    # length outside it (the half level of a tone-mapped ramp is two-thirds up in coverage).
    reach = max(width, height)
    xa, xb = max(0, left - reach), min(W, left + width + reach)
    ya, yb = max(0, cy - band), min(H, cy + band + 1)
    if yb - ya < 3 or xb - xa < 16:
        return found
    grey = np.asarray(to_grey(np.ascontiguousarray(image[ya:yb, xa:xb])), dtype=np.float64)
    profile = srgb_to_linear(grey / white).mean(axis=0)
    fit = smear_centre_x(profile, found.x - 1.0 - xa)
    if fit is None:
        return found
    return replace(found, x=xa + fit[0] + 1.0)


def crop_clutter(grey, find: MarkerFind | None, *, level: float = CLUTTER_LEVEL) -> float:
    """Fraction of the crop, outside the marker's neighbourhood, that is not its background.

    Parameters
    ----------
    grey : ndarray, shape (M, N)
        The analysed crop, grey, 0..255.
    find : MarkerFind or None
        The marker in the crop's coordinates (:func:`locate_marker` on the crop); None: NaN.
    level : float
        A pixel is clutter when it differs from the background by more than this fraction
        of the marker's contrast.

    Returns
    -------
    float
        0 for a crop that holds the marker alone on its card; a card edge with the wall
        beyond it gives 0.05-0.5. NaN without a marker.
    """
    import cv2

    if find is None:
        return math.nan
    g = np.asarray(grey, dtype=np.float32)
    s = 2 if min(g.shape) >= 200 else 1
    sub = cv2.blur(np.ascontiguousarray(g[::s, ::s]), (5, 5))
    left, top, width, height = find.box
    # The neighbourhood: the blob and the ramps of its smear, a third of its size beyond it.
    pad = 0.35 * max(width, height)
    keep = np.ones(sub.shape, dtype=bool)
    ya, yb = int(max(0, (top - pad) / s)), int(math.ceil((top + height + pad) / s))
    xa, xb = int(max(0, (left - pad) / s)), int(math.ceil((left + width + pad) / s))
    keep[ya:yb, xa:xb] = False
    outside = sub[keep]
    if outside.size < 16:
        return 0.0
    background = find.surround
    off = np.abs(outside - background) > level * max(find.contrast, 1e-6)
    return float(off.mean())
