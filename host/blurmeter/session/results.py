"""From committed captures to the batch schema: results rows, summary.json and the model."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

__all__ = ["image_records", "summarize_captures", "fit_model", "write_export", "contact_sheet",
           "EXPORT_COLUMNS", "reference_context", "REFERENCE_DESCRIPTION"]

from ..batch import RESULTS_COLUMNS, ImageRecord, judge_records, model_from_records, summarize

#: ``results.csv`` of ``session export``: the batch columns plus what the rig measured.
EXPORT_COLUMNS = RESULTS_COLUMNS + ("measured_velocity", "set_velocity", "delay_ms", "seq")

#: What a session's reference speed is, as its model records it (``training.reference``).
REFERENCE_DESCRIPTION = {
    "slot": "rig tachometer: speed over the slot interval before the shot (protocol 2 SHOT slot m/s)",
    "revolution": "rig tachometer: one-revolution average at the shot (protocol 1 SHOT measured m/s)",
}


def reference_context(store) -> dict:
    """What :func:`image_records` needs besides the captures to give each its reference
    uncertainty: the level rows (their stability spread) and the slot arc of the board's banner."""
    from ..calibration.reference import slot_arc_from_banner

    return {"levels": store.levels(), "slot_arc_m": slot_arc_from_banner(store.session_row()["banner"])}


def image_records(folder: Path, captures, *, levels=None, slot_arc_m: float | None = None) -> list:
    """:class:`blurmeter.batch.ImageRecord` of each capture row (velocity = the nominal level).

    ``reference_velocity`` is the capture's reference speed (the slot speed at the shot, else the
    one-revolution average: :func:`~blurmeter.session.store.capture_reference`) and
    ``reference_uncertainty`` its standard uncertainty: the tachometer's quantisation and the
    level's stability spread (``levels``: the level rows; without them the spread is unknown and
    counts as 0). See docs/reference.md.

    The record's ``estimator`` and ``value`` are the plan's estimator's (captures from before
    schema 2 are ``maq`` with the MAQ as value); ``marker_offset_px`` is the batch convention
    (the pipeline's marker finder on the crop, NaN for captures from before it was recorded).
    Each record carries the measurability verdict of :func:`blurmeter.batch.judge_records`,
    so a session's level means and fits leave out exactly the images ``batch`` would.
    """
    from ..calibration.reference import SLOT_ARC_M, reference_u
    from ..measurement import estimator_class
    from .store import capture_reference, column

    def num(value):
        return math.nan if value is None else float(value)

    spread = {lv["level_index"]: num(column(lv, "stable_sd_mps")) for lv in (levels or [])}
    records = []
    for c in captures:
        try:
            meta = json.loads(c["meta_json"] or "{}")
            contrast, clutter = num(meta.get("marker_contrast")), num(meta.get("marker_clutter"))
        except (KeyError, IndexError, TypeError, ValueError, AttributeError):
            contrast = clutter = math.nan  # captures from before they were recorded
        name = column(c, "estimator", "maq")
        rec = ImageRecord(path=str(Path(folder) / c["file"]), velocity=float(c["velocity"]),
                          maq=num(c["maq"]), valid_mape=num(c["valid_mape"]),
                          valid_rope=num(c["valid_rope"]), valid_maq=num(c["valid_maq"]),
                          error=c["error"], reason=c["reason"] or "", marker_contrast=contrast,
                          marker_offset_px=num(column(c, "crop_marker_offset_px")), estimator=name,
                          value=num(column(c, "value", c["maq"])), marker_clutter=clutter)
        rec.reference_velocity = capture_reference(c)[0]
        rec.reference_uncertainty = reference_u(rec.reference_velocity, spread.get(c["level_index"], math.nan),
                                                slot_arc_m=slot_arc_m or SLOT_ARC_M)
        if not estimator_class(name).pipeline_value and not rec.error:
            # Another estimator's own verdict was stored with its reason (judge_records keeps it).
            flag = column(c, "measurable")
            rec.measurable = None if flag is None else bool(flag)
            rec.reason = ("" if rec.measurable is not False else
                          f"not measurable: {column(c, 'estimator_reason', '') or 'no value'}")
        records.append(rec)
    judge_records(records)
    return records


#: Why a plan with ``degree = 0`` (images only, e.g. one level) has no calibration.
NO_CALIBRATION = "no calibration asked for (the plan's degree = 0: images only)"


def summarize_captures(folder: Path, captures, options, *, degree: int, max_velocity: float,
                       estimator: dict | None = None, velocity: str = "reference", levels=None,
                       slot_arc_m: float | None = None) -> dict:
    """The ``summary.json`` document of ``blurmeter batch`` for these captures.

    ``estimator``: the plan's ``{"name", "unit", "revision", "params"}`` (its parameters as
    run, with the camera's exposure when the plan does not set it). ``velocity``: fit on the
    captures' ``"reference"`` speeds or on the ``"nominal"`` levels; ``levels``, ``slot_arc_m``:
    :func:`reference_context`.
    """
    summary = summarize(image_records(folder, captures, levels=levels, slot_arc_m=slot_arc_m),
                        options=options, degree=max(degree, 1), max_velocity=max_velocity,
                        velocity=velocity)
    if degree == 0:
        summary["calibration"] = None
        summary["calibration_error"] = NO_CALIBRATION
    if estimator is not None and summary["estimator"]["name"] == estimator["name"]:
        summary["estimator"] = dict(estimator)
    return summary


def fit_model(folder: Path, captures, options, *, degree: int, max_velocity: float,
              estimator: dict | None = None, velocity: str = "reference", levels=None,
              slot_arc_m: float | None = None):
    """The calibration model (restricted fit, or the full range when that is all there is).

    Only measurable captures with a value enter the fit, as in ``blurmeter calibrate``; the
    fit is on the plan's estimator's values and the model records that estimator
    (``estimator``: ``{"name", "unit", "revision", "params"}``, default maq), so ``blurmeter estimate``
    refuses another estimator's values. For maq the model also records the MAQ-validity span
    and the marker offsets of the fitted images; for every estimator the image format.
    ``velocity``: the captures' ``"reference"`` speeds (default; their uncertainty enters the
    model's ±) or the ``"nominal"`` levels (the paper's fit); the model records which.
    Returns ``(model or None, error text)``.
    """
    import numpy as np

    from ..batch import estimator_record, fit_velocities
    from ..calibration import CalibrationError, calibrate
    from ..measurement import estimator_class
    from .store import capture_reference

    if degree == 0:
        return None, NO_CALIBRATION
    records = image_records(folder, captures, levels=levels, slot_arc_m=slot_arc_m)
    ok = [r for r in records if r.ok and math.isfinite(r.velocity)]
    names = {r.estimator for r in ok}
    if estimator is None:
        estimator = estimator_record(names.pop() if len(names) == 1 else "maq", options)
    if names - {estimator["name"]}:
        return None, (f"the captures hold {', '.join(sorted(names))} values, not "
                      f"{estimator['name']} values")
    if not any(r.usable for r in ok):
        what = "MAQ" if estimator_class(estimator["name"]).pipeline_value else "value"
        return None, f"no measurable capture with a {what}"
    fv = fit_velocities(ok, velocity, what="the session")
    q = np.array([r.reading if r.usable else math.nan for r in ok], dtype=float)
    w = np.array([r.valid_maq for r in ok], dtype=float)
    try:
        report = calibrate(fv.velocity, q, degree=degree, max_velocity=max_velocity, valid=w,
                           partial=True, **fv.fit_kwargs())
    except CalibrationError as exc:
        return None, str(exc)
    note = ""
    fit = report.restricted
    if fit is None:
        fit = report.full
        note = f"{report.errors['restricted']}; the model is the full-range fit instead"
    kinds = {capture_reference(c)[1] for c in captures if not c["error"]}
    reference = ("; ".join(REFERENCE_DESCRIPTION[k] for k in sorted(kinds, reverse=True))
                 if fv.source == "reference" else None)
    model = model_from_records(fit, options, ok, source=str(folder), estimator=estimator,
                               velocity_source=fv.source, reference=reference)
    return model, note


def write_export(out: Path, folder: Path, captures, summary: dict, model, *, levels=None,
                 slot_arc_m: float | None = None) -> list[Path]:
    """``results.csv``, ``summary.json`` and (when fitted) ``model.json`` into ``out``."""
    from ._json import to_json_text
    from .store import write_durably

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    records = image_records(folder, captures, levels=levels, slot_arc_m=slot_arc_m)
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
                  (to_json_text(summary, indent=2) + "\n").encode("utf-8"))
    lines.append(out / "summary.json")
    pipeline = summary.get("pipeline")
    if pipeline is not None:
        write_durably(out / "pipeline.json", (json.dumps(pipeline, indent=2) + "\n").encode("utf-8"))
        lines.append(out / "pipeline.json")
    if model is not None:
        model.save(out / "model.json")
        lines.append(out / "model.json")
    return lines


def contact_sheet(folder: Path, captures, levels, options, *, tile_px: int = 220, columns: int = 6):
    """One analysis crop per level (its first capture), labelled, as an RGB uint8 image.

    What an operator looks at to see at a glance that every level's marker sits in the crop and
    blurs more as the speed rises. Returns None when there is no capture.
    """
    import cv2
    import numpy as np

    from ..imageio import ImageReadError, read_image
    from ..pipeline import apply_crop, crop_box
    from .store import column

    tiles = []
    for lv in levels:
        caps = [c for c in captures if c["level_index"] == lv["level_index"]]
        if not caps:
            continue
        c = caps[0]
        try:
            img = read_image(Path(folder) / c["file"])
            if img.ndim == 2:
                img = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
            h, w = img.shape[:2]
            box = crop_box(w, h, options, center=None if options.crop_center != "auto" else
                           (c["marker_x"] or w / 2, c["marker_y"] or h / 2))
            crop = apply_crop(img, box) if box.fits(w, h) else img
        except (ImageReadError, ValueError):
            crop = np.full((tile_px, tile_px, 3), 128, np.uint8)
        tile = cv2.resize(np.ascontiguousarray(crop), (tile_px, tile_px), interpolation=cv2.INTER_AREA)
        maq = "-" if c["maq"] is None else f"{c['maq']:.1f} px"
        name = column(c, "estimator", "maq")
        value = "" if name == "maq" else (
            f"{name} " + ("-" if column(c, "value") is None else f"{c['value']:.1f} {c['unit']}"))
        for row, text in enumerate((f"{lv['velocity']:g} m/s  n={len(caps)}", f"MAQ {maq}", value,
                                    "" if not c["error"] else "flagged")):
            if text:
                y = 18 + 18 * row
                cv2.putText(tile, text, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                            (200, 0, 0) if c["error"] else (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(tile)
    if not tiles:
        return None
    rows = (len(tiles) + columns - 1) // columns
    cols = min(columns, len(tiles))
    sheet = np.full((rows * tile_px, cols * tile_px, 3), 255, np.uint8)
    for k, tile in enumerate(tiles):
        r, q = divmod(k, columns)
        sheet[r * tile_px:(r + 1) * tile_px, q * tile_px:(q + 1) * tile_px] = tile
    return sheet
