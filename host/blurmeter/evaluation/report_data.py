"""Files the studies write and ``blurmeter report`` reads: one JSON document per study."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .._jsonsafe import clean as _clean

__all__ = ["write_study", "read_study", "write_accuracy", "STUDY_FORMAT"]

STUDY_FORMAT = "blurmeter-study"


def write_study(path, kind: str, payload: dict) -> Path:
    """Write ``{"format", "kind", ...payload}`` atomically (temp file + rename); NaN -> null."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": STUDY_FORMAT, "version": 1, "kind": kind}
    doc.update(payload)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(_clean(doc), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def read_study(path) -> dict:
    """Read a study file written by :func:`write_study` (ValueError when it is not one)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != STUDY_FORMAT:
        raise ValueError(f"{path} is not a blurmeter study file (no \"format\": \"{STUDY_FORMAT}\")")
    return doc


def write_accuracy(path, rows: list[dict], *, target_mps: float, per_level: int) -> Path:
    """The accuracy study's table (``evaluation.accuracy_study`` rows)."""
    from .accuracy import JITTER_FLOOR_MPS, SETTINGS

    settings = sorted({r["setting"] for r in rows}, key=list(SETTINGS).index)
    return write_study(path, "accuracy", {
        "target_mps": target_mps, "jitter_floor_mps": JITTER_FLOOR_MPS, "per_level": per_level,
        "degree": 2, "settings": {s: SETTINGS[s].description for s in settings}, "rows": rows})
