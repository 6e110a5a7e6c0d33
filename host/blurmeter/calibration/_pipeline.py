"""Private: pipeline descriptions as stored in model files, and how two are compared."""

from __future__ import annotations

import json
import math

_MISSING = object()


def _show(value) -> str:
    return "(not set)" if value is _MISSING else json.dumps(value)


def crop_spec(options: dict) -> dict:
    """The crop *specification* in a pipeline options dict.

    Every option whose name starts with ``crop`` (for example ``crop_center``,
    ``crop_size``); a nested ``crop`` dict is flattened into it. Per-image
    crop coordinates are not part of the spec.
    """
    spec = {}
    for key, value in (options or {}).items():
        if key == "crop" and isinstance(value, dict):
            spec.update(value)
        elif key.startswith("crop"):
            spec[key] = value
    return _jsonable(spec)


def _jsonable(value):
    """Tuples become lists and numpy scalars Python numbers, as after a JSON round trip."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item") and callable(value.item) and not isinstance(value, (str, bytes)):
        return value.item()
    return value


def _pipeline_dict(pipeline) -> dict:
    """Normalise a pipeline description to ``{"preset", "options", "crop"}``.

    Accepts a dict (``{"preset", "options"[, "crop"]}``), a ``PipelineOptions``
    (anything with ``to_dict()``) or an analysis result with ``.options``.
    """
    if hasattr(pipeline, "options") and hasattr(pipeline.options, "to_dict"):
        pipeline = pipeline.options
    if hasattr(pipeline, "to_dict") and not isinstance(pipeline, dict):
        options = pipeline.to_dict()
        preset = getattr(pipeline, "preset", options.get("preset"))
        pipeline = {"preset": preset, "options": options}
    if not isinstance(pipeline, dict):
        raise TypeError(f"pipeline must be a dict or PipelineOptions, got {type(pipeline).__name__}")
    options = _jsonable(dict(pipeline.get("options") or {}))
    preset = pipeline.get("preset", options.get("preset"))
    crop = pipeline.get("crop")
    crop = _jsonable(crop) if isinstance(crop, dict) else crop_spec(options)
    return {"preset": preset, "options": options, "crop": crop}


def _same(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if math.isnan(a) and math.isnan(b):
            return True
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b

