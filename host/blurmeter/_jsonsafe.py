"""Private: values made JSON-safe (NaN/inf -> null, numpy scalars -> numbers).

Shared by the core writers (model files, ``summary.json``) and the CLI's ``--json``
envelope, so every file the project writes follows the same rule.
"""

from __future__ import annotations

import math
from typing import Any


def clean(value: Any) -> Any:
    """NaN/inf are not JSON: they become ``None`` so every consumer can parse the output."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalar
        return clean(value.item())
    return value
