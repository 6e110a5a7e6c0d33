"""Headless batch analysis of an image dataset.

``run_batch`` analyses every image of a :class:`~blurmeter.datasets.Dataset`
in worker processes and yields one :class:`ImageRecord` per image, in dataset
order. A file that cannot be read or analysed becomes a record with an
``error`` instead of stopping the run. ``write_batch`` streams the records to
``results.csv`` as they arrive (so a crash mid-run keeps every finished row)
and then writes ``summary.json`` and ``pipeline.json``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from ._jsonsafe import clean

#: Columns of ``results.csv``. New columns are only ever appended (sessions export in this
#: schema and scripts index by name); ``reason`` says why a row has no MAQ. ``value`` is the
#: reading of ``estimator`` (the image MAQ for ``maq``; the MAQ columns stay empty for the others).
RESULTS_COLUMNS = ("path", "velocity", "maq", "valid_mape", "valid_rope", "valid_maq", "error",
                   "reason", "marker_contrast", "measurable", "marker_offset_px", "value", "estimator",
                   "reference_velocity", "reference_uncertainty", "marker_clutter")

#: Manifest columns read as the measured reference speed (m/s) of each image, first found wins
#: (docs/reference.md): ours (a session's images/manifest.csv too), the independent renderer's,
#: and an older session's one-revolution average. ``blurmeter simulate``'s ``velocity_actual``
#: is not one: those datasets stand for the paper's labelled sets, fitted on the nominal.
REFERENCE_COLUMNS = ("reference_velocity", "actual_velocity", "measured_velocity")
#: Manifest column with each reference's standard uncertainty (m/s); without it, 0.
REFERENCE_U_COLUMN = "reference_uncertainty"

#: Units of every number in ``summary.json`` and ``results.csv``.
UNITS = {
    "velocity": "m/s",
    "maq": "px",
    "maq_mean": "px",
    "maq_sd": "px",
    "valid": "fraction of rows (0-1)",
    "marker_contrast": "(background - darkest) / noise of the crop (ratio)",
    "marker_offset_px": "px, marker column minus crop centre (+: right)",
    "marker_clutter": "fraction of the crop outside the marker that is neither card nor dot (0-1)",
    "rmse": "m/s",
    "mae": "m/s",
    "cv_mae": "m/s",
    "max_error": "m/s",
    "p95_error": "m/s",
    "max_velocity": "m/s",
    "coefficients": "velocity [m/s] = sum(c[k] * maq[px]**k)",
    "reference_velocity": "m/s",
    "reference_uncertainty": "m/s (1 sigma)",
}


@dataclass
class ImageRecord:
    """The outcome of analysing one image (a row of ``results.csv``)."""

    path: str
    velocity: float
    maq: float = math.nan
    valid_mape: float = math.nan
    valid_rope: float = math.nan
    valid_maq: float = math.nan
    error: str = ""
    reason: str = ""
    marker_contrast: float = math.nan
    #: The measurability verdict (see :mod:`blurmeter.pipeline.measurability`); None
    #: until judged (an error row is never measurable).
    measurable: bool | None = None
    #: Where the marker sits in the crop, px from its centre along the motion (NaN: not found).
    marker_offset_px: float = math.nan
    extra: dict = field(default_factory=dict)
    #: The estimator's reading (for ``maq`` the image MAQ, px) and the estimator's name.
    value: float = math.nan
    estimator: str = "maq"
    #: The estimator's own parameters as measured (``params()``; None for maq, whose settings
    #: are the pipeline's, and for rows read back from a file). Not a results.csv column: the
    #: summary records them.
    params: dict | None = None
    #: The measured reference speed of the image (m/s) and its standard uncertainty (m/s);
    #: NaN when the dataset has none (``velocity`` is then the only velocity).
    reference_velocity: float = math.nan
    reference_uncertainty: float = math.nan
    #: Fraction of the crop outside the marker that is neither card nor dot (NaN: unknown).
    marker_clutter: float = math.nan

    @property
    def reading(self) -> float:
        """The value the level means and fits use: the MAQ for ``maq``, else ``value``."""
        from .measurement import estimator_class

        return self.maq if estimator_class(self.estimator).pipeline_value else self.value

    @classmethod
    def of_measurement(cls, m, path, velocity) -> "ImageRecord":
        """The record of a :class:`~blurmeter.measurement.Measurement` (verdict left to
        :func:`judge_records`, which knows the batch: an error row is never measurable)."""
        from .measurement import estimator_class

        facts = m.facts
        record = cls(path=str(path), velocity=float(velocity), estimator=m.estimator, params=m.params,
                     maq=m.maq, valid_mape=m.valid["mape"], valid_rope=m.valid["rope"],
                     valid_maq=m.valid["maq"], value=m.value, error=m.error,
                     marker_contrast=float(facts.marker.ratio) if facts.marker is not None else math.nan,
                     marker_offset_px=facts.marker_offset_px, marker_clutter=facts.marker_clutter)
        if not m.error and not m.has_value:
            # Not an error: the image was analysed but gave no value. Keep the reason visible.
            record.reason = (m.reason if estimator_class(m.estimator).pipeline_value
                             else f"not measurable: {m.reason}")
        return record

    @property
    def ok(self) -> bool:
        return not self.error

    @property
    def usable(self) -> bool:
        """Read, analysed, with a value, and not judged unmeasurable: enters level means and fits."""
        return self.ok and math.isfinite(self.reading) and self.measurable is not False

    def csv_row(self) -> list[str]:
        def num(x: float) -> str:
            return "" if x is None or not math.isfinite(x) else repr(float(x))

        flag = "" if self.measurable is None else ("yes" if self.measurable else "no")
        return [self.path, num(self.velocity), num(self.maq), num(self.valid_mape),
                num(self.valid_rope), num(self.valid_maq), self.error, self.reason,
                num(self.marker_contrast), flag, num(self.marker_offset_px), num(self.reading), self.estimator,
                num(self.reference_velocity), num(self.reference_uncertainty), num(self.marker_clutter)]


@dataclass
class FitVelocities:
    """The velocities a calibration is fitted on (see :func:`fit_velocities`).

    ``velocity`` per record (m/s); ``level`` the nominal level keys and ``u`` the reference
    uncertainties (m/s) when ``source`` is ``"reference"`` (None for ``"nominal"``); ``note``
    says why the nominal was used when the reference was only the default.
    """

    velocity: np.ndarray
    level: np.ndarray | None
    u: np.ndarray | None
    source: str
    note: str = ""

    def fit_kwargs(self) -> dict:
        """The ``level``/``velocity_u`` arguments of :func:`blurmeter.calibration.calibrate`."""
        return {} if self.source == "nominal" else {"level": self.level, "velocity_u": self.u}


def fit_velocities(records, velocity: str | None = None, *, what: str = "the dataset") -> FitVelocities:
    """Which velocity the fit uses: the measured reference (default) or the nominal level.

    ``velocity``: ``"reference"`` (required: a record without one is an error), ``"nominal"``
    (the paper's: the label) or None (the reference when every record has one, else the
    nominal with a note naming what is missing). An unknown reference uncertainty counts as 0.

    Raises
    ------
    ValueError
        ``velocity="reference"`` and some record has no reference, or an unknown ``velocity``.
    """
    if velocity not in (None, "reference", "nominal"):
        raise ValueError(f"velocity must be 'reference' or 'nominal', got {velocity!r}")
    nominal = np.array([r.velocity for r in records], dtype=float)
    if velocity == "nominal" or (velocity is None and not records):
        return FitVelocities(nominal, None, None, "nominal")
    ref = np.array([r.reference_velocity for r in records], dtype=float)
    missing = int(np.sum(~np.isfinite(ref)))
    if missing:
        why = (f"{what} has no measured reference velocity" if missing == len(records) else
               f"{missing} of {len(records)} images of {what} have no measured reference velocity")
        if velocity == "reference":
            raise ValueError(f"cannot fit on the reference velocity: {why} (use the nominal level: "
                             "--velocity nominal)")
        return FitVelocities(nominal, None, None, "nominal",
                             f"{why} (a manifest.csv column {' or '.join(REFERENCE_COLUMNS[:2])}): "
                             "fitted on the nominal level velocities")
    u = np.array([r.reference_uncertainty for r in records], dtype=float)
    return FitVelocities(ref, nominal, np.where(np.isfinite(u), u, 0.0), "reference")


def item_reference(item) -> tuple[float, float]:
    """A dataset item's measured reference speed and its uncertainty (m/s) from its manifest
    columns (:data:`REFERENCE_COLUMNS`, :data:`REFERENCE_U_COLUMN`); NaN where there is none
    (a blank, negative or non-numeric cell included)."""
    extra = {str(k).strip().lower(): v for k, v in (getattr(item, "extra", None) or {}).items()}

    def number(text):
        try:
            x = float(text)
        except (TypeError, ValueError):
            return math.nan
        return x if math.isfinite(x) and x >= 0 else math.nan

    name = next((c for c in REFERENCE_COLUMNS if c in extra), None)
    return (math.nan, math.nan) if name is None else (number(extra[name]), number(extra.get(REFERENCE_U_COLUMN)))


def attach_references(records: list, item) -> list:
    """Copy a dataset item's measured reference (:func:`item_reference`) into its records."""
    ref, u = item_reference(item)
    for r in records:
        r.reference_velocity, r.reference_uncertainty = ref, u
    return records


# The worker's options and estimators are set once per process rather than pickled per image.
_WORKER_OPTIONS = None
_WORKER_ESTIMATORS: tuple = ()


def estimator_specs(estimators) -> list[tuple[str, dict]]:
    """``[(name, params)]`` of estimators given as names, specs (``"NAME:key=value"``) or
    ``(name, params)`` pairs; the parameters travel with the name to every worker."""
    from .estimators import parse_estimator_spec

    out = []
    for e in estimators:
        if isinstance(e, str):
            out.append(parse_estimator_spec(e))
        else:
            name, params = e
            out.append((name, dict(params or {})))
    return out


def _instances(estimators, options) -> tuple:
    from .estimators import Estimator, get_estimator

    if all(isinstance(e, Estimator) for e in estimators):
        return tuple(estimators)
    return tuple(get_estimator(name, options, **params) for name, params in estimator_specs(estimators))


def _init_worker(options_dict: dict, estimators=("maq",)) -> None:
    global _WORKER_OPTIONS, _WORKER_ESTIMATORS
    from .pipeline import PipelineOptions

    # One numeric thread per process: the pool already uses every core.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    _WORKER_OPTIONS = PipelineOptions.from_dict(options_dict)
    _WORKER_ESTIMATORS = _instances(estimators, _WORKER_OPTIONS)


def analyze_file(path: str, velocity: float, options=None) -> ImageRecord:
    """Read and analyse one image file with the MAQ pipeline; never raises for a bad file."""
    return measure_file(path, velocity, options, ("maq",))[0]


def measure_file(path: str, velocity: float, options=None, estimators=("maq",)) -> list[ImageRecord]:
    """Read one image file once and measure it with every estimator: one record each.

    ``estimators``: names, specs, ``(name, params)`` pairs or Estimator instances.
    Never raises for a bad file: every record then carries the read error.
    """
    from .imageio import ImageReadError, read_image

    from .measurement import measure_each

    options = options if options is not None else _WORKER_OPTIONS
    estimators = _instances(estimators, options)
    try:
        image = read_image(path)
    except ImageReadError as exc:
        error = exc.reason if hasattr(exc, "reason") else str(exc)
        return [ImageRecord(path=str(path), velocity=float(velocity), error=error, estimator=est.name,
                            params=None if est.pipeline_value else est.params())
                for est in estimators]
    # What the crop holds is measured once per image, for every estimator.
    return [ImageRecord.of_measurement(m, path, velocity) for m in measure_each(image, options, estimators)]


def judge_records(records: list[ImageRecord], options=None) -> None:
    """Set every record's measurability verdict (and its reason) in place.

    Every record is judged by :func:`blurmeter.pipeline.judge` from what it holds: its own
    value (an estimator's NaN is its not-measurable verdict), the crop's contrast, whether
    a round dark marker is in it and whether it is alone there (for estimators that need
    it). For position-sensitive estimators (``maq``) the batch is its own calibration set:
    the validity check compares each image with the median MAQ validity of the images that
    pass the checks above, and the offset check its marker offset with the offsets those
    images have at its velocity (:class:`~blurmeter.pipeline.measurability.OffsetTrend`:
    on the fixed crop the trailing end moves with the blur). See
    :mod:`blurmeter.pipeline.measurability`.
    """
    from .measurement import estimator_class
    from .pipeline.measurability import (MarkerContrast, MeasurabilityOptions, OffsetTrend, judge,
                                         reference_span)

    def contrast(r):
        return None if not math.isfinite(r.marker_contrast) else \
            MarkerContrast(math.nan, math.nan, math.nan, r.marker_contrast)

    groups: dict[str, list[ImageRecord]] = {}
    for r in records:
        groups.setdefault(r.estimator, []).append(r)
    for name, group in groups.items():
        cls = estimator_class(name)
        # A NaN offset means "no marker found" only where offsets were measured at all: a
        # results.csv from before the marker_offset_px column has none, and says nothing.
        measured = any(math.isfinite(r.marker_offset_px) for r in group if r.ok)

        def first(r):
            own = r.reason.removeprefix("not measurable: ") or "no MAQ"
            return judge(r.reading, r.valid_maq, contrast(r), options=options,
                         marker_found=math.isfinite(r.marker_offset_px) if measured else None,
                         clutter=r.marker_clutter, needs_marker_alone=cls.needs_marker_alone,
                         no_value=own)

        verdicts = {id(r): first(r) for r in group if r.ok}
        if cls.position_sensitive:
            passed = [r for r in group if r.ok and verdicts[id(r)].measurable]
            span = reference_span([r.valid_maq for r in passed])
            trend = OffsetTrend.fit([r.velocity for r in passed], [r.marker_offset_px for r in passed])
            widening = (options or MeasurabilityOptions()).max_marker_offset_px / 2.0
            for r in passed:
                verdicts[id(r)] = judge(
                    r.reading, r.valid_maq, None, span=span, options=options,
                    offset=r.marker_offset_px,
                    offset_span=trend.band(r.velocity, widening) if trend is not None else None,
                    # "at v" reads off the batch's trend line (see above).
                    offset_source=f"the batch's images at {r.velocity:g} m/s")
        for r in group:
            if not r.ok:
                r.measurable = False
                continue
            verdict = verdicts[id(r)]
            r.measurable = verdict.measurable
            if not verdict.measurable and math.isfinite(r.reading):
                r.reason = f"not measurable: {verdict.reason}"


def model_from_records(fit, pipeline, records: list[ImageRecord], *, source: str,
                       estimator: dict | None = None, velocity_source: str = "nominal",
                       reference: str | None = None):
    """The :class:`~blurmeter.calibration.CalibrationModel` of ``fit``, made from ``records``.

    Records with it what ``estimate`` checks later: for the MAQ pipeline, the validity span
    of the fitted levels and the marker offsets of the fitted images (other estimators judge
    each image themselves), and the file format of the usable training images, and which
    velocity the fit is on (``velocity_source``; ``reference`` describes the reference).
    """
    from .calibration import CalibrationModel
    from .imageio import training_format
    from .measurement import estimator_class
    from .pipeline.measurability import OffsetTrend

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


def _analyze_task(task: tuple[str, float]) -> list[ImageRecord]:
    return measure_file(task[0], task[1], None, _WORKER_ESTIMATORS)


def _worker_context():
    # Fork is the cheapest start (the children inherit the imported pipeline), but a
    # child forked while OpenCV's thread pool exists inherits the pool's state without
    # its threads and deadlocks on its first parallel call. Shrinking the parent's pool
    # to one thread first joins those threads, so the fork is clean; the children then
    # run single-threaded, which is what a process pool wants anyway.
    import cv2

    previous = cv2.getNumThreads()
    cv2.setNumThreads(1)
    return multiprocessing.get_context("fork"), previous


def run_batch(items: Iterable, options, *, workers: int = 1, estimator="maq") -> Iterator[ImageRecord]:
    """Analyse dataset items with one estimator (default the MAQ pipeline), records in input order.

    ``estimator``: a name, a spec or a ``(name, params)`` pair (see :func:`run_batch_multi`)."""
    for records in run_batch_multi(items, options, workers=workers, estimators=(estimator,)):
        yield records[0]


def run_batch_multi(items: Iterable, options, *, workers: int = 1,
                    estimators=("maq",)) -> Iterator[list[ImageRecord]]:
    """Analyse dataset items, yielding per item one record per estimator, in input order.

    Parameters
    ----------
    items : iterable of DatasetItem
        Anything with ``.path`` and ``.velocity``.
    options : PipelineOptions
        Resolved pipeline options, used for every image.
    workers : int
        Worker processes; 1 analyses in this process (no pool start-up cost).
    estimators : sequence of str or (str, dict)
        Registry names, specs (``"blur-length:exposure_s=0.01"``) or ``(name, params)``
        pairs (``blurmeter.estimators``); each image is read once. The worker
        processes measure with the same parameters.

    Yields
    ------
    list of ImageRecord
    """
    estimators = estimator_specs(estimators)
    instances = _instances(estimators, options)   # an unknown name or bad parameter fails here
    items = list(items)
    tasks = [(str(item.path), float(item.velocity)) for item in items]
    if workers <= 1 or len(tasks) <= 1:
        for item, (path, velocity) in zip(items, tasks):
            yield attach_references(measure_file(path, velocity, options, instances), item)
        return
    chunk = max(1, min(8, len(tasks) // (workers * 4)))
    context, cv_threads = _worker_context()
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                 initializer=_init_worker, initargs=(options.to_dict(), estimators)) as pool:
            for item, records in zip(items, pool.map(_analyze_task, tasks, chunksize=chunk)):
                yield attach_references(records, item)
    finally:
        import cv2

        cv2.setNumThreads(cv_threads)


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
    from .calibration import CalibrationError, calibrate, level_stats
    from .measurement import estimator_class
    from .pipeline.measurability import MeasurabilityOptions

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
    from .measurement import estimator_class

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
    from .estimators import get_estimator

    return get_estimator(name, options, **dict(params or {})).record()


def _level_dict(stat) -> dict:
    return {"velocity": stat.velocity, "n": stat.n, "n_total": stat.n_total, "maq_mean": stat.maq_mean,
            "maq_sd": stat.maq_sd, "valid": stat.valid, "nominal": stat.nominal,
            "velocity_u": stat.velocity_u}


def write_batch(records: Iterable[ImageRecord], out_dir: Path, *, options, degree: int = 2,
                max_velocity: float = 0.7,
                on_record: Callable[[ImageRecord], None] | None = None, skipped=(),
                measurability=None, figure: bool = True, estimator_params=None,
                velocity: str | None = None) -> dict:
    """Stream records into ``out_dir/results.csv``, then write the summary files.

    With ``figure`` (default) a fitted calibration is also drawn as ``calibration.png``.
    ``estimator_params``: ``{name: params}`` the estimator measured with (for the summary).

    Rows are written as images finish (a crash keeps them, without a verdict);
    once all are in, the measurability verdicts are made and ``results.csv`` is
    rewritten with them (to a temporary file, then renamed).

    Returns the summary dict (also written to ``summary.json``).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "pipeline.json").write_text(
        json.dumps({"preset": options.preset, "options": options.to_dict()}, indent=2) + "\n")
    collected: list[ImageRecord] = []
    # UTF-8 whatever the locale: reasons carry ×, …, θ, which cp1252 or latin-1 cannot encode.
    with open(out_dir / "results.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(RESULTS_COLUMNS)
        for record in records:
            if figure and not collected:
                _prefetch_matplotlib()
            writer.writerow(record.csv_row())
            fh.flush()
            collected.append(record)
            if on_record is not None:
                on_record(record)
    summary = _finish(collected, out_dir, "results.csv", "calibration.png", figure=figure, options=options,
                      degree=degree, max_velocity=max_velocity, skipped=skipped, measurability=measurability,
                      estimator_params=estimator_params, velocity=velocity)
    (out_dir / "summary.json").write_text(
        json.dumps(clean(summary), indent=2, allow_nan=False) + "\n")
    return summary


def _finish(collected, out_dir: Path, results_name: str, figure_name: str, *, figure: bool = True,
            **kw) -> dict:
    judge_records(collected, kw["measurability"])
    _write_results(out_dir / results_name, collected)
    summary, report = _summarize(collected, **kw)
    if report is not None and figure:
        est = summary["estimator"]["name"]
        from .measurement import estimator_class

        label = (f"{kw['options'].preset} preset" if estimator_class(est).pipeline_value
                 else f"estimator {est}")
        try:
            write_figure(report, collected, out_dir / figure_name, title=f"{len(collected)} images, {label}",
                         velocity_source=summary["velocity_source"])
        except (ImportError, ValueError, RuntimeError, TypeError) as exc:
            # The figure is a view of summary.json; failing to draw it loses no result.
            summary["figure_error"] = f"{figure_name} not drawn: {exc}"
    return summary


def write_batch_all(record_lists: Iterable[list[ImageRecord]], out_dir: Path, *, options, degree: int = 2,
                    max_velocity: float = 0.7, on_item: Callable[[list[ImageRecord]], None] | None = None,
                    skipped=(), measurability=None, figure: bool = True, estimator_params=None,
                    velocity: str | None = None) -> dict:
    """The ``--estimator all`` output: ``results-<name>.csv`` and ``calibration-<name>.png`` per
    estimator, and one ``summary.json``.

    The summary is that of ``maq`` (the schema of a single-estimator ``summary.json``, so
    existing readers keep working) plus ``estimators``: ``{name: summary}``, each in the same
    schema, with a calibration per estimator.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "pipeline.json").write_text(
        json.dumps({"preset": options.preset, "options": options.to_dict()}, indent=2) + "\n")
    by_name: dict[str, list[ImageRecord]] = {}
    for records in record_lists:
        for r in records:
            by_name.setdefault(r.estimator, []).append(r)
        if on_item is not None:
            on_item(records)
    summaries = {name: _finish(recs, out_dir, f"results-{name}.csv", f"calibration-{name}.png",
                               figure=figure, options=options, degree=degree, max_velocity=max_velocity,
                               skipped=skipped, measurability=measurability,
                               estimator_params=estimator_params, velocity=velocity)
                 for name, recs in by_name.items()}
    first = "maq" if "maq" in summaries else next(iter(summaries), None)
    summary = dict(summaries[first]) if first else {}
    summary["estimators"] = summaries
    # One table of refusals, per estimator, counted as each results-<name>.csv shows them.
    summary["refusals"] = {name: s["refusals"][name] for name, s in summaries.items()}
    (out_dir / "summary.json").write_text(
        json.dumps(clean(summary), indent=2, allow_nan=False) + "\n")
    return summary


def _prefetch_matplotlib() -> None:
    """Import matplotlib in a thread while the workers analyse (it takes ~1 s).

    Started once the first record is back, i.e. after the process pool has forked its
    workers: forking while another thread holds an import lock could hang a child.
    """
    import sys
    import threading

    if "matplotlib.figure" in sys.modules:
        return

    def load():
        try:
            import matplotlib

            matplotlib.use("Agg", force=False)
            import matplotlib.backends.backend_agg  # noqa: F401
            import matplotlib.figure  # noqa: F401
        except Exception:  # the figure step reports its own errors
            pass

    threading.Thread(target=load, name="matplotlib-prefetch", daemon=True).start()


def write_figure(report, records: list[ImageRecord], path: Path, *, title: str | None = None,
                 velocity_source: str = "nominal") -> Path:
    """``calibration.png`` of a report: the usable images, and the not-measurable ones as crosses
    (at their reference velocity when the fit is on the reference)."""
    from .calibration import save_calibration_figure

    def v(r):
        return r.reference_velocity if velocity_source == "reference" else r.velocity

    used = [r for r in records if r.usable]
    left_out = [r for r in records if r.ok and math.isfinite(r.reading) and r.measurable is False]
    return save_calibration_figure(
        report, [v(r) for r in used], [r.reading for r in used], path, title=title,
        excluded=([v(r) for r in left_out], [r.reading for r in left_out]))


def _write_results(path: Path, records: list[ImageRecord]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(RESULTS_COLUMNS)
        writer.writerows(r.csv_row() for r in records)
    os.replace(tmp, path)


def read_results(path: Path) -> list[ImageRecord]:
    """Read a ``results.csv`` written by :func:`write_batch`.

    Raises
    ------
    ValueError
        If a required column is missing or a number cannot be parsed (with the row number).
    """
    def num(text: str, row: int, col: str) -> float:
        if text is None or text.strip() == "":
            return math.nan
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"{path}: row {row}: column {col!r} is not a number: {text!r}") from None

    records = []
    # utf-8-sig: a results.csv saved again by a spreadsheet starts with a byte-order mark.
    try:
        text = Path(path).read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a results.csv (not UTF-8 text at byte {exc.start})") from None
    with io.StringIO(text, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in ("path", "velocity", "maq") if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}; "
                             f"expected {','.join(RESULTS_COLUMNS)}")
        for i, row in enumerate(reader, start=2):
            maq = num(row["maq"], i, "maq")
            estimator = (row.get("estimator") or "").strip() or "maq"
            value = num(row.get("value"), i, "value") if "value" in row else maq
            records.append(ImageRecord(
                path=row["path"], velocity=num(row["velocity"], i, "velocity"),
                maq=num(row["maq"], i, "maq"),
                valid_mape=num(row.get("valid_mape"), i, "valid_mape"),
                valid_rope=num(row.get("valid_rope"), i, "valid_rope"),
                valid_maq=num(row.get("valid_maq"), i, "valid_maq"),
                error=(row.get("error") or "").strip(), reason=(row.get("reason") or "").strip(),
                marker_contrast=num(row.get("marker_contrast"), i, "marker_contrast"),
                measurable=_flag(row.get("measurable"), i, path),
                marker_offset_px=num(row.get("marker_offset_px"), i, "marker_offset_px"),
                value=value, estimator=estimator,
                # Absent in a results.csv from before the reference was recorded: NaN.
                reference_velocity=num(row.get("reference_velocity"), i, "reference_velocity"),
                reference_uncertainty=num(row.get("reference_uncertainty"), i, "reference_uncertainty"),
                marker_clutter=num(row.get("marker_clutter"), i, "marker_clutter")))
    return records


def _flag(text: str | None, row: int, path) -> bool | None:
    """The ``measurable`` column: yes/no, empty (not judged, e.g. an older results.csv)."""
    value = (text or "").strip().lower()
    if value == "":
        return None
    if value in ("yes", "true", "1"):
        return True
    if value in ("no", "false", "0"):
        return False
    raise ValueError(f"{path}: row {row}: column 'measurable' must be yes or no, got {text!r}")
