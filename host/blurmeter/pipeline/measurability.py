"""Is there a marker to measure? A verdict and its reason for one analysed image.

The pipeline returns a MAQ for almost any input: a pure-noise frame gives
~22 px, a crop that misses the marker ~35 px, numbers that look like a
speed. Four checks, all cheap and independent of the MAQ itself, say when
that number cannot be trusted:

1. **Marker contrast.** The crop must hold something much darker than its
   background: ``(background - dark) / noise``, with ``background`` the median
   and ``dark`` the 0.5th percentile of the crop after a 3×3 box smoothing
   (on every third pixel), and ``noise`` the robust (MAD) standard deviation
   of the differences between rows three pixels apart (the blur is horizontal,
   so row differences keep the sensor noise and lose the smear). The ratio has
   no unit and does not depend on the grey scale (8-bit, 16-bit or float).
2. **MAQ validity like the reference.** The fraction of crop rows with a MAQ
   must lie in ``[low, high] × `` the reference span: the training levels'
   validities for a model (``estimate``), the batch's median validity for a
   batch (``batch``, ``calibrate``). It runs only when that reference keeps at
   least a tenth of the rows: with fewer, counting noise swamps the band.

3. **Marker where the calibration had it.** The MAQ is measured relative to
   the crop (docs/method.md §4): a marker 20-80 px off its usual place passes
   both checks above and reads 0.42-0.46 instead of 0.57 m/s. The marker's
   column offset from the crop centre (:func:`marker_offset`, the pipeline's
   own marker finder on the crop) must lie within ``max_marker_offset_px`` of
   the reference: the span of the training images' offsets for a model
   (``estimate``), for a batch the offsets its images have at the image's
   velocity (a robust line through them, widened by their scatter: on the
   fixed crop the trailing end moves with the blur, ~20 px from 0 to 1 m/s on
   the simulated rig).
4. **A marker at all.** The same finder must find the marker: a compact dark
   blob (it fills half its bounding box, aspect at most 5, 30 grey levels
   below the background). A crop that holds the rig's LCD panel instead of the
   dot (the frame 450 rows off) passes the contrast check on the panel's dark
   pixels, often the validity band too, and reads ~0.004 m/s; the finder finds
   no blob there (NaN offset), on every seed and brightness tried, while it
   finds the dot on every centred frame from 0 to 1 m/s. This needs no
   reference, so it also runs with a model from before the offset record, and
   it is the offset check's own precondition: ``max_marker_offset_px=inf``
   turns both off.

5. **The marker alone.** The paper's MAQ is specified for a crop that holds the
   marker on its card and nothing else: every row's autocorrelation then sees the
   dot's smear. Where the crop holds a card edge with the wall beyond it, the rod, a
   shadow or the LCD, those edges enter the rows and the MAQ reads them (on the
   outside renderer's 62-85 mm cards: R² 0.28). :func:`.marker.crop_clutter` is the
   fraction of the crop, outside the marker's neighbourhood, more than 0.3 of the
   marker's contrast away from the card's grey; above ``max_clutter`` (0.02) the
   estimator that needs the marker alone (``Estimator.needs_marker_alone``: ``maq``)
   says not measurable. On the project's simulator and the outside renderer's
   paper-sized card it is 0.000 on every frame, on its small card 0.05-0.5.
6. **A speed the calibration can give** (``estimate``, the GUI: a model's judgement,
   :func:`blurmeter.measurement.estimate_with_model`). For every estimator: a value
   beyond the calibrated span by more than ``extrapolation_margin`` (0.25) of the
   span's width, a velocity beyond the calibrated velocities by that fraction of their
   span, or a velocity below zero by more than its ± is not a measurement but a
   polynomial read where it was never fitted (a resting dot gave ``laplacian`` 23.8 m/s,
   ``blur-effect`` -126 m/s): not measurable, with the reason.

Origin of the defaults (:class:`MeasurabilityOptions`): on the simulated rig
sweep (``scripts/demo.sh``) the contrast ratio is ~166 at every speed, on
noise frames 0.8-0.9 and on a crop of bare background ~4, hence 10; the
reference preset keeps 0.28-0.32 of the rows on rig frames, 0.05-0.09 on noise
and 0.03 on a crop that misses the marker, and 0.49 on a crop of the rod and
LCD, hence half to one and a half times the reference. The simulated rig's
trigger jitter is 2 px (sd) and shifting a 0.3-0.6 m/s frame by 5 px changes
its MAQ by up to 2 px (~0.04 m/s), by 10 px up to 8 px: hence 6 px (3 sd).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Subsampling step of the contrast statistics (a 401² crop gives 134² samples: ~0.3 ms).
STEP = 3

#: Coarsest blob-search step of :func:`marker_offset` (the trailing end is refined at full
#: resolution anyway): ~0.9 ms on a 401² crop against 2.3 ms at the finder's default, same
#: offset within 0.2 px on the simulated sweep.
OFFSET_STEP = 4

__all__ = ["MarkerContrast", "MeasurabilityOptions", "OffsetTrend", "Verdict", "crop_marker_facts", "judge",
           "locate_marker_in_crop", "marker_contrast", "marker_offset", "reference_span"]


@dataclass(frozen=True)
class MeasurabilityOptions:
    """Thresholds of the measurability check (see the module docstring for their origin).

    Attributes
    ----------
    min_marker_contrast : float
        Least ``(background - dark) / noise`` of the crop; 0 turns the check off.
    valid_low, valid_high : float
        The MAQ validity must lie in ``[valid_low * lo, valid_high * hi]`` for a
        reference span ``(lo, hi)``; ``valid_low=0`` and ``valid_high=inf`` turn it off.
    min_reference_valid : float
        The validity check runs only when the reference keeps at least this
        fraction of the rows (0.1: 40 rows of a 401-row crop). Below it the row
        count's own noise (about ±sqrt(n) rows) is as wide as the band, so the
        check would reject good images: the ``paper-text`` preset keeps ~0.04.
    max_marker_offset_px : float
        How far (px, along the motion) the marker may sit outside the reference
        offsets; ``inf`` turns the check off, and with it the check that the
        marker finder finds a marker at all.
    max_clutter : float
        Largest fraction of the crop outside the marker that may differ from the card
        (check 5); ``inf`` turns it off.
    extrapolation_margin : float
        How far beyond the calibrated span (as a fraction of its width) a value or a
        velocity may lie and still be given (check 6); ``inf`` turns it off.
    """

    min_marker_contrast: float = 10.0
    valid_low: float = 0.5
    valid_high: float = 1.5
    min_reference_valid: float = 0.1
    max_marker_offset_px: float = 6.0
    max_clutter: float = 0.02
    extrapolation_margin: float = 0.25

    def __post_init__(self) -> None:
        for name in ("min_marker_contrast", "valid_low", "valid_high", "min_reference_valid",
                     "max_marker_offset_px", "max_clutter", "extrapolation_margin"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or math.isnan(value) or value < 0:
                raise ValueError(f"measurability option {name} must be a number >= 0, got {value!r}")
        if self.valid_high < self.valid_low:
            raise ValueError(f"measurability: valid_high ({self.valid_high}) is below valid_low "
                             f"({self.valid_low})")

    def to_dict(self) -> dict:
        return {"min_marker_contrast": self.min_marker_contrast, "valid_low": self.valid_low,
                "valid_high": self.valid_high, "min_reference_valid": self.min_reference_valid,
                "max_marker_offset_px": self.max_marker_offset_px, "max_clutter": self.max_clutter,
                "extrapolation_margin": self.extrapolation_margin}


@dataclass(frozen=True)
class MarkerContrast:
    """Grey-level statistics of a crop (0..255 scale) and their ratio.

    Attributes
    ----------
    background, dark : float
        Median and 0.5th percentile of the smoothed crop.
    noise : float
        Robust standard deviation of the sensor noise.
    ratio : float
        ``(background - dark) / noise`` (NaN for an empty crop; inf for a noiseless one).
    """

    background: float
    dark: float
    noise: float
    ratio: float

    def to_dict(self) -> dict:
        return {"background": self.background, "dark": self.dark, "noise": self.noise,
                "ratio": self.ratio}


@dataclass(frozen=True)
class Verdict:
    """``measurable`` and, when it is not, ``reason`` (empty when measurable)."""

    measurable: bool
    reason: str = ""


def marker_contrast(grey) -> MarkerContrast:
    """Contrast of the darkest blob of a grey crop against its background and noise.

    Parameters
    ----------
    grey : ndarray, shape (M, N)
        The analysed crop, grey, on the 0..255 scale (uint8 or float), not inverted.

    Returns
    -------
    MarkerContrast
    """
    import cv2

    g = np.asarray(grey)
    if g.ndim != 2 or g.shape[0] < 6 or g.shape[1] < 6:
        return MarkerContrast(math.nan, math.nan, math.nan, math.nan)
    # Subsampled before the conversion: the same float32 values, a ninth of the pixels converted.
    sub = np.ascontiguousarray(g[::STEP, ::STEP], dtype=np.float32)
    smooth = cv2.blur(sub, (3, 3))
    flat = smooth.ravel()
    k, mid = int(0.005 * (flat.size - 1)), flat.size // 2
    dark, background = (float(x) for x in np.partition(flat, (k, mid))[[k, mid]])
    diff = np.abs(sub[1:, :] - sub[:-1, :]).ravel()
    noise = float(np.partition(diff, diff.size // 2)[diff.size // 2]) / (0.6745 * math.sqrt(2.0))
    if noise == 0.0:
        # JPEG can flatten uniform areas to identical values; fall back to the mean difference.
        noise = float(np.mean(diff)) / math.sqrt(2.0 / math.pi) / math.sqrt(2.0)
    contrast = background - dark
    ratio = contrast / noise if noise > 0 else (math.inf if contrast > 0 else 0.0)
    return MarkerContrast(background, dark, noise, float(ratio))


def marker_offset(grey, options=None, found=None) -> float:
    """Column offset (px) of the marker from the crop's centre; NaN when none is found.

    The marker is located on the crop by :func:`.crop.find_marker` with the
    anchor of ``--crop-center auto`` (``options.crop_auto``, ``crop_motion``):
    by default the resting-marker centre behind the smear's trailing end, so
    with the auto crop the offset is what the registration left over.
    Positive: right of the centre (image columns).

    Parameters
    ----------
    grey : ndarray, shape (M, N)
        The analysed crop, grey, on the 0..255 scale, not inverted.
    options : PipelineOptions, optional
    found : MarkerFind, optional
        The marker already located on this crop (:func:`locate_marker_in_crop`).
    """
    from .crop import marker_centre
    from .options import PipelineOptions

    opts = options if options is not None else PipelineOptions()
    g = np.asarray(grey)
    if g.ndim != 2 or min(g.shape) < 6:
        return math.nan
    if found is None:
        found = locate_marker_in_crop(g)
    if found is None:
        return math.nan
    centre = marker_centre(g, found, anchor=opts.crop_auto, motion=opts.crop_motion)
    return float(centre[0] - (g.shape[1] + 1) / 2.0)


def locate_marker_in_crop(grey):
    """:func:`.marker.locate_marker` on an analysed crop, at the offset check's step."""
    from .marker import locate_marker

    g = np.asarray(grey)
    if g.ndim != 2 or min(g.shape) < 6:
        return None
    return locate_marker(g, step=max(1, min(OFFSET_STEP, min(g.shape) // 100)))


def crop_marker_facts(grey, options=None) -> tuple[MarkerContrast, float, float]:
    """The crop's measurability facts, with the marker found once: its contrast statistics,
    the marker's offset from the crop centre and the crop's clutter (NaN: no marker found)."""
    from .marker import crop_clutter

    found = locate_marker_in_crop(grey)
    return marker_contrast(grey), marker_offset(grey, options, found), crop_clutter(grey, found)


def reference_span(values) -> tuple[float, float]:
    """Reference span of a batch: the median of its values (MAQ validities or marker
    offsets), twice (NaN-free values only)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (math.nan, math.nan)
    m = float(np.median(v))
    return (m, m)


def _theil_sen(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """``(slope, intercept)`` of the Theil-Sen line of ``y`` on ``x``, as
    ``scipy.stats.theilslopes(y, x)`` computes them (the same operations, so the same floats):
    the median of the pairwise slopes, and ``median(y) - slope * median(x)``. Here because
    importing scipy.stats costs a batch about a second of CPU for these few lines."""
    dx = x[:, np.newaxis] - x
    dy = y[:, np.newaxis] - y
    slopes = dy[dx > 0] / dx[dx > 0]
    slopes.sort()
    slope = np.median(slopes)
    return float(slope), float(np.median(y) - slope * np.median(x))


@dataclass(frozen=True)
class OffsetTrend:
    """The marker offset (px) a set of images has as a function of velocity.

    On the fixed crop the trailing end moves with the blur (~20 px from 0 to 1 m/s on the
    simulated rig), so one pooled span of offsets lets a resting dot shifted by 20 px pass
    as a 0.4 m/s frame. A robust (Theil-Sen) line ``intercept + slope * v`` through the
    ``(velocity, offset)`` points, widened by the 10th-90th percentile of the residuals
    (with 5 points or more; the trigger jitter), says where the marker sits *at* a speed.

    Attributes
    ----------
    intercept_px, slope_px_per_mps : float
    residual_lo_px, residual_hi_px : float
    n : int
        Points the line was drawn through.
    """

    intercept_px: float
    slope_px_per_mps: float
    residual_lo_px: float
    residual_hi_px: float
    n: int

    @classmethod
    def fit(cls, velocities, offsets) -> "OffsetTrend | None":
        """The trend of the NaN-free points (their median when a line cannot be drawn:
        fewer than 3 points or one velocity); None without any."""
        v = np.asarray(velocities, dtype=float)
        x = np.asarray(offsets, dtype=float)
        keep = np.isfinite(v) & np.isfinite(x)
        v, x = v[keep], x[keep]
        if v.size == 0:
            return None
        if v.size < 3 or np.unique(v).size < 2:
            slope, intercept = 0.0, float(np.median(x))
        else:
            slope, intercept = _theil_sen(v, x)
        lo, hi = ((float(a) for a in np.percentile(x - (intercept + slope * v), [10, 90]))
                  if v.size >= 5 else (0.0, 0.0))
        return cls(intercept, slope, lo, hi, int(v.size))

    def band(self, velocity: float, max_widening_px: float = math.inf) -> tuple[float, float]:
        """``(lo, hi)`` offsets (px) at ``velocity`` (m/s); NaN for a NaN velocity.

        ``max_widening_px`` caps how far the residual band widens the line on each side: the
        checks pass half the offset tolerance. The simulated rig's 2 px (sd) trigger jitter
        widens it by ~2.7 px; a set whose frames scatter by ±20 px (a jittered rig on the
        fixed crop) would otherwise widen it by ±16 px and let every frame through, though
        shifting a frame by 10 px moves its MAQ by up to 8 px: such frames need
        ``--crop-center auto``, and on the fixed crop they are refused.
        """
        if not math.isfinite(velocity):
            return (math.nan, math.nan)
        centre = self.intercept_px + self.slope_px_per_mps * velocity
        cap = max(0.0, max_widening_px)
        return (centre + max(self.residual_lo_px, -cap), centre + min(self.residual_hi_px, cap))

    def to_dict(self) -> dict:
        return {"intercept_px": self.intercept_px, "slope_px_per_mps": self.slope_px_per_mps,
                "residual_lo_px": self.residual_lo_px, "residual_hi_px": self.residual_hi_px,
                "n": self.n}

    @classmethod
    def from_dict(cls, d) -> "OffsetTrend | None":
        """The trend of a model file's record; None when it is missing or damaged."""
        try:
            t = cls(float(d["intercept_px"]), float(d["slope_px_per_mps"]),
                    float(d["residual_lo_px"]), float(d["residual_hi_px"]), int(d.get("n", 0)))
        except (KeyError, TypeError, ValueError):
            return None
        finite = all(math.isfinite(a) for a in (t.intercept_px, t.slope_px_per_mps,
                                                t.residual_lo_px, t.residual_hi_px))
        return t if finite and t.residual_lo_px <= t.residual_hi_px else None


def judge(maq: float, valid_maq: float, contrast: MarkerContrast | None, *,
          span: tuple[float, float] | None = None,
          options: MeasurabilityOptions | None = None, offset: float = math.nan,
          offset_span: tuple[float, float] | None = None,
          offset_source: str = "the calibration's images",
          marker_found: bool | None = None, clutter: float = math.nan,
          needs_marker_alone: bool = True, no_value: str = "no MAQ") -> Verdict:
    """The measurability verdict of one analysed image.

    Parameters
    ----------
    maq : float
        Image MAQ in px (NaN: not measurable, the pipeline's reason applies).
    valid_maq : float
        Fraction of crop rows with a MAQ (0-1).
    contrast : MarkerContrast or None
        From :func:`marker_contrast`; None skips the contrast check (unknown).
    span : (float, float), optional
        Reference validity span (training levels, or the batch median); None or
        NaN skips the validity check.
    options : MeasurabilityOptions, optional
    offset : float
        The image's marker offset, px (:func:`marker_offset`); NaN skips the offset check.
    offset_span : (float, float), optional
        Reference offsets ``(lo, hi)`` in px: the training images' range, or the
        batch's offsets at the image's velocity; None or NaN skips the offset check.
    offset_source : str
        Who the reference is, for the reason ("the calibration's images").
    marker_found : bool or None
        Whether the marker finder found a marker in the crop (a finite
        :func:`marker_offset`); False is not measurable unless
        ``max_marker_offset_px`` is inf; None (unknown, e.g. a results file
        written before the offset column) skips the check.
    clutter : float
        :func:`.marker.crop_clutter` of the crop; NaN (unknown) skips the check.
    needs_marker_alone : bool
        Whether the value needs the crop to hold the marker alone (check 5).
    no_value : str
        The reason when ``maq`` (the value) is NaN.

    Returns
    -------
    Verdict
    """
    opts = options or MeasurabilityOptions()
    if not math.isfinite(maq):
        return Verdict(False, no_value)
    if contrast is not None and opts.min_marker_contrast > 0:
        ratio = contrast.ratio
        if not (ratio >= opts.min_marker_contrast):
            # A verdict re-made from a results file knows only the ratio: no "nan" levels.
            levels = (f" (background {contrast.background:.0f}, darkest {contrast.dark:.0f} "
                      "grey levels)"
                      if math.isfinite(contrast.background) and math.isfinite(contrast.dark)
                      else "")
            return Verdict(False, f"no marker in the crop: contrast {ratio:.1f}× the noise"
                                  f"{levels}, below {opts.min_marker_contrast:g}×")
    tol = opts.max_marker_offset_px
    if marker_found is False and math.isfinite(tol):
        return Verdict(False, "the marker finder finds no marker in the crop (no round dark blob "
                              "darker than its surround: what is dark there is not the dot)")
    if (needs_marker_alone and math.isfinite(clutter) and math.isfinite(opts.max_clutter)
            and clutter > opts.max_clutter):
        return Verdict(False, f"the crop holds more than the marker: {100 * clutter:.0f} % of it "
                              "outside the marker is neither the card nor the dot (a card edge, the "
                              "rod, a shadow or the LCD), above "
                              f"{100 * opts.max_clutter:g} %; the paper's MAQ is specified for a "
                              "crop that holds the marker alone")
    if (offset_span is not None and all(math.isfinite(x) for x in offset_span)
            and math.isfinite(offset) and math.isfinite(tol)):
        lo, hi = offset_span
        away = lo - offset if offset < lo else offset - hi
        if away > tol:
            had = f"{lo:.1f} px" if lo == hi else f"{lo:.1f} to {hi:.1f} px"
            return Verdict(False, f"marker offset {offset:.1f} px is {away:.1f} px from where "
                                  f"{offset_source} had it ({had}), tolerance {tol:g} px: "
                                  "the MAQ depends on where the marker sits in the crop")
    if (span is not None and all(math.isfinite(x) for x in span) and math.isfinite(valid_maq)
            and span[0] >= opts.min_reference_valid):
        lo, hi = opts.valid_low * span[0], opts.valid_high * span[1]
        if not lo <= valid_maq <= hi:
            side = "below" if valid_maq < lo else "above"
            return Verdict(False, f"MAQ validity {valid_maq:.3f} is {side} the reference "
                                  f"{lo:.3f}-{hi:.3f} ({opts.valid_low:g}-{opts.valid_high:g}× "
                                  f"the {span[0]:.3f}-{span[1]:.3f} seen in calibration): the rows "
                                  "measured are not the marker's")
    return Verdict(True)
