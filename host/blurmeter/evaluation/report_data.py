"""Files the studies write and ``blurmeter report`` reads: one JSON document per study."""

from __future__ import annotations

import csv
import json
import math
import os
import re
from collections import Counter
from pathlib import Path

from .._jsonsafe import clean as _clean

__all__ = ["write_study", "read_study", "write_accuracy", "read_results", "result_counts", "STUDY_FORMAT"]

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


def read_results(path) -> tuple[list[dict], str]:
    """The rows of a batch's results CSV and the name of its value column (``value``, or ``maq`` in
    an older file). ValueError when it has no rows or no velocity/value column."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{path} has no rows")
    value_col = "value" if "value" in rows[0] else "maq"
    if value_col not in rows[0] or "velocity" not in rows[0]:
        raise ValueError(f"{path} has no velocity and maq/value columns")
    return rows, value_col


_NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


def _float(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def result_counts(rows: list[dict], value_col: str) -> dict:
    """How many frames an estimator measured, from the results CSV (the source of truth).

    Every frame is exactly one of: ``failed`` (not analysed: ``error`` set), ``refused``
    (``measurable`` is ``no``: the estimator said it cannot measure it, with or without a
    value), ``no_value`` (analysed, not refused, but no finite value) or ``measured``.
    ``refused_rate`` is ``refused`` over the analysed frames (total − failed).
    ``reasons``: the refusal reasons, most frequent first, as ``[(reason, count), ...]``; reasons
    that differ only in their numbers count as one (the first one's text stands for them)."""
    failed = refused = no_value = 0
    reasons: Counter = Counter()
    example: dict = {}
    for r in rows:
        if (r.get("error") or "").strip():
            failed += 1
        elif (r.get("measurable") or "").strip().lower() == "no":
            refused += 1
            reason = (r.get("reason") or "no reason given").strip()
            kind = _NUMBER.sub("#", reason)        # "depth 1.8 < 2.5" and "depth 2.3 < 2.5" are one reason
            reasons[kind] += 1
            example.setdefault(kind, reason)
        elif not math.isfinite(_float(r.get(value_col))):
            no_value += 1
    total = len(rows)
    analysed = total - failed
    return {"total": total, "failed": failed, "refused": refused, "no_value": no_value,
            "measured": analysed - refused - no_value,
            "refused_rate": refused / analysed if analysed else math.nan,
            "reasons": [(example[k], n) for k, n in reasons.most_common()]}
