"""MAQ -> velocity calibration (method spec §4.2) and the saved calibration model.

Units everywhere: velocity in m/s, MAQ in px (the image MAQ of the
pipeline, mean |q| over the valid rows).

* :func:`level_stats` groups image MAQs by velocity level.
* :func:`fit_inverse` fits the primary model ``v = sum_j a_j * qbar**j`` on
  the **level means** (MAQ regressor, velocity target), with descriptive fit
  metrics on the level means and leave-one-image-out cross-validation on
  image-level predictions.
* :func:`fit_forward` fits ``qbar = poly(v)`` (for plots).
* :func:`calibrate` runs both on the restricted subset (v <= 0.7 m/s by
  default, the paper's "07max") and on all levels ("fullrange").
* :class:`CalibrationModel` is the versioned JSON model file used by
  ``blurmeter estimate``.

Exact definitions are in ``docs/calibration.md``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from numpy.polynomial import polynomial as _P

__all__ = [
    "CalibrationError",
    "CalibrationModel",
    "CalibrationReport",
    "Estimate",
    "Estimates",
    "FitReport",
    "ForwardFit",
    "LevelStat",
    "ModelError",
    "ModelMismatchError",
    "calibrate",
    "crop_spec",
    "fit_forward",
    "fit_inverse",
    "fit_polynomial",
    "level_stats",
    "MODEL_FORMAT",
    "MODEL_VERSION",
]

#: Velocities are grouped into levels after rounding to this many decimals.
LEVEL_DECIMALS = 9
#: Tolerance added to ``max_velocity`` when selecting the restricted subset.
SUBSET_TOLERANCE = 1e-9

MODEL_FORMAT = "blurmeter-calibration"
MODEL_VERSION = 1


class CalibrationError(ValueError):
    """The data cannot support the requested fit (the message says why)."""


class ModelError(ValueError):
    """A calibration model file cannot be used (not JSON, wrong format, ...)."""


class ModelMismatchError(ValueError):
    """The pipeline settings differ from those the model was calibrated with.

    Attributes
    ----------
    differences : list of tuple
        ``(key, model_value, given_value)`` for every differing key, with
        keys ``"preset"``, ``"options.<name>"`` and ``"crop.<name>"``.
    """

    def __init__(self, differences: list[tuple[str, Any, Any]]):
        self.differences = differences
        parts = [f"{key}: model {_show(a)}, given {_show(b)}" for key, a, b in differences]
        super().__init__(
            "the pipeline settings differ from the ones the model was calibrated with ("
            + "; ".join(parts) + "). Use the model's settings (drop the overrides) or "
            "re-run 'blurmeter batch' and 'blurmeter calibrate' with the new settings")


_MISSING = object()


def _show(value) -> str:
    return "(not set)" if value is _MISSING else json.dumps(value)


# --------------------------------------------------------------------------------------------
# Level statistics
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LevelStat:
    """Statistics of one velocity level.

    Attributes
    ----------
    velocity : float
        Level velocity in m/s (rounded to 1e-9).
    n : int
        Images with a finite MAQ.
    n_total : int
        All images at the level.
    maq_mean : float
        Mean image MAQ in px over the ``n`` images (NaN if ``n == 0``).
    maq_sd : float
        Sample standard deviation (ddof 1) of the image MAQs in px (NaN if ``n < 2``).
    valid : float
        Mean MAQ valid ratio (fraction of rows, 0-1) of the level's images when
        valid ratios were given (NaN ratios ignored); otherwise ``n / n_total``.
    """

    velocity: float
    n: int
    n_total: int
    maq_mean: float
    maq_sd: float
    valid: float

    def to_dict(self) -> dict:
        return {"velocity": self.velocity, "n": self.n, "n_total": self.n_total,
                "maq_mean": self.maq_mean, "maq_sd": self.maq_sd, "valid": self.valid}


def _arrays(velocity, maq, valid=None):
    v = np.asarray(velocity, dtype=float).ravel()
    q = np.asarray(maq, dtype=float).ravel()
    if v.shape != q.shape:
        raise CalibrationError(f"velocity and maq must have the same length (got {v.size} and {q.size})")
    if valid is not None:
        w = np.asarray(valid, dtype=float).ravel()
        if w.shape != v.shape:
            raise CalibrationError(f"valid must have the same length as velocity ({w.size} vs {v.size})")
        return v, q, w
    return v, q, None


def level_stats(velocity, maq, valid=None) -> list[LevelStat]:
    """Group image MAQs by velocity level.

    Parameters
    ----------
    velocity : array_like
        Per-image velocity in m/s. Images with a non-finite velocity are ignored.
    maq : array_like
        Per-image MAQ in px; NaN marks an image without a valid MAQ.
    valid : array_like, optional
        Per-image MAQ valid ratio (0-1). When omitted, a level's ``valid`` is the
        fraction of its images with a finite MAQ.

    Returns
    -------
    list of LevelStat
        One entry per distinct velocity (rounded to 1e-9), ascending.
    """
    v, q, w = _arrays(velocity, maq, valid)
    keep = np.isfinite(v)
    v, q = v[keep], q[keep]
    w = w[keep] if w is not None else None
    keys = np.round(v, LEVEL_DECIMALS)
    out = []
    for level in np.unique(keys):
        at = keys == level
        qs = q[at]
        finite = qs[np.isfinite(qs)]
        n, n_total = int(finite.size), int(qs.size)
        mean = float(np.mean(finite)) if n else math.nan
        sd = float(np.std(finite, ddof=1)) if n >= 2 else math.nan
        if w is not None:
            ws = w[at]
            ws = ws[np.isfinite(ws)]
            ratio = float(np.mean(ws)) if ws.size else math.nan
        else:
            ratio = n / n_total
        out.append(LevelStat(float(level), n, n_total, mean, sd, ratio))
    return out


# --------------------------------------------------------------------------------------------
# Polynomial fitting
# --------------------------------------------------------------------------------------------

def fit_polynomial(x, y, degree: int) -> np.ndarray:
    """Least-squares polynomial fit.

    Parameters
    ----------
    x, y : array_like
        Finite data points of equal length.
    degree : int
        Polynomial degree (>= 0).

    Returns
    -------
    numpy.ndarray
        Coefficients in **ascending** powers: ``y ~ c[0] + c[1] x + ... + c[d] x**d``.

    Raises
    ------
    CalibrationError
        If the degree is invalid, the inputs are not finite or of unequal
        length, or there are fewer distinct ``x`` than ``degree + 1``.
    """
    if isinstance(degree, bool) or int(degree) != degree or degree < 0:
        raise CalibrationError(f"degree must be a non-negative integer, got {degree!r}")
    degree = int(degree)
    x = np.asarray(x, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if x.shape != y.shape:
        raise CalibrationError(f"x and y must have the same length (got {x.size} and {y.size})")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise CalibrationError("x and y must be finite (drop NaN points before fitting)")
    distinct = np.unique(x).size
    if distinct < degree + 1:
        raise CalibrationError(f"a degree-{degree} polynomial needs at least {degree + 1} distinct "
                               f"points, got {distinct}")
    # numpy's polyfit scales the columns internally, which keeps q**3 (~1e5 px^3)
    # well conditioned next to the constant term.
    return np.asarray(_P.polyfit(x, y, degree), dtype=float)


def _polyval(coefficients, x):
    return _P.polyval(np.asarray(x, dtype=float), np.asarray(coefficients, dtype=float))


def _metrics(y, yhat) -> tuple[float, float, float, float]:
    """(R², RMSE, MAE, SS_res) of predictions ``yhat`` against ``y``."""
    e = np.asarray(y, float) - np.asarray(yhat, float)
    ss_res = float(np.sum(e ** 2))
    ss_tot = float(np.sum((np.asarray(y, float) - np.mean(y)) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan
    return r2, float(np.sqrt(np.mean(e ** 2))), float(np.mean(np.abs(e))), ss_res


def _is_monotonic(coefficients, lo: float, hi: float) -> bool:
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return True
    d = _polyval(_P.polyder(coefficients), np.linspace(lo, hi, 201))
    return bool(np.all(d > 0) or np.all(d < 0))


# --------------------------------------------------------------------------------------------
# Inverse (primary) and forward fits
# --------------------------------------------------------------------------------------------

@dataclass
class FitReport:
    """Result of :func:`fit_inverse` (velocity in m/s, MAQ in px).

    Attributes
    ----------
    max_velocity : float or None
        Upper velocity of the subset (None: all levels).
    degree : int
    coefficients : numpy.ndarray
        Ascending powers: ``v = sum(c[j] * qbar**j)``.
    r2, rmse, mae : float
        Fit metrics on the level means (RMSE/MAE in m/s).
    cv_mae, max_error, p95_error, cv_rmse, cv_bias : float
        Leave-one-image-out metrics of image-level predictions (m/s):
        mean |e|, max |e|, 95th percentile of |e| (linear interpolation),
        sqrt(mean e²) and mean e, with e = predicted - true.
    residual_sd : float
        sqrt(SS_res / (n_levels - degree - 1)) on the level means (NaN without
        degrees of freedom).
    n_levels, n_images, n_cv : int
        Levels used, images with a finite MAQ in the subset, and images for
        which a CV prediction could be made.
    maq_range, velocity_range : tuple of float
        [min, max] of the level-mean MAQ (px) and of the level velocities (m/s).
    monotonic : bool
        Whether the fitted polynomial is strictly monotonic over ``maq_range``.
    levels : list of LevelStat
        Levels of the subset (including levels without a finite MAQ).
    cv_true, cv_maq, cv_predicted : numpy.ndarray
        Image-level CV data, one entry per image with a finite MAQ.
    """

    max_velocity: float | None
    degree: int
    coefficients: np.ndarray
    r2: float
    rmse: float
    mae: float
    cv_mae: float
    max_error: float
    p95_error: float
    cv_rmse: float
    cv_bias: float
    residual_sd: float
    n_levels: int
    n_images: int
    n_cv: int
    maq_range: tuple
    velocity_range: tuple
    monotonic: bool
    levels: list = field(default_factory=list, repr=False)
    cv_true: np.ndarray = field(default=None, repr=False)
    cv_maq: np.ndarray = field(default=None, repr=False)
    cv_predicted: np.ndarray = field(default=None, repr=False)

    def predict(self, maq) -> np.ndarray:
        """Velocity (m/s) predicted from MAQ (px) with the fitted polynomial."""
        return _polyval(self.coefficients, maq)

    def to_dict(self) -> dict:
        """Plain-JSON summary; see ``docs/calibration.md`` for every key."""
        return {
            "max_velocity": self.max_velocity,
            "degree": self.degree,
            "coefficients": [float(c) for c in self.coefficients],
            "r2": self.r2, "rmse": self.rmse, "mae": self.mae,
            "cv_mae": self.cv_mae, "max_error": self.max_error, "p95_error": self.p95_error,
            "cv_rmse": self.cv_rmse, "cv_bias": self.cv_bias,
            "residual_sd": self.residual_sd,
            "n_levels": self.n_levels, "n_images": self.n_images, "n_cv": self.n_cv,
            "maq_range": [float(x) for x in self.maq_range],
            "velocity_range": [float(x) for x in self.velocity_range],
            "monotonic": self.monotonic,
        }


def _subset(velocity, maq, max_velocity, valid=None):
    v, q, w = _arrays(velocity, maq, valid)
    keep = np.isfinite(v)
    if max_velocity is not None:
        if not math.isfinite(float(max_velocity)):
            raise CalibrationError(f"max_velocity must be a finite number in m/s, got {max_velocity!r}")
        keep &= v <= float(max_velocity) + SUBSET_TOLERANCE
    if not np.any(keep):
        where = f" with velocity <= {max_velocity} m/s" if max_velocity is not None else ""
        raise CalibrationError(f"no images{where} with a known velocity")
    return v[keep], q[keep], (w[keep] if w is not None else None)


def _subset_name(max_velocity) -> str:
    return f"v <= {max_velocity} m/s" if max_velocity is not None else "the full range"


def fit_inverse(velocity, maq, degree: int = 2, max_velocity: float | None = None) -> FitReport:
    """Fit the primary calibration ``v = sum_j a_j * qbar**j`` on level means.

    Parameters
    ----------
    velocity : array_like
        Per-image velocity in m/s (images with non-finite velocity are ignored).
    maq : array_like
        Per-image MAQ in px (NaN images are ignored).
    degree : int, default 2
    max_velocity : float, optional
        Use only images with ``v <= max_velocity + 1e-9`` (m/s); None uses all.

    Returns
    -------
    FitReport

    Notes
    -----
    Cross-validation is leave-one-image-out (method spec §4.2, §8.3): for each
    image with a finite MAQ in the subset, the level means are recomputed
    without it (a level left empty is dropped), the polynomial is refitted
    and the image's velocity is predicted from its own MAQ. If the refit is
    impossible (too few distinct level means left) that image has no CV
    prediction and is not counted in ``n_cv``.

    Raises
    ------
    CalibrationError
        If no image of the subset has a finite MAQ, or there are fewer
        distinct level means than ``degree + 1``.
    """
    v, q, _ = _subset(velocity, maq, max_velocity)
    levels = level_stats(v, q)
    used = [lv for lv in levels if lv.n > 0]
    if not used:
        raise CalibrationError(f"every image MAQ is NaN in {_subset_name(max_velocity)}: "
                               "nothing to calibrate")
    x = np.array([lv.maq_mean for lv in used])
    y = np.array([lv.velocity for lv in used])
    distinct = np.unique(x).size
    if isinstance(degree, bool) or int(degree) != degree or degree < 0:
        raise CalibrationError(f"degree must be a non-negative integer, got {degree!r}")
    degree = int(degree)
    if distinct < degree + 1:
        raise CalibrationError(
            f"{_subset_name(max_velocity)} has {len(used)} velocity level(s) with a valid MAQ "
            f"({distinct} distinct mean MAQ value(s)); a degree-{degree} fit needs at least {degree + 1}")
    coef = fit_polynomial(x, y, degree)
    r2, rmse, mae, ss_res = _metrics(y, _polyval(coef, x))
    dof = len(used) - (degree + 1)
    residual_sd = math.sqrt(ss_res / dof) if dof > 0 else math.nan

    # Leave-one-image-out CV on the images with a finite MAQ.
    finite = np.isfinite(q)
    vi, qi = v[finite], q[finite]
    keys = np.round(vi, LEVEL_DECIMALS)
    uniq = np.unique(keys)
    pred = np.full(vi.size, math.nan)
    for i in range(vi.size):
        mask = np.ones(vi.size, dtype=bool)
        mask[i] = False
        xs, ys = [], []
        for level in uniq:
            sel = mask & (keys == level)
            if np.any(sel):
                xs.append(float(np.mean(qi[sel])))
                ys.append(float(level))
        if np.unique(xs).size < degree + 1:
            continue
        pred[i] = float(_polyval(fit_polynomial(xs, ys, degree), qi[i]))
    err = pred - vi
    ok = np.isfinite(err)
    if np.any(ok):
        abs_e = np.abs(err[ok])
        cv_mae = float(np.mean(abs_e))
        max_error = float(np.max(abs_e))
        p95 = float(np.percentile(abs_e, 95))
        cv_rmse = float(np.sqrt(np.mean(err[ok] ** 2)))
        cv_bias = float(np.mean(err[ok]))
    else:
        cv_mae = max_error = p95 = cv_rmse = cv_bias = math.nan

    maq_range = (float(np.min(x)), float(np.max(x)))
    return FitReport(
        max_velocity=None if max_velocity is None else float(max_velocity),
        degree=degree, coefficients=coef, r2=r2, rmse=rmse, mae=mae,
        cv_mae=cv_mae, max_error=max_error, p95_error=p95, cv_rmse=cv_rmse, cv_bias=cv_bias,
        residual_sd=residual_sd, n_levels=len(used), n_images=int(vi.size), n_cv=int(np.sum(ok)),
        maq_range=maq_range, velocity_range=(float(np.min(y)), float(np.max(y))),
        monotonic=_is_monotonic(coef, *maq_range), levels=levels,
        cv_true=vi, cv_maq=qi, cv_predicted=pred)


@dataclass
class ForwardFit:
    """Result of :func:`fit_forward`: ``qbar [px] = sum(c[j] * v**j)``, v in m/s."""

    max_velocity: float | None
    degree: int
    coefficients: np.ndarray
    r2: float
    rmse: float
    n_levels: int

    def predict(self, velocity) -> np.ndarray:
        """Mean MAQ (px) expected at ``velocity`` (m/s)."""
        return _polyval(self.coefficients, velocity)

    def to_dict(self) -> dict:
        return {"max_velocity": self.max_velocity, "degree": self.degree,
                "coefficients": [float(c) for c in self.coefficients],
                "r2": self.r2, "rmse": self.rmse, "n_levels": self.n_levels}


def fit_forward(velocity, maq, degree: int = 2, max_velocity: float | None = None) -> ForwardFit:
    """Fit the forward model ``qbar = poly(v)`` on level means (for plots).

    Parameters
    ----------
    velocity, maq : array_like
        Per-image velocity (m/s) and MAQ (px); NaN MAQ images are ignored.
    degree : int, default 2
    max_velocity : float, optional
        Subset ``v <= max_velocity + 1e-9`` (m/s); None uses all levels.

    Returns
    -------
    ForwardFit
        Coefficients (ascending powers of v), R² and RMSE (px) on the level means.

    Raises
    ------
    CalibrationError
        Fewer levels with a finite mean MAQ than ``degree + 1``.
    """
    v, q, _ = _subset(velocity, maq, max_velocity)
    used = [lv for lv in level_stats(v, q) if lv.n > 0]
    if len(used) < int(degree) + 1:
        raise CalibrationError(f"{_subset_name(max_velocity)} has {len(used)} level(s) with a valid "
                               f"MAQ; a degree-{degree} forward fit needs at least {int(degree) + 1}")
    x = np.array([lv.velocity for lv in used])
    y = np.array([lv.maq_mean for lv in used])
    coef = fit_polynomial(x, y, degree)
    r2, rmse, _, _ = _metrics(y, _polyval(coef, x))
    return ForwardFit(None if max_velocity is None else float(max_velocity), int(degree), coef,
                      r2, rmse, len(used))


@dataclass
class CalibrationReport:
    """Both subsets of :func:`calibrate`.

    Attributes
    ----------
    restricted : FitReport or None
        Inverse fit on ``v <= max_velocity`` (None when ``max_velocity`` is None).
    full : FitReport
        Inverse fit on all levels.
    forward : dict
        ``{"restricted": ForwardFit | None, "full": ForwardFit}``.
    levels : list of LevelStat
        All levels.
    """

    restricted: FitReport | None
    full: FitReport
    forward: dict
    levels: list

    def to_dict(self) -> dict:
        return {
            "restricted": self.restricted.to_dict() if self.restricted is not None else None,
            "full": self.full.to_dict(),
            "forward": {k: (f.to_dict() if f is not None else None) for k, f in self.forward.items()},
            "levels": [lv.to_dict() for lv in self.levels],
        }


def calibrate(velocity, maq, *, degree: int = 2, max_velocity: float | None = 0.7,
              valid=None) -> CalibrationReport:
    """Fit the calibration on the restricted subset and on the full range.

    Parameters
    ----------
    velocity, maq : array_like
        Per-image velocity (m/s) and MAQ (px).
    degree : int, default 2
    max_velocity : float or None, default 0.7
        Restricted subset bound in m/s (the paper's "07max"); None skips it.
    valid : array_like, optional
        Per-image MAQ valid ratios, only used for the level table.

    Returns
    -------
    CalibrationReport

    Raises
    ------
    CalibrationError
        If either inverse fit is impossible (the message names the subset).
    """
    full = fit_inverse(velocity, maq, degree, None)
    restricted = fit_inverse(velocity, maq, degree, max_velocity) if max_velocity is not None else None
    forward = {"restricted": None, "full": None}
    for key, mv in (("full", None), ("restricted", max_velocity)):
        if key == "restricted" and max_velocity is None:
            continue
        try:
            forward[key] = fit_forward(velocity, maq, degree, mv)
        except CalibrationError:
            forward[key] = None  # the inverse fit succeeded; only the plot curve is missing
    return CalibrationReport(restricted, full, forward, level_stats(velocity, maq, valid))


# --------------------------------------------------------------------------------------------
# Model file
# --------------------------------------------------------------------------------------------

def crop_spec(options: dict) -> dict:
    """The crop *specification* in a pipeline options dict.

    Every option whose name starts with ``crop`` (for example ``crop_center``,
    ``crop_size``); a nested ``crop`` dict is flattened into it. Per-image
    crop coordinates are not part of the spec.
    """
    spec = {}
    for key, value in (options or {}).items():
        if key == "crop" and isinstance(value, dict):
            spec.update(value)
        elif key.startswith("crop"):
            spec[key] = value
    return _jsonable(spec)


def _jsonable(value):
    """Tuples become lists and numpy scalars Python numbers, as after a JSON round trip."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item") and callable(value.item) and not isinstance(value, (str, bytes)):
        return value.item()
    return value


def _pipeline_dict(pipeline) -> dict:
    """Normalise a pipeline description to ``{"preset", "options", "crop"}``.

    Accepts a dict (``{"preset", "options"[, "crop"]}``), a ``PipelineOptions``
    (anything with ``to_dict()``) or an analysis result with ``.options``.
    """
    if hasattr(pipeline, "options") and hasattr(pipeline.options, "to_dict"):
        pipeline = pipeline.options
    if hasattr(pipeline, "to_dict") and not isinstance(pipeline, dict):
        options = pipeline.to_dict()
        preset = getattr(pipeline, "preset", options.get("preset"))
        pipeline = {"preset": preset, "options": options}
    if not isinstance(pipeline, dict):
        raise TypeError(f"pipeline must be a dict or PipelineOptions, got {type(pipeline).__name__}")
    options = _jsonable(dict(pipeline.get("options") or {}))
    preset = pipeline.get("preset", options.get("preset"))
    crop = pipeline.get("crop")
    crop = _jsonable(crop) if isinstance(crop, dict) else crop_spec(options)
    return {"preset": preset, "options": options, "crop": crop}


def _same(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if math.isnan(a) and math.isnan(b):
            return True
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


@dataclass(frozen=True)
class Estimate:
    """One velocity estimate.

    Attributes
    ----------
    maq_px : float
        The image MAQ used (px).
    velocity_mps : float
        Estimated velocity (m/s); NaN when the MAQ is NaN.
    uncertainty_mps : float
        1-sigma uncertainty (m/s); see ``docs/calibration.md``.
    in_range : bool
        True when ``maq_px`` lies inside the calibrated span ``maq_range_px``.
    reason : str or None
        Why the estimate is NaN or out of range; None when in range.
    """

    maq_px: float
    velocity_mps: float
    uncertainty_mps: float
    in_range: bool
    reason: str | None = None

    def to_dict(self) -> dict:
        return {"maq_px": self.maq_px, "velocity_mps": self.velocity_mps,
                "uncertainty_mps": self.uncertainty_mps, "in_range": self.in_range,
                "reason": self.reason}


@dataclass(frozen=True)
class Estimates:
    """Vectorised estimates (arrays of equal length); ``est[i]`` is an :class:`Estimate`."""

    maq_px: np.ndarray
    velocity_mps: np.ndarray
    uncertainty_mps: np.ndarray
    in_range: np.ndarray
    reasons: tuple

    def __len__(self) -> int:
        return int(self.maq_px.size)

    def __getitem__(self, i: int) -> Estimate:
        return Estimate(float(self.maq_px[i]), float(self.velocity_mps[i]),
                        float(self.uncertainty_mps[i]), bool(self.in_range[i]), self.reasons[i])

    def __iter__(self):
        return (self[i] for i in range(len(self)))


_REQUIRED_TOP = ("format", "version", "pipeline", "model")
_REQUIRED_MODEL = ("kind", "degree", "coefficients", "maq_range_px", "velocity_range_mps",
                   "residual_sd_mps", "cv_mae_mps")


def _num(x) -> float:
    return math.nan if x is None else float(x)


class CalibrationModel:
    """A fitted inverse-polynomial calibration with the pipeline settings it belongs to.

    Build one with :meth:`from_fit`, persist with :meth:`save` / :meth:`load`.
    The file format is documented in ``docs/calibration.md``.

    Parameters
    ----------
    coefficients : sequence of float
        Ascending powers: ``v [m/s] = sum(c[j] * maq[px]**j)``.
    maq_range_px, velocity_range_mps : (float, float)
        Calibrated span of level-mean MAQ and of level velocities.
    pipeline : dict or PipelineOptions
        ``{"preset", "options", "crop"}``; ``crop`` defaults to :func:`crop_spec`.
    residual_sd_mps, cv_mae_mps, cv_rmse_mps : float
        Error figures of the fit (see :class:`FitReport`).
    metrics : dict, optional
        Other fit figures stored in the ``model`` section.
    training : dict, optional
        ``{"levels": [...], "source": ...}``.
    """

    def __init__(self, coefficients, maq_range_px, velocity_range_mps, pipeline, *,
                 residual_sd_mps=math.nan, cv_mae_mps=math.nan, cv_rmse_mps=math.nan,
                 metrics: dict | None = None, training: dict | None = None,
                 created: str | None = None, blurmeter_version: str | None = None):
        from . import __version__

        self.coefficients = np.asarray(coefficients, dtype=float)
        self.degree = int(self.coefficients.size - 1)
        self.maq_range_px = (float(maq_range_px[0]), float(maq_range_px[1]))
        self.velocity_range_mps = (float(velocity_range_mps[0]), float(velocity_range_mps[1]))
        self.pipeline = _pipeline_dict(pipeline)
        self.residual_sd_mps = _num(residual_sd_mps)
        self.cv_mae_mps = _num(cv_mae_mps)
        self.cv_rmse_mps = _num(cv_rmse_mps)
        self.metrics = dict(metrics or {})
        self.training = dict(training or {"levels": [], "source": None})
        self.created = created or datetime.now(timezone.utc).isoformat(timespec="seconds")
        self.blurmeter_version = blurmeter_version or __version__

    # -- construction ---------------------------------------------------------------------

    @classmethod
    def from_fit(cls, fit: FitReport, pipeline, *, source: str | None = None) -> "CalibrationModel":
        """Make a model from an inverse :class:`FitReport` and the pipeline that produced the MAQs."""
        metrics = {
            "subset": "full" if fit.max_velocity is None else "restricted",
            "max_velocity_mps": fit.max_velocity,
            "r2": fit.r2, "rmse_mps": fit.rmse, "mae_mps": fit.mae,
            "max_error_mps": fit.max_error, "p95_error_mps": fit.p95_error,
            "cv_bias_mps": fit.cv_bias,
            "n_levels": fit.n_levels, "n_images": fit.n_images, "n_cv": fit.n_cv,
            "monotonic": fit.monotonic,
        }
        levels = [{"velocity_mps": lv.velocity, "n": lv.n, "n_total": lv.n_total,
                   "maq_mean_px": lv.maq_mean, "maq_sd_px": lv.maq_sd, "valid": lv.valid}
                  for lv in fit.levels]
        return cls(fit.coefficients, fit.maq_range, fit.velocity_range, pipeline,
                   residual_sd_mps=fit.residual_sd, cv_mae_mps=fit.cv_mae, cv_rmse_mps=fit.cv_rmse,
                   metrics=metrics, training={"levels": levels, "source": source})

    # -- persistence ----------------------------------------------------------------------

    def to_dict(self) -> dict:
        """The JSON document (NaN is written as null by :meth:`save`)."""
        model = {
            "kind": "inverse-polynomial",
            "degree": self.degree,
            "coefficients": [float(c) for c in self.coefficients],
            "maq_range_px": list(self.maq_range_px),
            "velocity_range_mps": list(self.velocity_range_mps),
            "residual_sd_mps": self.residual_sd_mps,
            "cv_mae_mps": self.cv_mae_mps,
            "cv_rmse_mps": self.cv_rmse_mps,
        }
        for key, value in self.metrics.items():
            model.setdefault(key, value)
        return {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "created": self.created,
            "blurmeter_version": self.blurmeter_version,
            "pipeline": self.pipeline,
            "model": model,
            "training": self.training,
        }

    def save(self, path) -> Path:
        """Write the model as JSON (written to a temporary file, then renamed)."""
        from .cli._output import _clean

        path = Path(path)
        text = json.dumps(_clean(self.to_dict()), indent=2, allow_nan=False) + "\n"
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
        return path

    @classmethod
    def from_dict(cls, doc: dict, *, source: str = "model") -> "CalibrationModel":
        """Validate and build a model from its JSON document.

        Raises
        ------
        ModelError
            Wrong ``format``, a newer or invalid ``version``, missing keys
            (all named), an unknown model kind or inconsistent coefficients.
        """
        if not isinstance(doc, dict):
            raise ModelError(f"{source}: not a calibration model (top level is not a JSON object)")
        fmt = doc.get("format")
        if fmt != MODEL_FORMAT:
            raise ModelError(f"{source}: not a blurmeter calibration model "
                             f"(format {fmt!r}, expected {MODEL_FORMAT!r})")
        version = doc.get("version")
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise ModelError(f"{source}: invalid model version {version!r}")
        if version > MODEL_VERSION:
            raise ModelError(f"{source}: model file version {version} was written by a newer "
                             f"blurmeter ({doc.get('blurmeter_version', '?')}); this blurmeter reads "
                             f"version {MODEL_VERSION} and older: upgrade blurmeter")
        missing = [k for k in _REQUIRED_TOP if k not in doc]
        model = doc.get("model") if isinstance(doc.get("model"), dict) else {}
        if "model" in doc:
            missing += [f"model.{k}" for k in _REQUIRED_MODEL if k not in model]
        if not isinstance(doc.get("pipeline", {}), dict):
            missing.append("pipeline (must be an object)")
        elif "pipeline" in doc and "options" not in doc["pipeline"]:
            missing.append("pipeline.options")
        if missing:
            raise ModelError(f"{source}: model file lacks required key(s): {', '.join(missing)}")
        if model["kind"] != "inverse-polynomial":
            raise ModelError(f"{source}: unknown model kind {model['kind']!r} "
                             "(this blurmeter knows 'inverse-polynomial')")
        try:
            degree = int(model["degree"])
            coef = [float(c) for c in model["coefficients"]]
            lo, hi = (float(x) for x in model["maq_range_px"])
            vlo, vhi = (float(x) for x in model["velocity_range_mps"])
        except (TypeError, ValueError):
            raise ModelError(f"{source}: degree, coefficients, maq_range_px and velocity_range_mps "
                             "must be numbers") from None
        if len(coef) != degree + 1 or not all(math.isfinite(c) for c in coef):
            raise ModelError(f"{source}: degree {degree} needs {degree + 1} "
                             f"finite coefficients, found {model['coefficients']!r}")
        known = set(_REQUIRED_MODEL) | {"cv_rmse_mps"}
        metrics = {k: v for k, v in model.items() if k not in known}
        return cls(coef, (lo, hi), (vlo, vhi), doc["pipeline"],
                   residual_sd_mps=model.get("residual_sd_mps"), cv_mae_mps=model.get("cv_mae_mps"),
                   cv_rmse_mps=model.get("cv_rmse_mps"), metrics=metrics,
                   training=doc.get("training") or {"levels": [], "source": None},
                   created=doc.get("created"), blurmeter_version=doc.get("blurmeter_version"))

    @classmethod
    def load(cls, path) -> "CalibrationModel":
        """Read a model file written by :meth:`save`.

        Raises
        ------
        ModelError
            Missing/unreadable file, not JSON (with line and column), or any
            :meth:`from_dict` error.
        """
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ModelError(f"model file {path} does not exist") from None
        except IsADirectoryError:
            raise ModelError(f"model file {path} is a directory") from None
        except PermissionError:
            raise ModelError(f"cannot read model file {path}: permission denied") from None
        except UnicodeDecodeError:
            raise ModelError(f"{path}: not a calibration model (not UTF-8 JSON text)") from None
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ModelError(f"{path}: not JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
        return cls.from_dict(doc, source=str(path))

    # -- compatibility --------------------------------------------------------------------

    def differences(self, pipeline) -> list[tuple[str, Any, Any]]:
        """Every ``(key, model_value, given_value)`` that differs from ``pipeline``."""
        given = _pipeline_dict(pipeline)
        mine = self.pipeline
        diffs = []
        if not _same(mine["preset"], given["preset"]):
            diffs.append(("preset", mine["preset"], given["preset"]))
        crop_keys = set(mine["crop"]) | set(given["crop"])
        names = (set(mine["options"]) | set(given["options"])) - crop_keys - {"preset", "crop"}
        for key in sorted(names):
            a = mine["options"].get(key, _MISSING)
            b = given["options"].get(key, _MISSING)
            if a is _MISSING or b is _MISSING or not _same(a, b):
                diffs.append((f"options.{key}", a, b))
        for key in sorted(crop_keys):
            a = mine["crop"].get(key, _MISSING)
            b = given["crop"].get(key, _MISSING)
            if a is _MISSING or b is _MISSING or not _same(a, b):
                diffs.append((f"crop.{key}", a, b))
        return diffs

    def check_compatible(self, pipeline) -> None:
        """Raise :class:`ModelMismatchError` naming every differing setting.

        Parameters
        ----------
        pipeline : dict or PipelineOptions
            ``{"preset", "options"[, "crop"]}`` as written by ``blurmeter batch``
            in ``pipeline.json``, or a ``PipelineOptions``.
        """
        diffs = self.differences(pipeline)
        if diffs:
            raise ModelMismatchError(diffs)

    # -- estimation -----------------------------------------------------------------------

    @property
    def calibration_sd_mps(self) -> float:
        """The model's own 1-sigma error for one image (m/s).

        The leave-one-image-out CV RMSE; if it is not available, the residual
        SD of the level-mean fit; failing that, the stored in-sample RMSE.
        """
        for value in (self.cv_rmse_mps, self.residual_sd_mps, _num(self.metrics.get("rmse_mps"))):
            if math.isfinite(value):
                return value
        return math.nan

    def predict(self, maq_px) -> np.ndarray:
        """Velocity (m/s) from MAQ (px), no range check."""
        return _polyval(self.coefficients, maq_px)

    def estimate_many(self, maq_px, maq_se_px=None) -> Estimates:
        """Estimate velocities for many image MAQs.

        Parameters
        ----------
        maq_px : array_like
            Image MAQs (px); NaN gives a NaN estimate.
        maq_se_px : array_like or float, optional
            Standard error (px) of each image's MAQ, e.g. the std of the
            row |q| values divided by sqrt(number of valid rows). Adds the
            propagated term ``|dv/dq| * se`` in quadrature.

        Returns
        -------
        Estimates
        """
        q = np.atleast_1d(np.asarray(maq_px, dtype=float)).ravel()
        v = self.predict(q)
        var = np.full(q.shape, self.calibration_sd_mps ** 2)
        if maq_se_px is not None:
            se = np.broadcast_to(np.asarray(maq_se_px, dtype=float), q.shape)
            slope = _polyval(_P.polyder(self.coefficients), q) if self.degree > 0 else np.zeros_like(q)
            extra = (slope * se) ** 2
            var = var + np.where(np.isfinite(extra), extra, 0.0)
        sd = np.sqrt(var)
        lo, hi = self.maq_range_px
        finite = np.isfinite(q)
        inside = finite & (q >= lo) & (q <= hi)
        v = np.where(finite, v, math.nan)
        sd = np.where(finite, sd, math.nan)
        reasons = []
        for qq, ok in zip(q, inside):
            if not math.isfinite(qq):
                reasons.append("no valid MAQ (NaN): no row passed the pipeline's filters")
            elif not ok:
                reasons.append(f"MAQ {qq:.2f} px is outside the calibrated span "
                               f"{lo:.2f}-{hi:.2f} px: the velocity is extrapolated")
            else:
                reasons.append(None)
        return Estimates(q, v, sd, inside, tuple(reasons))

    def estimate(self, maq_px: float, maq_se_px: float | None = None) -> Estimate:
        """Estimate one velocity; see :meth:`estimate_many`."""
        return self.estimate_many([maq_px], None if maq_se_px is None else [maq_se_px])[0]

    def __repr__(self) -> str:
        coefs = ", ".join(f"{c:.6g}" for c in self.coefficients)
        return (f"CalibrationModel(degree={self.degree}, coefficients=[{coefs}], "
                f"maq_range_px={self.maq_range_px}, preset={self.pipeline['preset']!r})")
