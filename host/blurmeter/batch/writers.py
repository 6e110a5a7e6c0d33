"""The batch's output folder: ``results.csv`` streamed as images finish, then ``summary.json``,
``pipeline.json`` and the calibration figure."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Callable, Iterable

from .._jsonsafe import clean
from .figure import prefetch_matplotlib, wait_for_prefetch, write_figure
from .records import RESULTS_COLUMNS, ImageRecord, write_results
from .summary import _summarize
from .timing import BatchTiming
from .verdicts import judge_records

__all__ = ["write_batch", "write_batch_all"]


def write_batch(records: Iterable[ImageRecord], out_dir: Path, *, options, degree: int = 2,
                max_velocity: float = 0.7,
                on_record: Callable[[ImageRecord], None] | None = None, skipped=(),
                measurability=None, figure: bool = True, estimator_params=None,
                velocity: str | None = None, timing: BatchTiming | None = None) -> dict:
    """Stream records into ``out_dir/results.csv``, then write the summary files.

    With ``figure`` (default) a fitted calibration is also drawn as ``calibration.png``.
    ``estimator_params``: ``{name: params}`` the estimator measured with (for the summary).
    ``timing``: gets the figure's drawing time (``figure_s``).

    Rows are written as images finish (a crash keeps them, without a verdict);
    once all are in, the measurability verdicts are made and ``results.csv`` is
    rewritten with them (to a temporary file, then renamed).

    Returns the summary dict (also written to ``summary.json``).
    """
    out_dir = _prepare(out_dir, options)
    collected: list[ImageRecord] = []
    # UTF-8 whatever the locale: reasons carry ×, …, θ, which cp1252 or latin-1 cannot encode.
    with open(out_dir / "results.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(RESULTS_COLUMNS)
        for record in records:
            if figure and not collected:
                prefetch_matplotlib()
            writer.writerow(record.csv_row())
            fh.flush()
            collected.append(record)
            if on_record is not None:
                on_record(record)
    summary = _finish(collected, out_dir, "results.csv", "calibration.png", figure=figure, timing=timing,
                      options=options, degree=degree, max_velocity=max_velocity, skipped=skipped,
                      measurability=measurability, estimator_params=estimator_params, velocity=velocity)
    _write_summary(out_dir, summary)
    return summary


def write_batch_all(record_lists: Iterable[list[ImageRecord]], out_dir: Path, *, options, degree: int = 2,
                    max_velocity: float = 0.7, on_item: Callable[[list[ImageRecord]], None] | None = None,
                    skipped=(), measurability=None, figure: bool = True, estimator_params=None,
                    velocity: str | None = None, timing: BatchTiming | None = None) -> dict:
    """The ``--estimator all`` output: ``results-<name>.csv`` and ``calibration-<name>.png`` per
    estimator, and one ``summary.json``.

    The summary is that of ``maq`` (the schema of a single-estimator ``summary.json``, so
    existing readers keep working) plus ``estimators``: ``{name: summary}``, each in the same
    schema, with a calibration per estimator. ``timing`` gets the figures' drawing time.
    """
    out_dir = _prepare(out_dir, options)
    by_name: dict[str, list[ImageRecord]] = {}
    for records in record_lists:
        if figure and not by_name:
            prefetch_matplotlib()
        for r in records:
            by_name.setdefault(r.estimator, []).append(r)
        if on_item is not None:
            on_item(records)
    summaries = {name: _finish(recs, out_dir, f"results-{name}.csv", f"calibration-{name}.png",
                               figure=figure, timing=timing, options=options, degree=degree,
                               max_velocity=max_velocity, skipped=skipped, measurability=measurability,
                               estimator_params=estimator_params, velocity=velocity)
                 for name, recs in by_name.items()}
    first = "maq" if "maq" in summaries else next(iter(summaries), None)
    summary = dict(summaries[first]) if first else {}
    summary["estimators"] = summaries
    # One table of refusals, per estimator, counted as each results-<name>.csv shows them.
    summary["refusals"] = {name: s["refusals"][name] for name, s in summaries.items()}
    _write_summary(out_dir, summary)
    return summary


def _prepare(out_dir: Path, options) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "pipeline.json").write_text(
        json.dumps({"preset": options.preset, "options": options.to_dict()}, indent=2) + "\n")
    return out_dir


def _write_summary(out_dir: Path, summary: dict) -> None:
    (out_dir / "summary.json").write_text(json.dumps(clean(summary), indent=2, allow_nan=False) + "\n")


def _finish(collected, out_dir: Path, results_name: str, figure_name: str, *, figure: bool = True,
            timing: BatchTiming | None = None, **kw) -> dict:
    """Judge the records, rewrite their results file with the verdicts, summarise, draw."""
    judge_records(collected, kw["measurability"])
    write_results(out_dir / results_name, collected)
    summary, report = _summarize(collected, **kw)
    wait_for_prefetch()  # matplotlib is not thread-safe: its warm-up drawing ends first
    if report is not None and figure:
        from ..measurement import estimator_class

        est = summary["estimator"]["name"]
        label = (f"{kw['options'].preset} preset" if estimator_class(est).pipeline_value
                 else f"estimator {est}")
        t0 = time.monotonic()
        try:
            write_figure(report, collected, out_dir / figure_name, title=f"{len(collected)} images, {label}",
                         velocity_source=summary["velocity_source"])
        except (ImportError, ValueError, RuntimeError, TypeError) as exc:
            # The figure is a view of summary.json; failing to draw it loses no result.
            summary["figure_error"] = f"{figure_name} not drawn: {exc}"
        if timing is not None:
            drawn = time.monotonic() - t0
            timing.figure_s = drawn if timing.figure_s != timing.figure_s else timing.figure_s + drawn
    return summary
