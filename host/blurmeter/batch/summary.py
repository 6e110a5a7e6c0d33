"""The ``summary.json`` document of a batch: level means, both calibrations, refusals, and the
calibration model made from a batch's records."""

from __future__ import annotations

import math

import numpy as np

from .records import UNITS, ImageRecord
from .reference import fit_velocities
from .verdicts import judge_records

__all__ = ["summarize", "refusal_counts", "estimator_record", "model_from_records"]


def summarize(records: list[ImageRecord], *, options=None, degree: int = 2,
              max_velocity: float = 0.7, skipped=(), measurability=None, estimator_params=None,
              velocity: str | None = None) -> dict:
    """Build the ``summary.json`` document (see :func:`_summarize`)."""
    return _summarize(records, options=options, degree=degree, max_velocity=max_velocity,
                      skipped=skipped, measurability=measurability, estimator_params=estimator_params,
                      velocity=velocity)[0]


def _summarize(records: list[ImageRecord], *, options=None, degree: int = 2,
               max_velocity: float = 0.7, skipped=(), measurability=None, estimator_params=None,
               velocity: str | None = None):
    """Build the ``summary.json`` document: per-level statistics and both calibrations.

    Only usable images (:attr:`ImageRecord.usable`: a MAQ, judged measurable)
    enter the level means and the fits; the others are listed under
    ``excluded`` with their reason. A calibration that cannot be fitted at all
    (too few levels, every MAQ NaN) is reported as ``null`` with the reason
    under ``calibration_error``; when only the restricted range cannot,
    ``calibration.restricted`` is ``null`` with the reason in
    ``calibration.errors.restricted``. ``estimator_params`` (``{name: params}``) are the
    parameters the records' estimator measured with (default: those the records carry,
    else its defaults), recorded under ``estimator``. ``velocity``: what the fits are on
    (:func:`fit_velocities`), recorded as ``velocity_source`` (with ``velocity_note`` when the
    nominal stands in for a missing reference).
    """
    from ..calibration import CalibrationError, calibrate, level_stats
    from ..measurement import estimator_class
    from ..pipeline.measurability import MeasurabilityOptions

    if any(r.ok and r.measurable is None for r in records):
        judge_records(records, measurability)
    ok = [r for r in records if r.ok]
    # Images without a velocity take no part in a level; they do not decide the velocity source.
    fitted = [r for r in ok if math.isfinite(r.velocity)]
    fv = fit_velocities(fitted, velocity)
    # A not-measurable image counts in its level (n_total) but not in its mean.
    maq = np.array([r.reading if r.usable else math.nan for r in fitted], dtype=float)
    valid = np.array([r.valid_maq for r in fitted], dtype=float)
    levels = [_level_dict(s) for s in level_stats(fv.velocity, maq, valid, **fv.fit_kwargs())] if fitted else []
    counts = refusal_counts(records)
    summary: dict = {
        "images": len(records),
        "failed": counts["failed"],
        "no_maq": counts["no_maq"],
        "not_measurable": counts["not_measurable"],
        # Every results.csv row with measurable=no: failed + no_maq + not_measurable.
        "refused": counts["refused"],
        "levels": levels,
        "calibration": None,
        # Dataset entries left out before analysis (unsupported files, nested folders, ...).
        "skipped": [{"path": str(path), "reason": reason} for path, reason in skipped],
        # Analysed images left out of the level means and fits, with why.
        "excluded": [{"path": r.path, "reason": r.error or r.reason or "no MAQ"}
                     for r in records if not r.usable],
        "measurability": (measurability or MeasurabilityOptions()).to_dict(),
        "velocity_source": fv.source,
    }
    if fv.note:
        summary["velocity_note"] = fv.note
    report = None
    try:
        report = calibrate(fv.velocity, maq, degree=degree, max_velocity=max_velocity, partial=True,
                           **fv.fit_kwargs())
        summary["calibration"] = report.to_dict()
    except CalibrationError as exc:
        summary["calibration_error"] = str(exc)
    if options is not None:
        summary["pipeline"] = {"preset": options.preset, "options": options.to_dict()}
    name = _estimator_of(records)
    params = (estimator_params or {}).get(name)
    if params is None and not estimator_class(name).pipeline_value:
        params = next((r.params for r in records if r.params is not None), None)
    summary["estimator"] = estimator_record(name, options, params)
    summary["units"] = dict(UNITS, value=summary["estimator"]["unit"])
    summary["refusals"] = {name: counts}
    return summary, report


def refusal_counts(records: list[ImageRecord]) -> dict:
    """How many of one estimator's records were refused, and why, counted as results.csv
    shows them (``refused`` is its measurable=no rows).

    ``failed``: not read or not analysed; ``no_maq``: the MAQ pipeline gave no MAQ
    (estimators whose value is the pipeline's only); ``not_measurable``: every other
    measurable=no row, an estimator's own refusal (its NaN) included. ``measurable`` is
    what enters the level means and fits.
    """
    from ..measurement import estimator_class

    failed = no_maq = not_measurable = measurable = 0
    for r in records:
        if not r.ok:
            failed += 1
        elif not math.isfinite(r.reading) and estimator_class(r.estimator).pipeline_value:
            no_maq += 1
        elif r.measurable is False or not math.isfinite(r.reading):
            not_measurable += 1
        else:
            measurable += 1
    return {"images": len(records), "measurable": measurable, "refused": failed + no_maq + not_measurable,
            "failed": failed, "no_maq": no_maq, "not_measurable": not_measurable}


def _estimator_of(records) -> str:
    names = {r.estimator for r in records}
    if len(names) > 1:
        raise ValueError(f"records of several estimators ({', '.join(sorted(names))}) in one summary")
    return names.pop() if names else "maq"


def estimator_record(name: str, options=None, params: dict | None = None) -> dict:
    """``{"name", "unit", "revision", "params"}`` of an estimator with ``params`` (default: its
    defaults), as summaries and model files record it."""
    from ..estimators import get_estimator

    return get_estimator(name, options, **dict(params or {})).record()


def _level_dict(stat) -> dict:
    return {"velocity": stat.velocity, "n": stat.n, "n_total": stat.n_total, "maq_mean": stat.maq_mean,
            "maq_sd": stat.maq_sd, "valid": stat.valid, "nominal": stat.nominal,
            "velocity_u": stat.velocity_u}


def model_from_records(fit, pipeline, records: list[ImageRecord], *, source: str,
                       estimator: dict | None = None, velocity_source: str = "nominal",
                       reference: str | None = None):
    """The :class:`~blurmeter.calibration.CalibrationModel` of ``fit``, made from ``records``.

    Records with it what ``estimate`` checks later: for the MAQ pipeline, the validity span
    of the fitted levels and the marker offsets of the fitted images (other estimators judge
    each image themselves), and the file format of the usable training images, and which
    velocity the fit is on (``velocity_source``; ``reference`` describes the reference).
    """
    from ..calibration import CalibrationModel
    from ..imageio import training_format
    from ..measurement import estimator_class
    from ..pipeline.measurability import OffsetTrend

    sensitive = estimator_class("maq" if estimator is None else estimator["name"]).position_sensitive
    valids = [lv.valid for lv in fit.levels if lv.n > 0 and math.isfinite(lv.valid)] if sensitive else []
    # Levels by their key: the nominal level (a reference fit's level velocity is a mean).
    fitted_levels = {lv.nominal for lv in fit.levels if lv.n > 0}
    fitted = [r for r in records if r.usable and round(r.velocity, 9) in fitted_levels]
    offsets = [r.marker_offset_px for r in fitted] if sensitive else None
    trend = OffsetTrend.fit([r.velocity for r in fitted], offsets) if sensitive else None
    return CalibrationModel.from_fit(fit, pipeline, source=source,
                                     valid_span=(min(valids), max(valids)) if valids else None,
                                     image_format=training_format([r.path for r in records if r.usable]),
                                     marker_offsets=offsets, estimator=estimator, offset_trend=trend,
                                     velocity_source=velocity_source, reference=reference)
