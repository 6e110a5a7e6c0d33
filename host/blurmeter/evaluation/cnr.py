"""Contrast-to-noise ratio before/after preprocessing and the quality loss (method spec §4.3).

Signal box: ``h_s = round(f_h·H)`` rows and ``w_s = round(f_w·W)`` columns,
centred: 1-based ``r_start = round(H/2 − h_s/2)``, ``r_end = r_start + h_s − 1``
(columns likewise), with MATLAB rounding (half away from zero); defaults
f_h = 0.3, f_w = 0.7 (paper Appendix G). Background: every other pixel.
CNR = |μ_s − μ_b| / √(½(σ_s² + σ_b²)) with sample variances.

Quality loss % = 100 (CNR_before − CNR_after) / CNR_before. The paper never
says which images "before" and "after" are (spec §4.3), so both are named
stages of the preprocessing:

* ``rgb`` — the colour crop, the three channels pooled;
* ``grey`` — the grey crop (``pipeline.to_grey``);
* ``inverted`` — 255 − grey (CNR exactly equal to ``grey``'s);
* ``zscore`` — the inverted crop with every row z-scored (the pipeline's
  normalisation; flat rows dropped), which changes the CNR a lot.

The default pair is ``rgb`` → ``inverted``. It does not reproduce the paper's
0.25–4.25 %: the inversion leaves the CNR unchanged, so the loss only compares
pooling the colour channels with weighting them into grey (0 for a neutral grey
crop). Measured on images the project did not make and on its own simulator,
it spans about −14 … +2 % (docs/evaluation.md §3, ``bench/cnr_loss.py``).
"""

from __future__ import annotations

import math

import numpy as np

from ..pipeline import apply_crop, crop_box, resolve_options, to_grey
from ..pipeline._image import as_image
from ..pipeline._numeric import matlab_round

__all__ = ["CNR_STAGES", "signal_box", "cnr", "stage_image", "quality_loss"]

CNR_STAGES = ("rgb", "grey", "inverted", "zscore")


def signal_box(height: int, width: int, fraction=(0.3, 0.7)) -> tuple[int, int, int, int]:
    """0-based half-open (r0, r1, c0, c1) of the centred signal box."""
    fh, fw = fraction
    hs = int(matlab_round(fh * height))
    ws = int(matlab_round(fw * width))
    r_start = int(matlab_round(height / 2 - hs / 2))
    c_start = int(matlab_round(width / 2 - ws / 2))
    r0, c0 = max(r_start - 1, 0), max(c_start - 1, 0)
    return r0, min(r0 + hs, height), c0, min(c0 + ws, width)


def cnr(image, fraction=(0.3, 0.7)) -> float:
    """CNR of a 2-D image, or of an H×W×C image with its channels pooled."""
    a = np.asarray(image, dtype=float)
    h, w = a.shape[:2]
    r0, r1, c0, c1 = signal_box(h, w, fraction)
    mask = np.zeros((h, w), dtype=bool)
    mask[r0:r1, c0:c1] = True
    sig, bg = a[mask], a[~mask]
    sig, bg = sig[np.isfinite(sig)], bg[np.isfinite(bg)]
    if sig.size < 2 or bg.size < 2:
        return math.nan
    denom = math.sqrt(0.5 * (sig.var(ddof=1) + bg.var(ddof=1)))
    return abs(sig.mean() - bg.mean()) / denom if denom > 0 else math.nan


def stage_image(image, stage: str, options=None) -> np.ndarray:
    """The crop of ``image`` at one preprocessing stage (see module docstring)."""
    if stage not in CNR_STAGES:
        raise ValueError(f"CNR stage must be one of {', '.join(CNR_STAGES)}, got {stage!r}")
    opts = options if options is not None else resolve_options("reference")
    img = as_image(image)
    box = crop_box(img.shape[1], img.shape[0], opts)
    crop = apply_crop(img, box)
    if stage == "rgb":
        return crop.astype(float) if crop.ndim == 3 else crop[:, :, None].astype(float)
    grey = np.asarray(to_grey(crop), dtype=float)
    if stage == "grey":
        return grey
    inv = 255.0 - grey
    if stage == "inverted":
        return inv
    sd = inv.std(axis=1, ddof=opts.zscore_ddof, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = (inv - inv.mean(axis=1, keepdims=True)) / sd
    z[~np.isfinite(z)] = np.nan
    return z


def quality_loss(image, before: str = "rgb", after: str = "inverted", *, fraction=(0.3, 0.7),
                 options=None) -> dict:
    """CNR before and after preprocessing and the loss in percent."""
    a = cnr(stage_image(image, before, options), fraction)
    b = cnr(stage_image(image, after, options), fraction)
    loss = 100.0 * (a - b) / a if math.isfinite(a) and a > 0 and math.isfinite(b) else math.nan
    return {"before": before, "after": after, "cnr_before": a, "cnr_after": b, "loss_pct": loss,
            "signal_fraction": list(fraction)}
