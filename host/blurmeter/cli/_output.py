"""Stable machine-readable output shared by every ``--json`` command."""

from __future__ import annotations

import json

from .._jsonsafe import clean

#: Bumped when a key is renamed or removed; new keys may be added freely.
JSON_SCHEMA_VERSION = 1


_clean = clean  # the name the commands used before the helper moved to blurmeter._jsonsafe


def to_json(payload: dict, *, kind: str) -> str:
    """Serialise ``payload`` with the common envelope keys ``schema`` and ``kind``."""
    doc = {"schema": JSON_SCHEMA_VERSION, "kind": kind}
    doc.update(payload)
    return json.dumps(_clean(doc), indent=2, sort_keys=False, allow_nan=False)
