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
    ``marker_contrast`` and ``marker_clutter`` (for ``meta_json``), ``crop_marker_offset_px``, ``estimator``, ``value``,
    ``unit``, ``measurable``, ``estimator_reason`` and ``error`` (non-empty when the analysis
    itself failed).
    """
    from ..measurement import measure

    out = {"maq": None, "maq_std": None, "valid_mape": None, "valid_rope": None, "valid_maq": None,
           "reason": "", "marker_contrast": None, "marker_clutter": None, "crop_marker_offset_px": None,
           "estimator": estimator.name, "value": None, "unit": estimator.unit, "measurable": 0,
           "estimator_reason": "", "error": ""}
    m = measure(image, options, estimator, pipeline=True)
    if m.error and m.analysis is None:
        out.update(error=m.error, estimator_reason=m.error)
        return out
    result = m.analysis
    out.update(maq=_db_num(m.maq), maq_std=_db_num(m.maq_std),
               valid_mape=_db_num(m.valid["mape"]), valid_rope=_db_num(m.valid["rope"]),
               valid_maq=_db_num(m.valid["maq"]), reason=result.reason or "",
               crop_marker_offset_px=_db_num(m.facts.marker_offset_px),
               marker_clutter=_db_num(m.facts.marker_clutter))
    if m.facts.marker is not None:  # the measurability check's contrast (batch's marker_contrast)
        out["marker_contrast"] = _db_num(m.facts.marker.ratio)
    if m.error:
        out.update(estimator_reason=f"{estimator.name} failed: {m.error.removeprefix('analysis failed: ')}")
        return out
    # The verdict of blurmeter.measure: the estimator's own, and what the crop holds.
    out.update(value=_db_num(m.value) if m.measurable else None, measurable=int(m.measurable),
               estimator_reason="" if m.measurable else m.reason)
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
