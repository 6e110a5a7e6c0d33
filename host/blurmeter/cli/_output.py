"""Stable machine-readable output shared by every ``--json`` command."""

from __future__ import annotations

import json
import math
from typing import Any

#: Bumped when a key is renamed or removed; new keys may be added freely.
JSON_SCHEMA_VERSION = 1


def _clean(value: Any) -> Any:
    """NaN/inf are not JSON: they become ``null`` so every consumer can parse the output."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalar
        return _clean(value.item())
    return value


def to_json(payload: dict, *, kind: str) -> str:
    """Serialise ``payload`` with the common envelope keys ``schema`` and ``kind``."""
    doc = {"schema": JSON_SCHEMA_VERSION, "kind": kind}
    doc.update(payload)
    return json.dumps(_clean(doc), indent=2, sort_keys=False, allow_nan=False)
