"""Headless batch analysis of an image dataset.

``run_batch`` analyses every image of a :class:`~blurmeter.datasets.Dataset`
in worker processes and yields one :class:`ImageRecord` per image, in dataset
order. A file that cannot be read or analysed becomes a record with an
``error`` instead of stopping the run. ``write_batch`` streams the records to
``results.csv`` as they arrive (so a crash mid-run keeps every finished row)
and then writes ``summary.json`` and ``pipeline.json``.

One module per concept: ``records`` (the record, the ``results.csv`` schema and its
I/O), ``reference`` (reference speeds, the fit's velocity), ``measure`` (one file, every
estimator), ``verdicts`` (measurability of a batch), ``pool`` (worker processes),
``summary`` (``summary.json``, the model of a batch), ``writers`` (the output folder),
``figure`` (``calibration.png``, matplotlib prefetched) and ``timing`` (start-up,
analysis and figure times).
"""

from .figure import write_figure
from .measure import analyze_file, estimator_specs, measure_file
from .pool import run_batch, run_batch_multi
from .records import COLUMNS, RESULTS_COLUMNS, UNITS, Column, ImageRecord, read_results, write_results
from .reference import (REFERENCE_COLUMNS, REFERENCE_U_COLUMN, FitVelocities, attach_references,
                        fit_velocities, item_reference)
from .summary import estimator_record, model_from_records, refusal_counts, summarize
from .timing import BatchTiming
from .verdicts import judge_records
from .writers import write_batch, write_batch_all

__all__ = ["COLUMNS", "RESULTS_COLUMNS", "UNITS", "Column", "ImageRecord", "read_results", "write_results",
           "REFERENCE_COLUMNS", "REFERENCE_U_COLUMN", "FitVelocities", "attach_references",
           "fit_velocities", "item_reference", "analyze_file", "estimator_specs", "measure_file",
           "judge_records", "run_batch", "run_batch_multi", "estimator_record", "model_from_records",
           "refusal_counts", "summarize", "write_batch", "write_batch_all", "write_figure",
           "BatchTiming"]
