"""Level statistics and the polynomial fits of the calibration (method spec §4.2).

Units everywhere: velocity in m/s, MAQ in px (the image MAQ of the
pipeline, mean |q| over the valid rows).

* :func:`level_stats` groups image MAQs by velocity level.
* :func:`fit_inverse` fits the primary model ``v = sum_j a_j * qbar**j`` on
  the **level means** (MAQ regressor, velocity target), with descriptive fit
  metrics on the level means and leave-one-image-out cross-validation on
  image-level predictions.
* :func:`fit_forward` fits ``qbar = poly(v)`` (for plots).

Exact definitions are in ``docs/calibration.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import polynomial as _P

from ._poly import is_monotonic as _is_monotonic
from ._poly import metrics as _metrics
from ._poly import polyval as _polyval

#: Velocities are grouped into levels after rounding to this many decimals.
LEVEL_DECIMALS = 9
#: Tolerance added to ``max_velocity`` when selecting the restricted subset.
SUBSET_TOLERANCE = 1e-9


class CalibrationError(ValueError):
    """The data cannot support the requested fit (the message says why)."""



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
        Mean MAQ valid ratio (fraction of rows, 0-1) of the level's images that
        have a finite MAQ, when valid ratios were given (NaN ratios ignored; NaN
        when no image has a MAQ); otherwise ``n / n_total``.
    nominal : float
        The level's key (m/s, rounded to 1e-9): the nominal level when the velocities are
        measured references grouped by ``level``; else the velocity itself.
    velocity_u : float
        Standard uncertainty of the level's reference velocity (m/s): the root mean square
        of the images' reference uncertainties (those with a finite MAQ; 0 when none given).
    """

    velocity: float
    n: int
    n_total: int
    maq_mean: float
    maq_sd: float
    valid: float
    nominal: float = math.nan
    velocity_u: float = 0.0

    def to_dict(self) -> dict:
        return {"velocity": self.velocity, "n": self.n, "n_total": self.n_total,
                "maq_mean": self.maq_mean, "maq_sd": self.maq_sd, "valid": self.valid,
                "nominal": self.nominal, "velocity_u": self.velocity_u}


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


def _per_image(name: str, values, like: np.ndarray) -> np.ndarray | None:
    if values is None:
        return None
    x = np.asarray(values, dtype=float).ravel()
    if x.shape != like.shape:
        raise CalibrationError(f"{name} must have the same length as velocity ({x.size} vs {like.size})")
    return x


def _level_velocity(v: np.ndarray, q: np.ndarray, key: float, grouped: bool) -> float:
    """A level's velocity: its key (one velocity per level), or the mean measured reference of
    the images that enter its mean MAQ (all of the level's when none has a MAQ)."""
    if not grouped:
        return float(key)
    finite = np.isfinite(q)
    return float(np.mean(v[finite] if np.any(finite) else v))


def _rms(u: np.ndarray) -> float:
    u = np.where(np.isfinite(u), u, 0.0)
    return float(np.sqrt(np.mean(u ** 2))) if u.size else 0.0


def level_stats(velocity, maq, valid=None, *, level=None, velocity_u=None) -> list[LevelStat]:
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
    level : array_like, optional
        Per-image level key (m/s, the nominal level) when ``velocity`` holds measured
        reference speeds: images are grouped by it, and a level's velocity is the mean
        reference of its images with a finite MAQ. None: grouped by ``velocity`` itself.
    velocity_u : array_like, optional
        Per-image standard uncertainty of ``velocity`` (m/s; NaN counts as 0).

    Returns
    -------
    list of LevelStat
        One entry per distinct level (rounded to 1e-9), ascending.
    """
    v, q, w = _arrays(velocity, maq, valid)
    key = _per_image("level", level, v)
    u = _per_image("velocity_u", velocity_u, v)
    keep = np.isfinite(v) if key is None else np.isfinite(v) & np.isfinite(key)
    v, q = v[keep], q[keep]
    w = w[keep] if w is not None else None
    u = u[keep] if u is not None else np.zeros(v.size)
    keys = np.round(v if key is None else key[keep], LEVEL_DECIMALS)
    out = []
    for level in np.unique(keys):
        at = keys == level
        qs = q[at]
        finite = qs[np.isfinite(qs)]
        n, n_total = int(finite.size), int(qs.size)
        mean = float(np.mean(finite)) if n else math.nan
        sd = float(np.std(finite, ddof=1)) if n >= 2 else math.nan
        if w is not None:
            # The validity of the images that have a MAQ: a failed image's ratio (often 0)
            # would drag the level down and say nothing about the rows that were measured.
            ws = w[at][np.isfinite(qs)]
            ws = ws[np.isfinite(ws)]
            ratio = float(np.mean(ws)) if ws.size else math.nan
        else:
            ratio = n / n_total
        finite_at = np.isfinite(qs)
        out.append(LevelStat(_level_velocity(v[at], qs, level, key is not None), n, n_total, mean, sd,
                             ratio, nominal=float(level),
                             velocity_u=_rms(u[at][finite_at] if n else u[at])))
    return out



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
    reference_u : float
        Root mean square of the fitted levels' reference uncertainties (m/s): the part of the
        response's error that is the reference's own (0 for nominal velocities).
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
    reference_u: float = 0.0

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
            "reference_u": self.reference_u,
        }


def _subset(velocity, maq, max_velocity, valid=None, level=None, velocity_u=None):
    """The images of the subset, as ``(v, q, w, level, u)``; the bound applies to the level
    key when there is one (a 0.7 m/s level measured at 0.7004 m/s stays in "07max")."""
    v, q, w = _arrays(velocity, maq, valid)
    key = _per_image("level", level, v)
    u = _per_image("velocity_u", velocity_u, v)
    keep = np.isfinite(v) if key is None else np.isfinite(v) & np.isfinite(key)
    if max_velocity is not None:
        if not math.isfinite(float(max_velocity)):
            raise CalibrationError(f"max_velocity must be a finite number in m/s, got {max_velocity!r}")
        keep &= (v if key is None else key) <= float(max_velocity) + SUBSET_TOLERANCE
    if not np.any(keep):
        where = f" with velocity <= {max_velocity} m/s" if max_velocity is not None else ""
        raise CalibrationError(f"no images{where} with a known velocity")
    return (v[keep], q[keep], (w[keep] if w is not None else None),
            (key[keep] if key is not None else None), (u[keep] if u is not None else None))


def _subset_name(max_velocity) -> str:
    return f"v <= {max_velocity} m/s" if max_velocity is not None else "the full range"


def fit_inverse(velocity, maq, degree: int = 2, max_velocity: float | None = None, *,
                valid=None, level=None, velocity_u=None) -> FitReport:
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
    valid : array_like, optional
        Per-image MAQ validity (0-1), for the levels' ``valid`` (see :func:`level_stats`).
    level, velocity_u : array_like, optional
        Per-image nominal level and reference uncertainty when ``velocity`` holds measured
        reference speeds (see :func:`level_stats`): each level's point is (mean MAQ, mean
        reference), the subset bound applies to the nominal level, and the CV compares each
        image's prediction with its own reference.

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
    v, q, w, key, u = _subset(velocity, maq, max_velocity, valid, level, velocity_u)
    levels = level_stats(v, q, w, level=key, velocity_u=u)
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
    keys = np.round(vi if key is None else key[finite], LEVEL_DECIMALS)
    uniq = np.unique(keys)
    # Leaving one image out moves the mean of its own level only: the others are computed
    # once (over the same elements in the same order, so to the same floats).
    members = [np.flatnonzero(keys == lv_key) for lv_key in uniq]
    all_x = [float(np.mean(qi[g])) for g in members]
    all_y = [float(k) if key is None else float(np.mean(vi[g])) for k, g in zip(uniq, members)]
    level_of = np.empty(vi.size, dtype=int)
    for j, g in enumerate(members):
        level_of[g] = j
    pred = np.full(vi.size, math.nan)
    for i in range(vi.size):
        j = int(level_of[i])
        rest = members[j][members[j] != i]
        xs, ys = list(all_x), list(all_y)
        if rest.size:
            xs[j] = float(np.mean(qi[rest]))
            ys[j] = float(uniq[j]) if key is None else float(np.mean(vi[rest]))
        else:
            del xs[j], ys[j]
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
        cv_true=vi, cv_maq=qi, cv_predicted=pred,
        reference_u=_rms(np.array([lv.velocity_u for lv in used])))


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


def fit_forward(velocity, maq, degree: int = 2, max_velocity: float | None = None, *,
                level=None) -> ForwardFit:
    """Fit the forward model ``qbar = poly(v)`` on level means (for plots).

    Parameters
    ----------
    velocity, maq : array_like
        Per-image velocity (m/s) and MAQ (px); NaN MAQ images are ignored.
    degree : int, default 2
    max_velocity : float, optional
        Subset ``v <= max_velocity + 1e-9`` (m/s); None uses all levels.
    level : array_like, optional
        Per-image nominal level when ``velocity`` holds measured references (:func:`level_stats`).

    Returns
    -------
    ForwardFit
        Coefficients (ascending powers of v), R² and RMSE (px) on the level means.

    Raises
    ------
    CalibrationError
        Fewer levels with a finite mean MAQ than ``degree + 1``.
    """
    v, q, _, key, _ = _subset(velocity, maq, max_velocity, level=level)
    used = [lv for lv in level_stats(v, q, level=key) if lv.n > 0]
    if len(used) < int(degree) + 1:
        raise CalibrationError(f"{_subset_name(max_velocity)} has {len(used)} level(s) with a valid "
                               f"MAQ; a degree-{degree} forward fit needs at least {int(degree) + 1}")
    x = np.array([lv.velocity for lv in used])
    y = np.array([lv.maq_mean for lv in used])
    coef = fit_polynomial(x, y, degree)
    r2, rmse, _, _ = _metrics(y, _polyval(coef, x))
    return ForwardFit(None if max_velocity is None else float(max_velocity), int(degree), coef,
                      r2, rmse, len(used))

