"""Robustness ladders: the paper's additive-noise study (method spec §4.4) and four more.

Every ladder perturbs the same images step by step and re-measures them with
every estimator:

* ``noise`` (spec §4.4): C = the inverted grey crop / 255; Y = clip(C + σ_n ε, 0, 1)
  with ε ~ N(0, 1), seeded by (seed, image, level, repeat); Y is not
  re-quantised. Per realisation: σ̂ = std(Y − C) (ddof 1), MSE = mean (Y − C)²,
  PSNR = 10 log10(1 / MSE), SNR = 10 log10(mean C² / MSE).
* ``jpeg``: re-encoded at a JPEG quality (libjpeg via OpenCV).
* ``lens``: a Gaussian lens blur of σ px (defocus added after the fact).
* ``offset``: the frame shifted by dx px along the motion (edges replicated), so
  the marker sits dx px off the crop's centre.
* ``flicker``: rolling-shutter flicker bands added in linear light, gain
  1 + m sin(2π y / 333 px + φ) with a seeded phase per repeat (bands only: the
  flicker within one exposure cannot be added to a finished image; the
  simulator renders that, see docs/simulation.md).

For each (ladder, step, estimator): the mean value, the mean absolute drift
|value − clean value| in the estimator's unit and in m/s (through a degree-2
calibration of that estimator on the clean images, values clipped to the clean
span so it is never extrapolated), the failure rate (share
of not-measurable realisations), the clipped rate (share of the measured ones whose
value left the clean span by more than 5 % of it, so their m/s drift saturated at the
span's end) and, for ``maq``, the per-stage valid ratios
η (spec §4.4). Every realisation is judged by :func:`blurmeter.measurement.measure`, the
verdict of every entry point, so the failure rate is the share ``batch`` would call
``measurable=no`` (the estimator's own refusal, a marker contrast below the threshold, no
marker in the crop, a crop that holds more than the marker for ``maq``, ...); the drift
follows every value the estimator gave, so the paper's figures stay as they were.
"""

from __future__ import annotations

import math
from typing import Callable

import cv2
import numpy as np

from ..calibration import CalibrationError, fit_inverse
from ..estimators import get_estimator
from ..measurement import measure_each
from ..pipeline import apply_crop, crop_box, resolve_options, to_grey
from ..sim import encode_jpeg

__all__ = ["NOISE_LEVELS", "LADDERS", "perturb", "robustness_study"]

#: σ_n of the paper's noise ladder (spec §4.4).
NOISE_LEVELS = (0.0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.08, 0.12, 0.16, 0.20, 0.24, 0.28, 0.32, 0.36, 0.40)

#: ladder -> (steps, unit of a step, random?)
LADDERS = {
    "noise": (NOISE_LEVELS, "sigma (0-1 scale)", True),
    "jpeg": ((100, 90, 75, 60, 45, 30, 20, 10), "JPEG quality", False),
    "lens": ((0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0), "Gaussian sigma px", False),
    "offset": ((0, -40, -30, -20, -10, 10, 20, 30, 40), "px along the motion", False),
    "flicker": ((0.0, 0.02, 0.05, 0.10, 0.20, 0.30), "band depth", True),
}
_BAND_PERIOD_PX = 333.0
#: A perturbed value this far (share of the clean span) beyond the clean images' span counts as
#: saturated: its velocity was clipped to the calibration's end.
SATURATION_MARGIN = 0.05


def _srgb_to_linear(v):
    v = np.asarray(v, dtype=np.float64) / 255.0
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def _linear_to_srgb(x):
    x = np.clip(x, 0.0, 1.0)
    return 255.0 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def perturb(image: np.ndarray, ladder: str, step, rng: np.random.Generator, options) -> tuple[np.ndarray, dict]:
    """One perturbed copy of ``image`` and the ladder's own metrics (noise: σ̂, MSE, PSNR, SNR)."""
    if ladder == "noise":
        box = crop_box(image.shape[1], image.shape[0], options)
        grey = np.asarray(to_grey(image), dtype=np.float64)
        c = (255.0 - np.asarray(to_grey(apply_crop(image, box)), dtype=np.float64)) / 255.0
        y = np.clip(c + float(step) * rng.standard_normal(c.shape), 0.0, 1.0)
        e = y - c
        mse = float(np.mean(e * e))
        metrics = {"sigma_measured": float(e.std(ddof=1)), "mse": mse,
                   "psnr_db": 10 * math.log10(1.0 / mse) if mse > 0 else math.inf,
                   "snr_db": 10 * math.log10(float(np.mean(c * c)) / mse) if mse > 0 else math.inf}
        grey[box.top:box.bottom, box.left:box.right] = 255.0 * (1.0 - y)
        # Keep it off the [0, 1] scale analyze would assume for a float image whose maximum is <= 1.
        return grey, metrics
    if ladder == "jpeg":
        if int(step) >= 100:
            return image, {}
        data = np.frombuffer(encode_jpeg(np.ascontiguousarray(image), int(step)), np.uint8)
        dec = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        return (cv2.cvtColor(dec, cv2.COLOR_BGR2RGB) if dec.ndim == 3 else dec), {}
    if ladder == "lens":
        if float(step) <= 0:
            return image, {}
        return cv2.GaussianBlur(image, (0, 0), float(step), borderType=cv2.BORDER_REPLICATE), {}
    if ladder == "offset":
        if int(step) == 0:
            return image, {}
        m = np.float32([[1, 0, int(step)], [0, 1, 0]])
        return cv2.warpAffine(image, m, (image.shape[1], image.shape[0]), flags=cv2.INTER_NEAREST,
                              borderMode=cv2.BORDER_REPLICATE), {}
    if ladder == "flicker":
        if float(step) <= 0:
            return image, {}
        phase = rng.uniform(0, 2 * math.pi)
        gain = 1.0 + float(step) * np.sin(2 * math.pi * np.arange(image.shape[0]) / _BAND_PERIOD_PX + phase)
        lin = _srgb_to_linear(image) * (gain[:, None, None] if image.ndim == 3 else gain[:, None])
        return np.clip(np.floor(_linear_to_srgb(lin) + 0.5), 0, 255).astype(np.uint8), {}
    raise ValueError(f"unknown ladder {ladder!r}; choose from {', '.join(LADDERS)}")


class _Calibrator:
    """v(value) from the clean images, never extrapolated: values are clipped to the clean span
    (a polynomial far outside its span gives absurd speeds, e.g. for a noise-inflated sharpness).
    A clipped value's drift in m/s is only a lower bound, so :meth:`clips` tells which ones were."""

    def __init__(self, fit, lo: float, hi: float):
        self.fit, self.lo, self.hi = fit, lo, hi

    def __call__(self, x):
        return self.fit.predict(np.clip(x, self.lo, self.hi))

    def clips(self, x) -> bool:
        """True when ``x`` lies beyond the clean span by more than :data:`SATURATION_MARGIN` of it:
        there the m/s drift is the span's end, not the drift (a hair beyond it changes nothing)."""
        margin = SATURATION_MARGIN * (self.hi - self.lo)
        return not (self.lo - margin <= x <= self.hi + margin)


def _calibrator(velocity, values):
    try:
        fit = fit_inverse(velocity, values, degree=2, max_velocity=None)
    except CalibrationError:
        return None
    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    return _Calibrator(fit, float(finite.min()), float(finite.max()))


def _measure_all(image, ests: dict, options) -> dict:
    """Every estimator's :class:`~blurmeter.measurement.Measurement` of one image, by name."""
    return dict(zip(ests, measure_each(image, options, ests.values())))


def robustness_study(images, estimators=("maq", "blur-length"), ladders=("noise",), *, repeats: int = 10,
                     seed: int = 0, options=None, steps: dict | None = None,
                     progress: Callable[[], object] | None = None) -> dict:
    """Run the ladders on ``images`` (a list of ``StudyImage``) for every estimator.

    Returns
    -------
    dict
        ``clean``: per estimator the clean values per image; ``ladders``: per
        ladder a list of step rows ``{"step", "metrics" (noise only, means),
        "estimators": {name: {"mean_value", "drift", "drift_mps", "failure_rate",
        "no_value_rate", "n", "n_values", "clipped_rate", "valid" (maq: mean η per stage)}}}``.
        ``failure_rate``: share of the realisations :func:`~blurmeter.measurement.measure`
        calls not measurable (what ``batch`` would mark ``measurable=no``);
        ``no_value_rate``: share with no value at all (the estimator's own refusal, for
        ``maq`` no valid MAQ: the failure rate before issue 15). The drift is the value's,
        over the ``n_values`` realisations that have one, refused by a guard or not (the
        paper's noise study follows the MAQ as the noise grows). ``clipped_rate``: share of
        those whose value left the clean images' span (by more than
        :data:`SATURATION_MARGIN` of it), so their
        ``drift_mps`` is clipped to the span's end (saturated: a lower bound, not the drift).
    """
    opts = options if options is not None else resolve_options("reference")
    ests = {n: get_estimator(n, opts) for n in estimators}
    velocity = [im.velocity for im in images]
    clean = {n: [] for n in ests}
    for im in images:
        for n, m in _measure_all(im.image, ests, opts).items():
            clean[n].append(m.value)
    calib = {n: _calibrator(velocity, clean[n]) for n in ests}
    out = {"clean": clean, "velocity": velocity, "images": [im.path for im in images], "ladders": {}}
    for ladder in ladders:
        ladder_steps, unit, random = LADDERS[ladder]
        if steps and ladder in steps:
            ladder_steps = tuple(steps[ladder])
        reps = repeats if random else 1
        rows = []
        for si, step in enumerate(ladder_steps):
            acc = {n: {"values": [], "drift": [], "drift_mps": [], "fail": 0, "no_value": 0, "clipped": 0,
                       "valid": []}
                   for n in ests}
            metrics = []
            for ii, im in enumerate(images):
                for r in range(reps):
                    rng = np.random.default_rng(np.random.SeedSequence([int(seed), ii, si, r,
                                                                         list(LADDERS).index(ladder)]))
                    img, m = perturb(im.image, ladder, step, rng, opts)
                    if m:
                        metrics.append(m)
                    for n, m in _measure_all(img, ests, opts).items():
                        a = acc[n]
                        if ests[n].pipeline_value:
                            a["valid"].append([m.valid[s] for s in ("mape", "rope", "maq")])
                        a["fail"] += not m.measurable
                        value = m.value
                        if not math.isfinite(value):
                            a["no_value"] += 1
                            continue
                        a["values"].append(value)
                        c = clean[n][ii]
                        if math.isfinite(c):
                            a["drift"].append(abs(value - c))
                            if calib[n] is not None:
                                a["drift_mps"].append(abs(float(calib[n](value)) - float(calib[n](c))))
                                a["clipped"] += calib[n].clips(value)
                    if progress is not None:
                        progress()
            row = {"step": step, "estimators": {}}
            if metrics:
                row["metrics"] = {k: float(np.mean([m[k] for m in metrics])) for k in metrics[0]}
            total = len(images) * reps
            for n, a in acc.items():
                entry = {"n": total, "failure_rate": a["fail"] / total if total else math.nan,
                         "no_value_rate": a["no_value"] / total if total else math.nan,
                         "n_values": len(a["values"]),
                         "mean_value": float(np.mean(a["values"])) if a["values"] else math.nan,
                         "drift": float(np.mean(a["drift"])) if a["drift"] else math.nan,
                         "drift_mps": float(np.mean(a["drift_mps"])) if a["drift_mps"] else math.nan,
                         # Share of the m/s drifts taken at the clean span's end: a lower bound there.
                         "clipped_rate": a["clipped"] / len(a["drift_mps"]) if a["drift_mps"] else 0.0,
                         "unit": ests[n].unit}
                if a["valid"]:
                    entry["valid"] = dict(zip(("mape", "rope", "maq"), np.mean(a["valid"], axis=0).tolist()))
                row["estimators"][n] = entry
            rows.append(row)
        out["ladders"][ladder] = {"unit": unit, "repeats": reps, "steps": rows}
    return out


def study_size(n_images: int, ladders, repeats: int, steps: dict | None = None) -> int:
    """Number of perturbed images the study analyses (for progress bars)."""
    total = 0
    for ladder in ladders:
        ladder_steps, _, random = LADDERS[ladder]
        if steps and ladder in steps:
            ladder_steps = steps[ladder]
        total += len(ladder_steps) * n_images * (repeats if random else 1)
    return total
