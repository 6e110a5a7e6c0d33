"""What a session measures on each capture: the MAQ pipeline and the plan's estimator.

The MAQ pipeline always runs (the GUI's overlay, the automatic delay's checks and the MAQ
columns need it); the plan's estimator (``estimator = "..."``, default ``maq``) gives the value
the calibration is fitted on, with its unit and its own measurability verdict. For ``maq`` that
value is the image MAQ itself, not a second analysis.
"""

from __future__ import annotations

import math

__all__ = ["measure_capture", "backfill_captures"]


def _db_num(x) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def measure_capture(image, options, estimator) -> dict:
    """Analyse one frame; returns the capture columns it fills (NULL-able numbers as None).

    Keys: ``maq``, ``maq_std``, ``valid_mape``, ``valid_rope``, ``valid_maq``, ``reason``,
    ``marker_contrast`` (for ``meta_json``), ``crop_marker_offset_px``, ``estimator``, ``value``,
    ``unit``, ``measurable``, ``estimator_reason`` and ``error`` (non-empty when the analysis
    itself failed).
    """
    from ..pipeline import analyze

    out = {"maq": None, "maq_std": None, "valid_mape": None, "valid_rope": None, "valid_maq": None,
           "reason": "", "marker_contrast": None, "crop_marker_offset_px": None,
           "estimator": estimator.name, "value": None, "unit": estimator.unit, "measurable": 0,
           "estimator_reason": "", "error": ""}
    try:
        result = analyze(image, options=options)
    except (ValueError, TypeError) as exc:
        out.update(error=f"analysis failed: {exc}", estimator_reason=f"analysis failed: {exc}")
        return out
    out.update(maq=_db_num(result.maq), maq_std=_db_num(getattr(result, "maq_std", math.nan)),
               valid_mape=_db_num(result.valid["mape"]), valid_rope=_db_num(result.valid["rope"]),
               valid_maq=_db_num(result.valid["maq"]), reason=result.reason or "",
               crop_marker_offset_px=_db_num(result.marker_offset_px))
    if result.marker is not None:  # the measurability check's contrast (batch's marker_contrast)
        out["marker_contrast"] = _db_num(result.marker.ratio)
    if estimator.name == "maq":
        ok = math.isfinite(result.maq)
        out.update(value=_db_num(result.maq), measurable=int(ok),
                   estimator_reason="" if ok else (result.reason or "no row survived"))
        return out
    try:
        reading = estimator.measure(image)
    except (ValueError, TypeError) as exc:
        out.update(estimator_reason=f"{estimator.name} failed: {exc}")
        return out
    out.update(value=_db_num(reading.value) if reading.measurable else None,
               measurable=int(bool(reading.measurable)),
               estimator_reason="" if reading.measurable else (reading.reason or "not measurable"))
    return out


def backfill_captures(store, options, estimator) -> list[str]:
    """Measure the committed captures of an older session that lack the estimator's columns
    or the crop marker offset (a database migrated from schema 1), from their stored images.

    Without it a resumed old session would mix captures with and without a marker offset,
    and the offset check would take the old ones for "no marker found". Returns log notes.
    """
    from ..imageio import ImageReadError, read_image

    todo = [c for c in store.captures() if c["estimator"] is None]
    if not todo:
        return []
    updates, unreadable = [], 0
    for c in todo:
        try:
            image = read_image(store.folder / c["file"])
        except (ImageReadError, OSError):
            unreadable += 1
            continue
        m = measure_capture(image, options, estimator)
        updates.append((c["id"], {k: m[k] for k in ("estimator", "value", "unit", "measurable",
                                                      "estimator_reason", "crop_marker_offset_px")}))
    store.set_capture_fields(updates)
    note = (f"measured {len(updates)} capture(s) from before schema 2 with {estimator.name} and "
            "the crop marker offset")
    if unreadable:
        note += f"; {unreadable} image(s) could not be read and keep no value"
    return [note]
