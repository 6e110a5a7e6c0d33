"""Parameter sensitivity of the pipeline (paper §5.4, proposed but never run).

Each of the six parameters (ρ → ``prominence_alpha``, α → ``ema_alpha``,
τ → ``rope_tau``, θ → ``theta``, w_s → ``slow_window``, w_f → ``fast_window``)
is scaled by each factor one at a time, and selected pairs together. For
every variant the whole dataset is re-analysed (the crops are cut once) and
reported:

* the per-stage valid ratios (means over the images);
* the MAQ dispersion: mean over levels of the sample std of the image MAQs,
  and their mean CV;
* the restricted-range calibration (v ≤ 0.7 m/s, degree 2): RMSE on the level
  means and the leave-one-image-out CV-MAE (m/s); NaN when it cannot be fitted.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..calibration import CalibrationError, fit_inverse
from ..pipeline import analyze_rows, apply_crop, crop_box, resolve_options, to_grey
from ..pipeline.summary import image_maq, valid_ratios

__all__ = ["PARAMETERS", "DEFAULT_FACTORS", "DEFAULT_PAIRS", "variants", "scaled_values", "sensitivity_study"]

PARAMETERS = {"rho": "prominence_alpha", "alpha": "ema_alpha", "tau": "rope_tau", "theta": "theta",
              "w_s": "slow_window", "w_f": "fast_window"}
DEFAULT_FACTORS = (0.5, 0.75, 0.9, 1.1, 1.25, 1.5)
DEFAULT_PAIRS = (("alpha", "tau"), ("w_s", "w_f"), ("rho", "theta"))
_PAIR_FACTORS = (0.75, 1.25)


def variants(base, factors=DEFAULT_FACTORS, pairs=DEFAULT_PAIRS) -> list[tuple[str, dict, object]]:
    """(label, {param: factor}, options or the reason it is invalid) for the baseline, each
    single change and each pair. An out-of-range value (e.g. τ above 1) is kept with its reason."""
    out = [("baseline", {}, base)]

    def make(change: dict):
        values = scaled_values(base, change)
        try:
            return base.replace(**values)
        except (ValueError, TypeError) as exc:
            return str(exc)

    for p in PARAMETERS:
        for f in factors:
            out.append((f"{p} x{f:g}", {p: f}, make({p: f})))
    for a, b in pairs:
        for fa in _PAIR_FACTORS:
            for fb in _PAIR_FACTORS:
                out.append((f"{a} x{fa:g}, {b} x{fb:g}", {a: fa, b: fb}, make({a: fa, b: fb})))
    return out


def scaled_values(base, change: dict) -> dict:
    """``{option: base value × factor}`` rounded to 12 significant digits, so 0.8 × 1.5 is the 1.2
    a reader expects (not 1.2000000000000002) in the options, the study file and any error message."""
    return {PARAMETERS[p]: float(f"{getattr(base, PARAMETERS[p]) * f:.12g}") for p, f in change.items()}


def _calibration(velocity, maq):
    try:
        fit = fit_inverse(velocity, maq, degree=2, max_velocity=0.7)
        return fit.rmse, fit.cv_mae
    except CalibrationError:
        return math.nan, math.nan


def sensitivity_study(images, *, options=None, factors=DEFAULT_FACTORS, pairs=DEFAULT_PAIRS,
                      progress: Callable[[], object] | None = None) -> dict:
    """Re-analyse ``images`` (StudyImage list) under every variant (see module docstring)."""
    base = options if options is not None else resolve_options("reference")
    crops = []
    for im in images:
        box = crop_box(im.image.shape[1], im.image.shape[0], base)
        crops.append(to_grey(apply_crop(im.image, box)) if box.fits(im.image.shape[1], im.image.shape[0]) else None)
    velocity = np.array([im.velocity for im in images])
    levels = np.unique(np.round(velocity, 9))
    rows = []
    for label, change, opts in variants(base, factors, pairs):
        if isinstance(opts, str):
            rows.append({"label": label, "change": change, "values": scaled_values(base, change),
                         "skipped": opts})
            if progress is not None:
                for _ in crops:
                    progress()
            continue
        maq = np.full(len(crops), math.nan)
        valid = np.zeros((len(crops), 3))
        for i, grey in enumerate(crops):
            if grey is not None:
                with np.errstate(all="ignore"):
                    r = analyze_rows(grey, opts)
                maq[i] = image_maq(r.q, opts.image_maq)[0]
                v = valid_ratios(r.p, r.j_hat, r.q)
                valid[i] = [v["mape"], v["rope"], v["maq"]]
            if progress is not None:
                progress()
        sds, cvs = [], []
        for lv in levels:
            q = maq[(np.round(velocity, 9) == lv) & np.isfinite(maq)]
            if q.size >= 2:
                sds.append(q.std(ddof=1))
                if q.mean() != 0:
                    cvs.append(q.std(ddof=1) / abs(q.mean()))
        rmse, cv_mae = _calibration(velocity, maq)
        rows.append({"label": label, "change": change,
                     "values": {PARAMETERS[p]: getattr(opts, PARAMETERS[p]) for p in change},
                     "valid": dict(zip(("mape", "rope", "maq"), valid.mean(axis=0).tolist())),
                     "maq_sd_px": float(np.mean(sds)) if sds else math.nan,
                     "maq_cv": float(np.mean(cvs)) if cvs else math.nan,
                     "n_failed": int((~np.isfinite(maq)).sum()),
                     "calibration_rmse_mps": rmse, "calibration_cv_mae_mps": cv_mae})
    return {"parameters": PARAMETERS, "factors": list(factors), "pairs": [list(p) for p in pairs],
            "n_images": len(images), "variants": rows}
