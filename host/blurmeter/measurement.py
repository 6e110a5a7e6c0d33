"""Measure an image, then judge it: the one path every entry point takes.

``batch``, ``analyze``, ``estimate``, a session's captures and the window all call
:func:`measure` (an estimator's value, its unit, the MAQ-side facts of the crop and the
verdict) and, with a calibration model, :func:`estimate_with_model` (the velocity, its
±, and the model's own judgement: where the calibration had the marker at that speed,
and whether the speed is one the calibration can give at all). A guard written here holds
for every entry point; the thresholds are :class:`~blurmeter.pipeline.MeasurabilityOptions`.

What the crop holds is measured once per image (:class:`CropFacts`) whatever the
estimator: the marker contrast, whether a round dark marker is there, where it sits and
whether it is alone. Which checks apply to a value is a property of its estimator
(``Estimator.position_sensitive``, ``needs_marker_alone``), not its name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["CropFacts", "Measurement", "ModelEstimate", "crop_facts", "estimate_with_model",
           "estimator_class", "measure", "measure_each", "value_name"]


def estimator_class(name: str):
    """The registered estimator class of ``name`` (the base class for an unknown name, whose
    properties are those of an estimator that judges itself)."""
    from .estimators import ESTIMATORS, Estimator

    return ESTIMATORS.get(name, Estimator)


def value_name(name: str) -> str:
    """What an estimator's values are called in tables and reports: ``MAQ`` for the
    pipeline's own value (the paper's name), else the estimator's name."""
    return "MAQ" if estimator_class(name).pipeline_value else name


@dataclass(frozen=True)
class CropFacts:
    """What the analysed crop holds, measured once per image for every estimator.

    Attributes
    ----------
    marker : MarkerContrast or None
        The crop's contrast statistics (None: the image could not be cropped).
    marker_offset_px : float
        The marker's column offset from the crop centre (NaN: no round dark marker found).
    marker_clutter : float
        Fraction of the crop outside the marker that is neither card nor dot (NaN: no marker).
    reason : str
        Why there are no facts (the crop runs outside the image, auto crop found no marker).
    """

    marker: object = None
    marker_offset_px: float = math.nan
    marker_clutter: float = math.nan
    reason: str = ""

    @property
    def marker_found(self) -> bool | None:
        """Whether the finder found a marker in the crop; None when the crop was not made."""
        return None if self.marker is None else math.isfinite(self.marker_offset_px)

    @classmethod
    def of_analysis(cls, result) -> "CropFacts":
        """The facts an :class:`~blurmeter.pipeline.AnalysisResult` already holds."""
        return cls(result.marker, float(result.marker_offset_px), float(result.marker_clutter),
                   "" if result.marker is not None else (result.reason or ""))


def crop_facts(image, options) -> CropFacts:
    """:class:`CropFacts` of ``image`` cropped as the pipeline crops it (no MAQ computed)."""
    from .estimators import grey_crop
    from .pipeline.measurability import crop_marker_facts

    grey, _box, reason = grey_crop(image, options)
    if grey is None:
        return CropFacts(reason=reason or "no crop")
    return CropFacts(*crop_marker_facts(grey, options))


@dataclass
class Measurement:
    """One estimator's reading of one image, with the crop's facts and the verdict.

    Attributes
    ----------
    estimator, unit : str
    value : float
        The reading in ``unit`` (for ``maq`` the image MAQ); NaN when there is none.
    measurable : bool
        The verdict; ``reason`` says why not (empty when measurable).
    reason : str
    error : str
        Non-empty when the analysis itself failed (an input the pipeline refuses).
    maq, maq_std : float
        The MAQ pipeline's image MAQ and its row spread (px; NaN when it did not run).
    valid : dict
        Fractions of rows kept by ``mape``, ``rope`` and ``maq`` (NaN when it did not run).
    facts : CropFacts
    analysis : AnalysisResult or None
        The pipeline's analysis (for overlays) when it ran.
    reading : EstimatorResult or None
        The estimator's own reading (``details`` and all).
    params : dict or None
        The estimator's parameters as measured (None for the pipeline, whose settings are
        the pipeline options).
    """

    estimator: str
    unit: str
    value: float = math.nan
    measurable: bool = False
    reason: str = ""
    error: str = ""
    maq: float = math.nan
    maq_std: float = math.nan
    valid: dict = field(default_factory=lambda: {"mape": math.nan, "rope": math.nan, "maq": math.nan})
    facts: CropFacts = field(default_factory=CropFacts)
    analysis: object = None
    reading: object = None
    params: dict | None = None

    @property
    def has_value(self) -> bool:
        return math.isfinite(self.value)

    @property
    def note(self) -> str | None:
        """What a user is told when there is no number: ``no valid MAQ: ...`` /
        ``not measurable: ...`` (None when measurable)."""
        if self.measurable:
            return None
        if self.error:
            return self.error
        if not self.has_value and estimator_class(self.estimator).pipeline_value:
            return f"no valid MAQ: {self.reason}"
        return f"not measurable: {self.reason}"

    def maq_se(self) -> float | None:
        """Standard error (px) of the image MAQ: row spread / sqrt(kept rows); None if undefined."""
        result = self.analysis
        q = getattr(getattr(result, "rows", None), "q", None)
        if q is None or not math.isfinite(self.maq_std):
            return None
        n = int(np.sum(np.isfinite(np.asarray(q, dtype=float))))
        if n < 2:
            return None
        return float(self.maq_std) / math.sqrt(n)

    def value_se(self) -> float | None:
        """Standard error of the value in its unit (the MAQ's for ``maq``; None otherwise)."""
        return self.maq_se() if estimator_class(self.estimator).pipeline_value else None


def _instance(estimator, options):
    from .estimators import Estimator, estimator_from_spec

    if isinstance(estimator, Estimator):
        return estimator
    return estimator_from_spec(estimator, options)


def measure(image, options=None, estimator="maq", *, pipeline: bool = False, measurability=None,
            model=None, facts: CropFacts | None = None) -> Measurement:
    """Measure one image with one estimator and judge it.

    Parameters
    ----------
    image : ndarray
        The frame (2-D grey or H×W×3 RGB).
    options : PipelineOptions, optional
        The pipeline options (crop and all; default the reference preset).
    estimator : str or Estimator
        A registry name, a spec ``NAME[:key=value,...]`` or an instance.
    pipeline : bool
        Also run the MAQ pipeline for another estimator (the window's overlay, a session's
        MAQ columns); it always runs for ``maq``.
    measurability : MeasurabilityOptions, optional
    model : CalibrationModel, optional
        Judge the validity against the model's training levels (position-sensitive
        estimators); the model's other checks are :func:`estimate_with_model`'s.
    facts : CropFacts, optional
        The crop's facts when another estimator already measured them on this image.

    Returns
    -------
    Measurement
        Never raises for an image the pipeline refuses: ``error`` says why.
    """
    from .pipeline import PipelineOptions, analyze, judge

    opts = options if options is not None else PipelineOptions()
    est = _instance(estimator, opts)
    m = Measurement(estimator=est.name, unit=est.unit,
                    params=None if est.pipeline_value else est.params())
    if est.pipeline_value or pipeline:
        try:
            result = analyze(image, options=opts)
        except (ValueError, TypeError) as exc:
            m.error = m.reason = f"analysis failed: {exc}"
            return m
        m.analysis = result
        m.maq, m.maq_std, m.valid = float(result.maq), float(result.maq_std), dict(result.valid)
        m.facts = CropFacts.of_analysis(result)
    if est.pipeline_value:
        m.value = m.maq
        own = "" if result.ok else (result.reason or "no row passed the filters")
    else:
        try:
            reading = est.measure(image)
        except (ValueError, TypeError) as exc:
            m.error = m.reason = f"analysis failed: {exc}"
            return m
        m.reading = reading
        m.value = float(reading.value) if reading.measurable else math.nan
        own = "" if reading.measurable else (reading.reason or "not measurable")
        if m.analysis is None:
            m.facts = facts if facts is not None else crop_facts(image, opts)
    span = model.valid_span() if model is not None and est.position_sensitive else None
    verdict = judge(m.value, m.valid["maq"], m.facts.marker, span=span, options=measurability,
                    marker_found=m.facts.marker_found, clutter=m.facts.marker_clutter,
                    needs_marker_alone=est.needs_marker_alone, no_value=own)
    m.measurable, m.reason = verdict.measurable, verdict.reason
    return m


def measure_each(image, options, estimators, **kwargs) -> list[Measurement]:
    """:func:`measure` of one image with every estimator of ``estimators`` (names, specs or
    instances), in order; what the crop holds is measured once, for all of them.
    ``kwargs`` go to every :func:`measure` call (``measurability``, ``model``, ...)."""
    out, facts = [], None
    for est in estimators:
        m = measure(image, options, est, facts=facts, **kwargs)
        facts = facts if m.facts.marker is None and facts is not None else m.facts
        out.append(m)
    return out


@dataclass(frozen=True)
class ModelEstimate:
    """A model's velocity for one measurement, or why there is none.

    Attributes
    ----------
    estimate : Estimate or None
        None when the measurement or the model's judgement refuses it.
    measurable : bool
    reason : str or None
        Why there is no estimate, or the estimate's own note (extrapolated, no ±).
    offset_reference_px : (float, float) or None
        Where the calibration had the marker at the estimated speed.
    """

    estimate: object
    measurable: bool
    reason: str | None
    offset_reference_px: tuple | None = None


def _outside_possible(est, model, opts) -> str | None:
    """Why the estimate is not a speed the calibration can give (None when it is)."""
    margin = opts.extrapolation_margin
    if not math.isfinite(margin):
        return None
    unit = model.estimator.get("unit", "px")
    lo, hi = model.maq_range_px
    width = max(hi - lo, 1e-12)
    value = est.maq_px
    if value < lo - margin * width or value > hi + margin * width:
        return (f"the value {value:.4g} {unit} is beyond the calibrated span {lo:.4g}-{hi:.4g} {unit} "
                f"by more than {100 * margin:g} % of its width: the calibration does not reach it")
    v, u = est.velocity_mps, est.uncertainty_mps
    vlo, vhi = model.velocity_range_mps
    vwidth = max(vhi - vlo, 1e-12)
    if v > vhi + margin * vwidth or v < vlo - margin * vwidth:
        return (f"the estimate {v:.3f} m/s is beyond the calibrated {vlo:g}-{vhi:g} m/s by more than "
                f"{100 * margin:g} % of that span: the polynomial is read where it was never fitted")
    below = 2.0 * u if math.isfinite(u) else 0.0
    if v < -below:
        pm = f" ± {u:.3f}" if math.isfinite(u) else ""
        return (f"the estimate {v:.3f}{pm} m/s is below zero by more than its 95 % interval "
                "(2 × the ±): not a speed")
    return None


def estimate_with_model(m: Measurement, model, measurability=None) -> ModelEstimate:
    """The velocity of a :class:`Measurement` with a calibration model, judged by the model.

    Refused (no estimate, ``measurable`` False, the reason) when the measurement was not
    measurable; when the marker sits away from where the calibration's images had it *at
    the estimated speed* (position-sensitive estimators; a model without the per-speed
    record uses its pooled span of offsets); and, for every estimator, when the value or
    the velocity lies beyond the calibrated span by more than
    ``measurability.extrapolation_margin`` of its width or the velocity is below zero by
    more than its 95 % interval. Inside the margin an estimate outside the span is given,
    flagged ``in_range`` False.

    Raises
    ------
    EstimatorMismatchError
        The measurement's estimator is not the model's.
    """
    from .pipeline import MeasurabilityOptions, judge

    opts = measurability or MeasurabilityOptions()
    model.check_estimator(m.estimator)
    if not m.measurable:
        return ModelEstimate(None, False, m.note)
    est = model.estimate(float(m.value), m.value_se(), estimator=m.estimator)
    band = None
    if estimator_class(m.estimator).position_sensitive:
        band = model.offset_band(est.velocity_mps, opts.max_marker_offset_px / 2.0)
        per_speed = model.offset_trend() is not None
        where = (f"the calibration's images at {est.velocity_mps:.2f} m/s" if per_speed
                 else "the calibration's images")
        verdict = judge(m.value, math.nan, None, options=opts, offset=m.facts.marker_offset_px,
                        offset_span=band, offset_source=where)
        if not verdict.measurable:
            return ModelEstimate(None, False, f"not measurable: {verdict.reason}", band)
    impossible = _outside_possible(est, model, opts)
    if impossible is not None:
        return ModelEstimate(None, False, f"not measurable: {impossible}", band)
    return ModelEstimate(est, True, est.reason, band)
