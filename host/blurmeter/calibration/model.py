"""The saved calibration model: a versioned JSON file, used by ``blurmeter estimate``.

The file format is documented in ``docs/calibration.md``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from numpy.polynomial import polynomial as _P

from .._jsonsafe import clean
from ._pipeline import _MISSING, _pipeline_dict, _same, _show
from ._poly import polyval as _polyval
from .fitting import FitReport

MODEL_FORMAT = "blurmeter-calibration"
MODEL_VERSION = 1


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


class EstimatorMismatchError(ModelMismatchError):
    """The values were measured by another estimator than the one the model was calibrated on."""

    def __init__(self, model_estimator: str, given: str):
        self.differences = [("estimator", model_estimator, given)]
        ValueError.__init__(
            self, f"the model was calibrated on '{model_estimator}' values, not '{given}' values: a "
            f"calibration maps one estimator's scale to velocity and means nothing for another's. "
            f"Use --estimator {model_estimator}, or calibrate a model on {given} values")


class EstimatorParamsMismatchError(EstimatorMismatchError):
    """The estimator's parameters differ from those the model's values were measured with."""

    def __init__(self, name: str, differences: list[tuple[str, Any, Any]]):
        self.differences = [(f"params.{key}", a, b) for key, a, b in differences]
        parts = [f"{key}: model {_show(a)}, given {_show(b)}" for key, a, b in differences]
        ValueError.__init__(
            self, f"the {name} parameters differ from the ones the model's values were measured with ("
            + "; ".join(parts) + "): the calibration maps only values measured as its own were. Drop "
            "them to measure with the model's, or re-run 'blurmeter batch' and 'blurmeter calibrate' "
            "with the new parameters")


class EstimatorRevisionError(ModelError):
    """The model's values came from another revision of its estimator than the installed one."""

    def __init__(self, source: str, name: str, model_revision: int, installed: int, note: str = ""):
        self.model_revision, self.installed_revision = model_revision, installed
        why = f" ({note})" if note else ""
        super().__init__(
            f"{source}: the model was made with {name} revision {model_revision}; this blurmeter's "
            f"{name} is revision {installed}{why}, so its values are on another scale and the "
            f"calibration does not apply to them: re-run 'blurmeter batch' and 'blurmeter calibrate' "
            f"(or a session) to make a revision-{installed} model")


#: The estimator of a model file without an ``estimator`` section (written before estimators existed).
LEGACY_ESTIMATOR = {"name": "maq", "unit": "px", "params": {}}
#: The revision of an estimator recorded without one (written before revisions existed).
LEGACY_REVISION = 1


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


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


#: Recorded numbers a model may carry; null stands for NaN (not computable).
_OPTIONAL_NUMBERS = ("residual_sd_mps", "cv_mae_mps", "cv_rmse_mps", "max_velocity_mps", "r2",
                     "rmse_mps", "mae_mps", "max_error_mps", "p95_error_mps", "cv_bias_mps",
                     "reference_u_mps")
#: What a model without ``model.velocity_source`` was fitted on (written before references existed).
LEGACY_VELOCITY_SOURCE = "nominal"
_OPTIONAL_COUNTS = ("n_levels", "n_images", "n_cv")


def _damaged_records(model: dict, training, degree: int) -> list[str]:
    """What is wrong with the optional records of a model document (empty: nothing).

    Each of these feeds the ± or the measurability check; a value of the wrong type
    would either end in a traceback or silently turn a check off.
    """
    bad = []
    for key in _OPTIONAL_NUMBERS:
        if model.get(key) is not None and not _is_number(model[key]):
            bad.append(f"model.{key} must be a number or null, found {model[key]!r}")
    for key in _OPTIONAL_COUNTS:
        value = model.get(key)
        if value is not None and not (isinstance(value, int) and not isinstance(value, bool)
                                      and value >= 0):
            bad.append(f"model.{key} must be a count, found {value!r}")
    if "monotonic" in model and not isinstance(model["monotonic"], bool):
        bad.append(f"model.monotonic must be true or false, found {model['monotonic']!r}")
    design = model.get("fit_maq_px")
    if design is not None and not (isinstance(design, list) and len(design) >= degree + 1
                                   and all(_is_number(x) and math.isfinite(x) for x in design)):
        bad.append(f"model.fit_maq_px must list at least {degree + 1} finite MAQs (px), "
                   f"found {design!r}")
    source = model.get("velocity_source")
    if source is not None and source not in ("reference", "nominal"):
        bad.append(f"model.velocity_source must be \"reference\" or \"nominal\", found {source!r}")
    ref_u = model.get("fit_reference_u_mps")
    if ref_u is not None and isinstance(design, list) and not (
            isinstance(ref_u, list) and len(ref_u) == len(design)
            and all(_is_number(x) and math.isfinite(x) and x >= 0 for x in ref_u)):
        # A damaged list would silently narrow the ± of every estimate.
        bad.append("model.fit_reference_u_mps must list one uncertainty >= 0 (m/s) per "
                   f"model.fit_maq_px entry, found {ref_u!r}")
    if _is_number(model.get("reference_u_mps")) and model["reference_u_mps"] < 0:
        bad.append(f"model.reference_u_mps must be >= 0, found {model['reference_u_mps']!r}")
    if training is None:
        return bad
    if not isinstance(training, dict):
        return bad + [f"training must be an object, found {training!r}"]
    span = training.get("valid_maq_span")
    if span is not None and not (isinstance(span, list) and len(span) == 2
                                 and all(_is_number(x) and 0.0 <= x <= 1.0 for x in span)
                                 and span[0] <= span[1]):
        bad.append("training.valid_maq_span must be [low, high] fractions of rows with "
                   f"0 <= low <= high <= 1, found {span!r}")
    offsets = training.get("marker_offset_px")
    if offsets is not None and not (
            isinstance(offsets, dict)
            and all(_is_number(offsets.get(k)) and math.isfinite(offsets[k])
                    for k in ("min", "max", "median"))
            and offsets["min"] <= offsets["median"] <= offsets["max"]):
        bad.append("training.marker_offset_px must be {\"min\", \"median\", \"max\"} offsets in px "
                   f"with min <= median <= max, found {offsets!r}")
    fmt = training.get("image_format")
    if fmt is not None and not isinstance(fmt, str):
        bad.append(f"training.image_format must be a format name, found {fmt!r}")
    return bad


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
                 created: str | None = None, blurmeter_version: str | None = None,
                 estimator: dict | None = None):
        from .. import __version__

        est = dict(LEGACY_ESTIMATOR if estimator is None else estimator)
        if not isinstance(est.get("name"), str) or not est["name"]:
            raise ModelError(f"estimator must name the estimator, got {estimator!r}")
        revision = est.get("revision", LEGACY_REVISION)
        if isinstance(revision, bool) or not isinstance(revision, int) or revision < 1:
            raise ModelError(f"estimator revision must be a whole number >= 1, got {revision!r}")
        self.estimator = {"name": est["name"], "unit": est.get("unit", "px"), "revision": revision,
                          "params": dict(est.get("params") or {})}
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
    def from_fit(cls, fit: FitReport, pipeline, *, source: str | None = None,
                 valid_span: tuple[float, float] | None = None,
                 image_format: str | None = None, marker_offsets=None,
                 estimator: dict | None = None, velocity_source: str = LEGACY_VELOCITY_SOURCE,
                 reference: str | None = None) -> "CalibrationModel":
        """Make a model from an inverse :class:`FitReport` and the pipeline that produced the MAQs.

        ``valid_span`` is the [min, max] MAQ validity of the training levels (the
        measurability reference of ``estimate``); ``image_format`` the file format
        of the training images (``"JPEG"``, ``"PNG"``, ...; ``"mixed"``);
        ``marker_offsets`` the training images' marker offsets in px (NaN ignored),
        stored as their min, median and max (the reference of the offset check);
        ``estimator`` the ``{"name", "unit", "params"}`` of the estimator whose
        values were fitted (default: ``maq``). The MAQ-named fields then hold that
        estimator's values, in its unit. ``velocity_source`` says what the fit's velocities
        are (``"reference"``: measured speeds, ``"nominal"``: the level labels) and
        ``reference`` what the reference was (e.g. ``"slot speed at the shot"``); the levels'
        reference uncertainties go into the prediction interval (:meth:`reference_u`).
        """
        if velocity_source not in ("reference", "nominal"):
            raise ModelError(f"velocity_source must be 'reference' or 'nominal', got {velocity_source!r}")
        used = [lv for lv in fit.levels if lv.n > 0]
        metrics = {
            "subset": "full" if fit.max_velocity is None else "restricted",
            "max_velocity_mps": fit.max_velocity,
            "r2": fit.r2, "rmse_mps": fit.rmse, "mae_mps": fit.mae,
            "max_error_mps": fit.max_error, "p95_error_mps": fit.p95_error,
            "cv_bias_mps": fit.cv_bias,
            "n_levels": fit.n_levels, "n_images": fit.n_images, "n_cv": fit.n_cv,
            "monotonic": fit.monotonic,
            # The level-mean MAQs of the fit: the design behind the prediction interval.
            "fit_maq_px": [float(lv.maq_mean) for lv in used],
            "velocity_source": velocity_source,
            # The response's own uncertainty, per fitted level and overall (RMS).
            "reference_u_mps": float(fit.reference_u),
            "fit_reference_u_mps": [float(lv.velocity_u) for lv in used],
        }
        levels = [{"velocity_mps": lv.velocity, "n": lv.n, "n_total": lv.n_total,
                   "maq_mean_px": lv.maq_mean, "maq_sd_px": lv.maq_sd, "valid": lv.valid,
                   "nominal_mps": lv.nominal, "reference_u_mps": lv.velocity_u}
                  for lv in fit.levels]
        training = {"levels": levels, "source": source}
        if reference is not None:
            training["reference"] = reference
        if valid_span is not None:
            training["valid_maq_span"] = [float(valid_span[0]), float(valid_span[1])]
        if image_format is not None:
            training["image_format"] = image_format
        if marker_offsets is not None:
            x = np.asarray(marker_offsets, dtype=float)
            x = x[np.isfinite(x)]
            if x.size:
                training["marker_offset_px"] = {"min": float(x.min()), "median": float(np.median(x)),
                                                "max": float(x.max()), "n": int(x.size)}
        return cls(fit.coefficients, fit.maq_range, fit.velocity_range, pipeline,
                   residual_sd_mps=fit.residual_sd, cv_mae_mps=fit.cv_mae, cv_rmse_mps=fit.cv_rmse,
                   metrics=metrics, training=training, estimator=estimator)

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
            "estimator": self.estimator,
            "model": model,
            "training": self.training,
        }

    def save(self, path) -> Path:
        """Write the model as JSON (written to a temporary file, then renamed)."""
        path = Path(path)
        text = json.dumps(clean(self.to_dict()), indent=2, allow_nan=False) + "\n"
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
        for name, (a, b), unit in (("maq_range_px", (lo, hi), "px"),
                                   ("velocity_range_mps", (vlo, vhi), "m/s")):
            if not (math.isfinite(a) and math.isfinite(b)) or a > b:
                raise ModelError(f"{source}: model.{name} must be [low, high] with low <= high, "
                                 f"found [{a:g}, {b:g}] {unit}; the file is damaged or was edited")
        if len(coef) != degree + 1 or not all(math.isfinite(c) for c in coef):
            raise ModelError(f"{source}: degree {degree} needs {degree + 1} "
                             f"finite coefficients, found {model['coefficients']!r}")
        damaged = _damaged_records(model, doc.get("training"), degree)
        if damaged:
            raise ModelError(f"{source}: the file is damaged or was edited: {'; '.join(damaged)}; "
                             "re-run 'blurmeter calibrate' to write it again")
        est = doc.get("estimator", LEGACY_ESTIMATOR)
        if not isinstance(est, dict) or not isinstance(est.get("name"), str) or not est.get("name"):
            raise ModelError(f"{source}: estimator must be an object with a name, found {est!r}")
        known = set(_REQUIRED_MODEL) | {"cv_rmse_mps"}
        metrics = {k: v for k, v in model.items() if k not in known}
        return cls(coef, (lo, hi), (vlo, vhi), doc["pipeline"],
                   residual_sd_mps=model.get("residual_sd_mps"), cv_mae_mps=model.get("cv_mae_mps"),
                   cv_rmse_mps=model.get("cv_rmse_mps"), metrics=metrics,
                   training=doc.get("training") or {"levels": [], "source": None},
                   created=doc.get("created"), blurmeter_version=doc.get("blurmeter_version"),
                   estimator=est)

    @classmethod
    def load(cls, path, *, check_revision: bool = True) -> "CalibrationModel":
        """Read a model file written by :meth:`save`.

        With ``check_revision`` (default: ``estimate`` and the GUI load models this way) a
        model made with another revision of its estimator than the installed one is refused
        (:meth:`check_revision`).

        Raises
        ------
        ModelError
            Missing/unreadable file, not JSON (with line and column), any
            :meth:`from_dict` error, or :class:`EstimatorRevisionError`.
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
            # A file cut short fails at (or just before) its last character: say so.
            cut = exc.pos >= len(text.rstrip()) - 1 or "Unterminated" in exc.msg
            where = (f"the file ends early ({len(text.encode('utf-8'))} bytes): truncated at line "
                     f"{exc.lineno}, column {exc.colno}" if cut
                     else f"line {exc.lineno}, column {exc.colno}")
            raise ModelError(f"{path}: not JSON ({where}: {exc.msg})") from None
        model = cls.from_dict(doc, source=str(path))
        if check_revision:
            model.check_revision(source=str(path))
        return model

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

    def check_estimator(self, name: str) -> None:
        """Raise :class:`EstimatorMismatchError` unless ``name`` is the model's estimator."""
        if name != self.estimator["name"]:
            raise EstimatorMismatchError(self.estimator["name"], name)

    def check_estimator_params(self, params: dict) -> None:
        """Raise :class:`EstimatorParamsMismatchError` naming every parameter in ``params``
        (e.g. a ``--estimator`` spec's) whose value differs from the model's record."""
        from ..estimators import param_differences

        diffs = param_differences(self.estimator["params"], params, keys=list(params))
        if diffs:
            raise EstimatorParamsMismatchError(self.estimator["name"], diffs)

    def check_revision(self, source: str = "model") -> None:
        """Raise :class:`EstimatorRevisionError` when the installed estimator of the model's
        name is another revision than the one its values were measured with (a model without
        a revision was made with revision 1). An estimator that is not installed is left to
        whoever tries to measure with it."""
        from ..estimators import ESTIMATORS

        cls = ESTIMATORS.get(self.estimator["name"])
        if cls is not None and int(cls.revision) != self.estimator["revision"]:
            raise EstimatorRevisionError(source, self.estimator["name"], self.estimator["revision"],
                                         int(cls.revision), cls.revision_note)

    # -- estimation -----------------------------------------------------------------------

    @property
    def residual_dof(self) -> int | None:
        """Residual degrees of freedom of the level-mean fit (levels - degree - 1); None if unknown."""
        n = self.metrics.get("n_levels")
        return None if n is None else int(n) - (self.degree + 1)

    @property
    def calibration_sd_mps(self) -> float:
        """The model's own 1-sigma error for one image inside the calibrated span (m/s).

        The leave-one-image-out CV RMSE; if it is not available, the residual
        SD of the level-mean fit; failing that, the stored in-sample RMSE.
        NaN when the fit is exactly determined (no residual degrees of freedom):
        its residuals are zero by construction and say nothing about the error.
        """
        dof = self.residual_dof
        if dof is not None and dof <= 0:
            return math.nan
        for value in (self.cv_rmse_mps, self.residual_sd_mps, _num(self.metrics.get("rmse_mps"))):
            if math.isfinite(value):
                return value
        return math.nan

    def leverage(self, maq_px) -> np.ndarray:
        """Leverage ``h(q)`` of the level-mean fit at MAQ ``q`` (px); NaN if the model lacks its design.

        ``h(q) = x(q)^T (X^T X)^-1 x(q)``, with ``X`` the polynomial design matrix of the
        level-mean MAQs the model was fitted on (``fit_maq_px``) and ``x(q) = (1, q, ..., q^d)``.
        ``residual_sd_mps**2 * h(q)`` is the variance of the fitted curve at ``q``: about
        ``1/n_levels`` inside the span, growing as ``q**(2d)`` outside it.
        """
        q = np.atleast_1d(np.asarray(maq_px, dtype=float))
        design = self.metrics.get("fit_maq_px")
        if not design:
            return np.full(q.shape, math.nan)
        x = np.asarray(design, dtype=float)
        # h is unchanged by an affine change of the regressor; scaling to [-1, 1] keeps
        # the Vandermonde matrix well conditioned for degrees up to 5.
        centre, half = (x.max() + x.min()) / 2.0, max((x.max() - x.min()) / 2.0, 1e-12)
        vx = np.vander((x - centre) / half, self.degree + 1, increasing=True)
        vq = np.vander((np.where(np.isfinite(q), q, centre) - centre) / half, self.degree + 1,
                       increasing=True)
        _, r = np.linalg.qr(vx)
        z = np.linalg.solve(r.T, vq.T)
        return np.where(np.isfinite(q), np.sum(z * z, axis=0), math.nan)

    def valid_span(self) -> tuple[float, float] | None:
        """[min, max] MAQ validity (0-1) of the training levels; None when the model does not record it.

        Models written before the measurability check stored, per level, the
        fraction of images with a MAQ under ``valid``: only the dedicated
        ``training.valid_maq_span`` is trusted.
        """
        span = self.training.get("valid_maq_span")
        try:
            lo, hi = (float(x) for x in span)
        except (TypeError, ValueError):
            return None
        return (lo, hi) if math.isfinite(lo) and math.isfinite(hi) and lo <= hi else None

    def offset_span(self) -> tuple[float, float] | None:
        """[min, max] marker offset (px) of the training images; None for a model without it
        (written before the offset check: ``estimate`` then skips that check)."""
        rec = self.training.get("marker_offset_px")
        if not isinstance(rec, dict):
            return None
        try:
            lo, hi = float(rec["min"]), float(rec["max"])
        except (KeyError, TypeError, ValueError):
            return None
        return (lo, hi) if math.isfinite(lo) and math.isfinite(hi) and lo <= hi else None

    @property
    def velocity_source(self) -> str:
        """``"reference"`` (fitted on measured speeds) or ``"nominal"`` (on the level labels;
        every model written before references were recorded)."""
        return self.metrics.get("velocity_source") or LEGACY_VELOCITY_SOURCE

    def reference_u(self, maq_px) -> np.ndarray:
        """Standard uncertainty (m/s) of the training reference at MAQ ``q`` (px).

        Interpolated linearly between the fitted levels' reference uncertainties
        (``fit_reference_u_mps`` at ``fit_maq_px``), held at the end values outside the span;
        0 for a model without them (nominal velocities, taken as exact, or an older file).
        """
        q = np.atleast_1d(np.asarray(maq_px, dtype=float))
        design, u = self.metrics.get("fit_maq_px"), self.metrics.get("fit_reference_u_mps")
        if not design or not u or len(u) != len(design):
            return np.zeros(q.shape)
        order = np.argsort(np.asarray(design, dtype=float))
        x, y = np.asarray(design, dtype=float)[order], np.asarray(u, dtype=float)[order]
        return np.where(np.isfinite(q), np.interp(np.where(np.isfinite(q), q, x[0]), x, y), math.nan)

    def predict(self, maq_px) -> np.ndarray:
        """Velocity (m/s) from MAQ (px), no range check."""
        return _polyval(self.coefficients, maq_px)

    def estimate_many(self, maq_px, maq_se_px=None, *, estimator: str | None = None) -> Estimates:
        """Estimate velocities for many image MAQs.

        Parameters
        ----------
        maq_px : array_like
            Image MAQs (px); NaN gives a NaN estimate.
        maq_se_px : array_like or float, optional
            Standard error (px) of each image's MAQ, e.g. the std of the
            row |q| values divided by sqrt(number of valid rows). Adds the
            propagated term ``|dv/dq| * se`` in quadrature.
        estimator : str, optional
            Name of the estimator that measured the values; refused
            (:class:`EstimatorMismatchError`) unless it is the model's.

        Returns
        -------
        Estimates

        Notes
        -----
        The 1-sigma uncertainty is a prediction interval for one image:
        ``sqrt(calibration_sd**2 + residual_sd**2 * h(q) + u_ref(q)**2 + (dv/dq * se)**2)``
        (``h``: :meth:`leverage`, ``u_ref``: :meth:`reference_u`, the training reference's
        own uncertainty), so it widens as the MAQ leaves the calibrated span. It is NaN (no ±, with the reason) when the fit has no residual
        degrees of freedom, and outside the span for a model that does not
        record its design points.
        """
        if estimator is not None:
            self.check_estimator(estimator)
        q = np.atleast_1d(np.asarray(maq_px, dtype=float)).ravel()
        v = self.predict(q)
        lo, hi = self.maq_range_px
        finite = np.isfinite(q)
        inside = finite & (q >= lo) & (q <= hi)
        h = self.leverage(q)
        curve = self.residual_sd_mps ** 2 * h if math.isfinite(self.residual_sd_mps) else np.zeros_like(q)
        # Without the design the curve's error outside the span is unknown: no ± there.
        curve = np.where(np.isfinite(curve), curve, np.where(inside, 0.0, math.nan))
        ref = self.reference_u(q)
        var = self.calibration_sd_mps ** 2 + curve + np.where(np.isfinite(ref), ref, 0.0) ** 2
        if maq_se_px is not None:
            se = np.broadcast_to(np.asarray(maq_se_px, dtype=float), q.shape)
            slope = _polyval(_P.polyder(self.coefficients), q) if self.degree > 0 else np.zeros_like(q)
            extra = (slope * se) ** 2
            var = var + np.where(np.isfinite(extra), extra, 0.0)
        sd = np.sqrt(var)
        v = np.where(finite, v, math.nan)
        sd = np.where(finite, sd, math.nan)
        dof = self.residual_dof
        reasons = []
        for qq, ok, s in zip(q, inside, sd):
            parts = []
            if not math.isfinite(qq):
                parts.append("no valid MAQ (NaN): no row passed the pipeline's filters")
            elif not ok:
                parts.append(f"MAQ {qq:.2f} px is outside the calibrated span "
                             f"{lo:.2f}-{hi:.2f} px: the velocity is extrapolated")
            if math.isfinite(qq) and not math.isfinite(s):
                if dof is not None and dof <= 0:
                    parts.append(f"no uncertainty: the fit is exactly determined ({dof + self.degree + 1} "
                                 f"levels for degree {self.degree}, no residual degrees of freedom)")
                else:
                    parts.append("no uncertainty outside the span: the model does not record the "
                                 "MAQs it was fitted on (re-run 'blurmeter calibrate')")
            reasons.append("; ".join(parts) or None)
        return Estimates(q, v, sd, inside, tuple(reasons))

    def estimate(self, maq_px: float, maq_se_px: float | None = None, *,
                 estimator: str | None = None) -> Estimate:
        """Estimate one velocity; see :meth:`estimate_many`."""
        return self.estimate_many([maq_px], None if maq_se_px is None else [maq_se_px],
                                  estimator=estimator)[0]

    def __repr__(self) -> str:
        coefs = ", ".join(f"{c:.6g}" for c in self.coefficients)
        return (f"CalibrationModel(degree={self.degree}, coefficients=[{coefs}], "
                f"maq_range_px={self.maq_range_px}, preset={self.pipeline['preset']!r})")
