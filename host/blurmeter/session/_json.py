"""JSON text for the session's stored documents: NaN and infinities become null, numpy scalars
plain numbers (the session layer sits below the CLI and does not borrow its output module)."""

from __future__ import annotations

import json
from pathlib import Path


def _plain(obj):
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalar
        return obj.item()
    if isinstance(obj, (Path, tuple, set)):
        return str(obj) if isinstance(obj, Path) else list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def to_json_text(obj, *, indent: int | None = None) -> str:
    """``json.dumps`` that never writes ``NaN`` (it is not JSON): non-finite numbers are null."""
    loose = json.dumps(obj, default=_plain)
    return json.dumps(json.loads(loose, parse_constant=lambda _name: None), indent=indent, allow_nan=False)
