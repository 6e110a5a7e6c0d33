"""The batch's record of one image and its ``results.csv`` row: one schema for both ways.

:data:`COLUMNS` is the only place a column is named: :data:`RESULTS_COLUMNS`,
:meth:`ImageRecord.csv_row`, :func:`write_results` and :func:`read_results` all follow it,
so a column added here is written, read back and documented in the same order.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Column", "COLUMNS", "RESULTS_COLUMNS", "UNITS", "ImageRecord", "read_results",
           "write_results"]


@dataclass(frozen=True)
class Column:
    """One column of ``results.csv``.

    ``kind``: ``"text"``, ``"number"`` (empty for NaN, ``repr`` of the float otherwise) or
    ``"flag"`` (yes / no / empty for not judged). ``written``: the record attribute written
    (default ``name``); ``read`` the attribute the cell is read into (default ``name``).
    ``default``: a text column's value when the cell is blank or the column absent.
    ``fallback``: a number column absent from an older file reads as this one.
    """

    name: str
    kind: str = "number"
    written: str = ""
    read: str = ""
    strip: bool = True
    default: str = ""
    fallback: str = ""
    required: bool = False

    @property
    def source(self) -> str:
        return self.written or self.name

    @property
    def target(self) -> str:
        return self.read or self.name


#: The columns of ``results.csv``, in file order. New columns are only ever appended (sessions
#: export in this schema and scripts index by name); ``reason`` says why a row has no MAQ.
#: ``value`` is the reading of ``estimator`` (the image MAQ for ``maq``; the MAQ columns stay
#: empty for the others).
COLUMNS = (
    Column("path", "text", strip=False, required=True),
    Column("velocity", required=True),
    Column("maq", required=True),
    Column("valid_mape"),
    Column("valid_rope"),
    Column("valid_maq"),
    Column("error", "text"),
    Column("reason", "text"),
    Column("marker_contrast"),
    Column("measurable", "flag"),
    Column("marker_offset_px"),
    # Written from the reading (the MAQ for maq); a file from before the column has the MAQ.
    Column("value", written="reading", fallback="maq"),
    Column("estimator", "text", default="maq"),
    # Absent in a results.csv from before the reference was recorded: NaN.
    Column("reference_velocity"),
    Column("reference_uncertainty"),
    Column("marker_clutter"),
)

#: Names of :data:`COLUMNS`, in file order.
RESULTS_COLUMNS = tuple(c.name for c in COLUMNS)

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
        from ..measurement import estimator_class

        return self.maq if estimator_class(self.estimator).pipeline_value else self.value

    @classmethod
    def of_measurement(cls, m, path, velocity) -> "ImageRecord":
        """The record of a :class:`~blurmeter.measurement.Measurement` (verdict left to
        :func:`~blurmeter.batch.judge_records`, which knows the batch: an error row is never
        measurable)."""
        from ..measurement import estimator_class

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
        """The ``results.csv`` row, in :data:`RESULTS_COLUMNS` order."""
        return [_format(c, getattr(self, c.source)) for c in COLUMNS]


def _format(column: Column, value) -> str:
    if column.kind == "text":
        return value
    if column.kind == "flag":
        return "" if value is None else ("yes" if value else "no")
    return "" if value is None or not math.isfinite(value) else repr(float(value))


def write_results(path: Path, records) -> None:
    """Write ``records`` as ``results.csv`` at ``path``, atomically (a temporary file, renamed)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    # UTF-8 whatever the locale: reasons carry ×, …, θ, which cp1252 or latin-1 cannot encode.
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(RESULTS_COLUMNS)
        writer.writerows(r.csv_row() for r in records)
    os.replace(tmp, path)


def read_results(path: Path) -> list[ImageRecord]:
    """Read a ``results.csv`` written by :func:`~blurmeter.batch.write_batch`.

    Columns absent from an older file read as NaN, empty or their :class:`Column` default.

    Raises
    ------
    ValueError
        If a required column is missing or a number cannot be parsed (with the row number).
    """
    # utf-8-sig: a results.csv saved again by a spreadsheet starts with a byte-order mark.
    try:
        text = Path(path).read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a results.csv (not UTF-8 text at byte {exc.start})") from None
    records = []
    with io.StringIO(text, newline="") as fh:
        reader = csv.DictReader(fh)
        names = reader.fieldnames or []
        missing = [c.name for c in COLUMNS if c.required and c.name not in names]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}; "
                             f"expected {','.join(RESULTS_COLUMNS)}")
        for i, row in enumerate(reader, start=2):
            fields = {}
            for c in COLUMNS:
                if c.name not in row and c.fallback:
                    fields[c.target] = fields[c.fallback]
                else:
                    fields[c.target] = _parse(c, row.get(c.name), i, path)
            records.append(ImageRecord(**fields))
    return records


def _parse(column: Column, text: str | None, row: int, path):
    if column.kind == "text":
        value = text or ""
        return (value.strip() if column.strip else value) or column.default
    if column.kind == "flag":
        return _flag(text, row, path, column.name)
    if text is None or text.strip() == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{path}: row {row}: column {column.name!r} is not a number: {text!r}") from None


def _flag(text: str | None, row: int, path, name: str = "measurable") -> bool | None:
    """A yes/no column; empty is not judged (e.g. an older results.csv)."""
    value = (text or "").strip().lower()
    if value == "":
        return None
    if value in ("yes", "true", "1"):
        return True
    if value in ("no", "false", "0"):
        return False
    raise ValueError(f"{path}: row {row}: column {name!r} must be yes or no, got {text!r}")
