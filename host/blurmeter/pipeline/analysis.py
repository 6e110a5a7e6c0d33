"""The whole per-image pipeline: crop → grey → invert → z-score → MAPE, ROPE → filter → MAQ."""

from __future__ import annotations

import math

import numpy as np

from . import _compiled
from ._image import as_image
from .crop import CropBox, apply_crop, crop_box, find_marker
from .grey import to_grey
from .maq import adaptive_filter, quantify, slope_sigma
from .mape import apply_tie_rule, autocorrelation_half, complement, prominence_threshold, second_peak
from .normalize import center_rows, flat_rows, invert
from .options import PipelineOptions, resolve_options
from .result import AnalysisResult, RowOutputs
from .rope import ema_slope, rope_threshold, steepest_step
from .summary import image_maq, stage_stats, valid_ratios

__all__ = ["analyze", "analyze_rows", "rejection_codes", "explain_nan"]

#: Rows per block of the MAPE stages (a block's ACF arrays stay in cache).
ROW_BLOCK = 201


def rejection_codes(degenerate, p, j_hat, reject_all, reject_fast, reject_sigma, over_theta,
                    q) -> np.ndarray:
    """Per-row code of the first stage that lost the row (``result.REJECTION_CODES``)."""
    m = q.shape[0]
    codes = np.full(m, "", dtype="<U20")
    # Later stages are written first so that earlier stages overwrite them.
    codes[over_theta] = "theta"
    codes[reject_sigma] = "filter-sigma"
    codes[reject_fast] = "filter-fast-trend"
    if reject_all:
        codes[:] = "filter-no-lower-peak"
    codes[np.isnan(j_hat)] = "rope-threshold"
    codes[np.isnan(p)] = "mape"
    codes[degenerate] = "degenerate"
    codes[np.isfinite(q)] = ""
    return codes


def _mape_numpy(x: np.ndarray, options: PipelineOptions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(p_first, rho, inv_std)`` by the numpy stages (``_compiled.mape_rows`` is the other way)."""
    m = x.shape[0]
    p_first, rho, inv_std = np.empty(m), np.empty(m), np.empty(m)
    # MAPE works row by row, so blocks of rows run through all of its stages while their
    # arrays are still in cache. The z-score is never formed: the normalised ACF ignores
    # the row scale, and the EMA slopes take it as a factor (normalize.center_rows).
    for start in range(0, m, ROW_BLOCK):
        stop = min(start + ROW_BLOCK, m)
        centred, inv_std[start:stop] = center_rows(x[start:stop], options.zscore_ddof, options.flat_rows)
        h = autocorrelation_half(centred, options.acf_normalization, options.compare_decimals)
        rho_b = prominence_threshold(h, options.prominence_mode, options.prominence_alpha,
                                     options.prominence_ddof, options.prominence_fixed)
        rho[start:stop] = rho_b
        p_first[start:stop] = second_peak(h, rho_b, options.prominence_definition)
    return p_first, rho, inv_std


def analyze_rows(grey: np.ndarray, options: PipelineOptions) -> RowOutputs:
    """Run the row stages on an already cropped grey image.

    Parameters
    ----------
    grey : ndarray, shape (M, N)
        Cropped grey image (uint8 or float on 0..255), not yet inverted.
    options : PipelineOptions

    Returns
    -------
    RowOutputs
    """
    x = invert(grey) if options.invert else np.asarray(grey)
    m, n_cols = x.shape
    degenerate = flat_rows(x)
    if options.flat_rows == "zero":
        degenerate = np.zeros_like(degenerate)  # zero rows run through every stage
    fast = _compiled.mape_rows(x, options)
    if fast is not None:
        p_first, rho, inv_std = fast
    else:
        p_first, rho, inv_std = _mape_numpy(x, options)
    rope_out = _compiled.rope_rows(x, options, inv_std)
    if rope_out is not None:
        j_raw, v_hat, sigma = rope_out
    else:
        s = ema_slope(x, options.ema_alpha, options.compare_decimals, scale=inv_std)
        j_raw, v_hat = steepest_step(s)
        sigma = slope_sigma(s, options.compare_decimals)
    p = apply_tie_rule(p_first, options.tie_rule, options.tie_seed)
    p_bar = complement(p, n_cols, options.complement_rule)
    j_hat, _ = rope_threshold(j_raw, v_hat, options.rope_tau, options.rope_rule)
    flt = adaptive_filter(sigma, n_cols, options)
    rejected = flt.reject_fast | flt.reject_sigma | flt.reject_all
    j_f = np.where(rejected, np.nan, j_hat)
    p_f = np.where(rejected, np.nan, p)
    pb_f = np.where(rejected, np.nan, p_bar)
    q, over = quantify(j_f, p_f, pb_f, options.theta)
    codes = rejection_codes(degenerate, p, j_hat, flt.reject_all, flt.reject_fast,
                            flt.reject_sigma, over, q)
    return RowOutputs(p=p, p_bar=p_bar, rho=rho, j_hat=j_hat, j_hat_raw=j_raw,
                      v_hat=v_hat, q=q, sigma=sigma, sigma_filled=flt.sigma_filled,
                      trend_slow=flt.trend_slow, trend_fast=flt.trend_fast, rejected_by=codes)


def explain_nan(rows: RowOutputs, options: PipelineOptions) -> str:
    """Human-readable reason why no row has a finite q."""
    codes = rows.rejected_by
    m = codes.shape[0]
    if m == 0:
        return "the crop has no rows"
    if np.all(codes == "degenerate"):
        return "all rows flat"
    live = codes != "degenerate"
    if not np.isfinite(rows.p[live]).any():
        return "MAPE found no second autocorrelation peak in any row"
    if not np.isfinite(rows.j_hat[live]).any():
        return f"the ROPE threshold ({options.rope_rule} rule) removed every row"
    if np.all(codes == "filter-no-lower-peak"):
        return "the slope std has no lower peak and empty_lower_peaks='reject-all'"
    both = live & np.isfinite(rows.p) & np.isfinite(rows.j_hat)
    if not both.any():
        return "no row has both a MAPE lag and a ROPE origin"
    if np.all(np.char.startswith(codes[both], "filter")):
        return "no row survived the adaptive filter"
    return f"no row survived the adaptive filter and the θ = {options.theta:g} px test"


def _fail(box: CropBox, options: PipelineOptions, reason: str) -> AnalysisResult:
    rows = RowOutputs.empty()
    return AnalysisResult(maq=math.nan, maq_std=math.nan,
                          valid={"mape": 0.0, "rope": 0.0, "maq": 0.0},
                          rows=rows, stats=stage_stats(rows.p, rows.j_hat, rows.q), crop=box,
                          crop_grey=np.zeros((0, 0), dtype=np.uint8), options=options, reason=reason)


def analyze(image, preset: str = "reference", *, options: PipelineOptions | None = None,
            **overrides) -> AnalysisResult:
    """Measure the motion blur of one image with MAPE–ROPE–MAQ.

    Parameters
    ----------
    image : ndarray
        2-D grey or H×W×3 RGB (RGB channel order; H×W×4 RGBA loses alpha),
        uint8 or float. A float image with maximum <= 1 is read as [0, 1],
        otherwise as [0, 255]; integer images must hold 0..255.
    preset : str
        ``"reference"`` (default) or ``"paper-text"``; ignored when ``options`` is given.
    options : PipelineOptions, optional
        Fully resolved options (``overrides`` are applied on top).
    **overrides
        Individual options, e.g. ``theta=30`` or ``crop_center="auto"``.

    Returns
    -------
    AnalysisResult
        ``maq`` is NaN with a ``reason`` for degenerate input (crop outside
        the image, no marker, flat rows, every row rejected); this function
        does not raise for those. Its marker facts (``marker``, ``marker_offset_px``,
        ``marker_clutter``) are computed when first read.

    Raises
    ------
    TypeError, ValueError
        The input is not an image array (wrong dtype, shape or values) or an
        option name/value is invalid.
    """
    if options is None:
        opts = resolve_options(preset, **overrides)
    elif not isinstance(options, PipelineOptions):
        raise TypeError(f"options must be PipelineOptions, got {type(options).__name__}")
    else:
        opts = options.replace(**overrides) if overrides else options
    img = as_image(image)
    h, w = img.shape[:2]
    center = None
    if opts.crop_center == "auto":
        center = find_marker(img, anchor=opts.crop_auto, motion=opts.crop_motion)
        if center is None:
            size = opts.crop_size
            width, height = (size, size) if isinstance(size, int) else size
            return _fail(CropBox(0, 0, width, height), opts, "no marker found")
    box = crop_box(w, h, opts, center)
    if not box.fits(w, h):
        if w < box.width or h < box.height:
            reason = f"image {w}×{h} is smaller than the {box.width}×{box.height} crop"
        else:
            reason = (f"the {box.width}×{box.height} crop at {box.describe()} runs outside "
                      f"the {w}×{h} image")
        return _fail(box, opts, reason)
    # Per-pixel grey conversion commutes with cropping (D15): crop the colour frame first.
    grey = to_grey(apply_crop(img, box))
    with np.errstate(all="ignore"):
        rows = analyze_rows(grey, opts)
    maq, maq_std = image_maq(rows.q, opts.image_maq)
    crop_grey = grey if grey.dtype == np.uint8 else np.clip(np.floor(grey + 0.5), 0, 255).astype(np.uint8)
    # The marker's facts (contrast, finder, clutter) are the result's to compute when read,
    # from a crop the caller cannot change in the meantime (a grey frame's crop is a view).
    facts_grey = grey.copy() if np.may_share_memory(grey, image) else grey
    return AnalysisResult(maq=maq, maq_std=maq_std, valid=valid_ratios(rows.p, rows.j_hat, rows.q),
                          rows=rows, stats=stage_stats(rows.p, rows.j_hat, rows.q), crop=box,
                          crop_grey=crop_grey, options=opts,
                          reason=None if math.isfinite(maq) else explain_nan(rows, opts),
                          facts_grey=facts_grey)
