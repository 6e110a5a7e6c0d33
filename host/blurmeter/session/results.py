"""From committed captures to the batch schema: results rows, summary.json and the model."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

__all__ = ["image_records", "summarize_captures", "fit_model", "write_export", "EXPORT_COLUMNS"]

#: ``results.csv`` of ``session export``: the batch columns plus what the rig measured.
EXPORT_COLUMNS = ("path", "velocity", "maq", "valid_mape", "valid_rope", "valid_maq", "error",
                  "measured_velocity", "set_velocity", "delay_ms", "seq")


def image_records(folder: Path, captures) -> list:
    """:class:`blurmeter.batch.ImageRecord` of each capture row (velocity = the nominal level)."""
    from ..batch import ImageRecord

    def num(value):
        return math.nan if value is None else float(value)

    return [ImageRecord(path=str(Path(folder) / c["file"]), velocity=float(c["velocity"]), maq=num(c["maq"]),
                        valid_mape=num(c["valid_mape"]), valid_rope=num(c["valid_rope"]),
                        valid_maq=num(c["valid_maq"]), error=c["error"]) for c in captures]


def summarize_captures(folder: Path, captures, options, *, degree: int, max_velocity: float) -> dict:
    """The ``summary.json`` document of ``blurmeter batch`` for these captures."""
    from ..batch import summarize

    return summarize(image_records(folder, captures), options=options, degree=degree,
                     max_velocity=max_velocity)


def fit_model(folder: Path, captures, options, *, degree: int, max_velocity: float):
    """The calibration model (restricted fit, or the full range when that is all there is).

    Returns ``(model or None, error text)``.
    """
    import numpy as np

    from ..calibration import CalibrationError, CalibrationModel, calibrate, fit_inverse

    ok = [c for c in captures if not c["error"] and c["maq"] is not None and math.isfinite(c["maq"])]
    if not ok:
        return None, "no capture with a MAQ"
    v = np.array([c["velocity"] for c in ok], dtype=float)
    q = np.array([c["maq"] for c in ok], dtype=float)
    note = ""
    try:
        report = calibrate(v, q, degree=degree, max_velocity=max_velocity)
        fit = report.restricted if report.restricted is not None else report.full
    except CalibrationError as exc:
        try:
            fit = fit_inverse(v, q, degree)
        except CalibrationError:
            return None, str(exc)
        note = f"{exc}; the model is the full-range fit instead"
    return CalibrationModel.from_fit(fit, options, source=str(folder)), note


def write_export(out: Path, folder: Path, captures, summary: dict, model) -> list[Path]:
    """``results.csv``, ``summary.json`` and (when fitted) ``model.json`` into ``out``."""
    from ..cli._output import _clean
    from ..session.store import write_durably

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    records = image_records(folder, captures)
    lines = []
    import io

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(EXPORT_COLUMNS)
    for rec, c in zip(records, captures):
        writer.writerow(rec.csv_row() + [f"{c['measured_mps']:.3f}", f"{c['set_mps']:.3f}",
                                         f"{c['delay_ms']:.3f}", c["seq"]])
    write_durably(out / "results.csv", buf.getvalue().encode("utf-8"))
    lines.append(out / "results.csv")
    write_durably(out / "summary.json",
                  (json.dumps(_clean(summary), indent=2, allow_nan=False) + "\n").encode("utf-8"))
    lines.append(out / "summary.json")
    pipeline = summary.get("pipeline")
    if pipeline is not None:
        write_durably(out / "pipeline.json", (json.dumps(pipeline, indent=2) + "\n").encode("utf-8"))
        lines.append(out / "pipeline.json")
    if model is not None:
        model.save(out / "model.json")
        lines.append(out / "model.json")
    return lines
