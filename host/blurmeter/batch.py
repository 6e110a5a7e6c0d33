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
                   "reference_velocity", "reference_uncertainty")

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

    @property
    def reading(self) -> float:
        """The value the level means and fits use: the MAQ for ``maq``, else ``value``."""
        return self.maq if self.estimator == "maq" else self.value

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
                num(self.reference_velocity), num(self.reference_uncertainty)]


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

    options = options if options is not None else _WORKER_OPTIONS
    estimators = _instances(estimators, options)
    try:
        image = read_image(path)
    except ImageReadError as exc:
        error = exc.reason if hasattr(exc, "reason") else str(exc)
        return [ImageRecord(path=str(path), velocity=float(velocity), error=error, estimator=est.name,
                            params=None if est.name == "maq" else est.params())
                for est in estimators]
    return [_measure(image, path, velocity, options, est) for est in estimators]


def _measure(image, path, velocity, options, est) -> ImageRecord:
    from .pipeline import analyze

    name = est.name
    record = ImageRecord(path=str(path), velocity=float(velocity), estimator=name,
                         params=None if name == "maq" else est.params())
    if name != "maq":
        try:
            result = est.measure(image)
        except (ValueError, TypeError) as exc:
            record.error = f"analysis failed: {exc}"
            return record
        record.value = float(result.value)
        record.measurable = bool(result.measurable)
        record.reason = "" if result.measurable else f"not measurable: {result.reason}"
        return record
    try:
        result = analyze(image, options=options)
    except (ValueError, TypeError) as exc:
        record.error = f"analysis failed: {exc}"
        return record
    record.maq = record.value = float(result.maq)
    record.valid_mape = float(result.valid["mape"])
    record.valid_rope = float(result.valid["rope"])
    record.valid_maq = float(result.valid["maq"])
    if result.marker is not None:
        record.marker_contrast = float(result.marker.ratio)
    record.marker_offset_px = float(result.marker_offset_px)
    if result.reason and not math.isfinite(record.maq):
        # Not an error: the image was analysed but no row survived. Keep the reason visible.
        record.reason = result.reason
    return record


def judge_records(records: list[ImageRecord], options=None) -> None:
    """Set every record's measurability verdict (and its reason) in place.

    The contrast check is per image; the validity check compares each image with
    the median MAQ validity of the images that pass the contrast check (the batch
    is its own calibration set), and the offset check its marker offset with the
    offsets those images have at its velocity: their robust (Theil-Sen, median of
    pairwise slopes) straight line of offset against velocity, because on the
    fixed crop the trailing end moves with the blur, widened by the 10th-90th
    percentile of their residuals (the trigger jitter), as a model's range of
    training offsets is. With fewer than 3 offsets or a single velocity the line
    is their median. See :mod:`blurmeter.pipeline.measurability`.
    """
    from .pipeline.measurability import MarkerContrast, judge, reference_span

    def contrast(r):
        return None if not math.isfinite(r.marker_contrast) else \
            MarkerContrast(math.nan, math.nan, math.nan, r.marker_contrast)

    # Other estimators give their own verdict; the MAQ checks below are about the pipeline.
    for r in records:
        if r.estimator != "maq" and r.ok and r.measurable is None:
            r.measurable = math.isfinite(r.reading)
    maq_records = [r for r in records if r.estimator == "maq" or not r.ok]
    first = {id(r): judge(r.maq, r.valid_maq, contrast(r), options=options)
             for r in maq_records if r.ok}
    passed = [r for r in maq_records if r.ok and first[id(r)].measurable]
    span = reference_span([r.valid_maq for r in passed])
    expected = _offset_band([(r.velocity, r.marker_offset_px) for r in passed])
    # A NaN offset means "no marker found" only where offsets were measured at all: a
    # results.csv from before the marker_offset_px column has none, and says nothing.
    measured = any(math.isfinite(r.marker_offset_px) for r in maq_records if r.ok)
    for r in maq_records:
        if not r.ok:
            r.measurable = False
            continue
        verdict = first[id(r)]
        if verdict.measurable:
            verdict = judge(r.maq, r.valid_maq, None, span=span, options=options,
                            offset=r.marker_offset_px, offset_span=expected(r.velocity),
                            # "at v" reads off the batch's trend line (see above).
                            offset_source=f"the batch's images at {r.velocity:g} m/s",
                            marker_found=math.isfinite(r.marker_offset_px) if measured else None)
        r.measurable = verdict.measurable
        if not verdict.measurable and math.isfinite(r.maq):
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

    is_maq = estimator is None or estimator["name"] == "maq"
    valids = [lv.valid for lv in fit.levels if lv.n > 0 and math.isfinite(lv.valid)] if is_maq else []
    # Levels by their key: the nominal level (a reference fit's level velocity is a mean).
    fitted_levels = {lv.nominal for lv in fit.levels if lv.n > 0}
    offsets = ([r.marker_offset_px for r in records
                if r.usable and round(r.velocity, 9) in fitted_levels] if is_maq else None)
    return CalibrationModel.from_fit(fit, pipeline, source=source,
                                     valid_span=(min(valids), max(valids)) if valids else None,
                                     image_format=training_format([r.path for r in records if r.usable]),
                                     marker_offsets=offsets, estimator=estimator,
                                     velocity_source=velocity_source, reference=reference)


def _offset_band(points) -> Callable[[float], tuple[float, float]]:
    """The batch's marker offsets (px) at a velocity, ``(lo, hi)``: a Theil-Sen line through
    the NaN-free ``(velocity, offset)`` points (their median when a line cannot be drawn)
    plus the 10th-90th percentile of the residuals (with 5 points or more)."""
    from scipy.stats import theilslopes

    pts = np.array([p for p in points if math.isfinite(p[0]) and math.isfinite(p[1])], dtype=float)
    if pts.size == 0:
        return lambda v: (math.nan, math.nan)
    v, offset = pts[:, 0], pts[:, 1]
    if len(pts) < 3 or np.unique(v).size < 2:
        slope, intercept = 0.0, float(np.median(offset))
    else:
        slope, intercept = (float(x) for x in theilslopes(offset, v)[:2])
    lo, hi = ((float(x) for x in np.percentile(offset - (intercept + slope * v), [10, 90]))
              if len(pts) >= 5 else (0.0, 0.0))

    def band(velocity: float) -> tuple[float, float]:
        centre = intercept + slope * velocity if math.isfinite(velocity) else math.nan
        return (centre + lo, centre + hi)

    return band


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
    summary: dict = {
        "images": len(records),
        "failed": sum(1 for r in records if not r.ok),
        "no_maq": sum(1 for r in ok if not math.isfinite(r.reading)),
        "not_measurable": sum(1 for r in ok if math.isfinite(r.reading) and r.measurable is False),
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
    if params is None and name != "maq":
        params = next((r.params for r in records if r.params is not None), None)
    summary["estimator"] = estimator_record(name, options, params)
    summary["units"] = dict(UNITS, value=summary["estimator"]["unit"])
    return summary, report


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
        label = f"{kw['options'].preset} preset" if est == "maq" else f"estimator {est}"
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
                reference_uncertainty=num(row.get("reference_uncertainty"), i, "reference_uncertainty")))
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
