"""What a running session reports, and the record of one capture."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["SessionEvent", "CaptureRecord", "SessionError", "EVENT_KINDS"]

#: Every ``SessionEvent.kind`` (docs/sessions.md §6 gives each one's ``data``).
EVENT_KINDS = ("level_started", "capture", "level_finished", "level_failed", "progress", "paused",
               "resumed", "log", "delay_trial", "finished", "failed", "stopped")


class SessionError(Exception):
    """The session cannot go on; the message says why and what to do.

    ``kind``: ``"disk-full"``, ``"io"``, ``"rig"``, ``"unstable"``, ``"busy"``, ``"state"``, ``"plan"``.
    """

    def __init__(self, message: str, kind: str = "state"):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class SessionEvent:
    """``kind`` is one of :data:`EVENT_KINDS`; ``data`` depends on it (a dict or a record)."""

    kind: str
    data: Any = None


@dataclass(frozen=True)
class CaptureRecord:
    """One committed capture (a row of the ``captures`` table). Units in the names."""

    id: int
    level_index: int
    n: int
    velocity: float            # nominal level, m/s
    set_mps: float
    measured_mps: float
    slot_mps: float | None
    delay_ms: float
    actual_delay_ms: float | None
    manual: bool
    direction: str
    seq: int
    file: str                  # relative to the session folder
    maq: float                 # px, NaN when no row survived
    valid_maq: float
    marker_offset_px: float | None
    error: str = ""
    reason: str = ""
    extra: dict = field(default_factory=dict)
    #: The plan's estimator and its reading (``unit``; NaN when not measurable or not recorded,
    #: e.g. a capture of a session from before estimators were recorded).
    estimator: str = "maq"
    value: float = float("nan")
    unit: str = "px"
    measurable: bool | None = None
    estimator_reason: str = ""
    #: results.csv's ``marker_offset_px``: the pipeline's marker finder on the crop (px, + = right).
    crop_marker_offset_px: float = float("nan")

    @classmethod
    def from_row(cls, row) -> "CaptureRecord":
        from .store import column

        def num(key):
            value = column(row, key)
            return float("nan") if value is None else float(value)

        estimator = column(row, "estimator", "maq")
        measurable = column(row, "measurable")
        if column(row, "estimator") is None:
            # Before schema 2 the estimator was always maq and its value the MAQ.
            value, unit = num("maq"), "px"
        else:
            value, unit = num("value"), column(row, "unit", "px")

        return cls(id=row["id"], level_index=row["level_index"], n=row["n"], velocity=row["velocity"],
                   set_mps=row["set_mps"], measured_mps=row["measured_mps"], slot_mps=row["slot_mps"],
                   delay_ms=row["delay_ms"], actual_delay_ms=row["actual_delay_ms"], manual=bool(row["manual"]),
                   direction=row["direction"], seq=row["seq"], file=row["file"], maq=num("maq"),
                   valid_maq=num("valid_maq"), marker_offset_px=row["marker_offset_px"], error=row["error"],
                   reason=row["reason"], estimator=estimator, value=value, unit=unit,
                   measurable=None if measurable is None else bool(measurable),
                   estimator_reason=column(row, "estimator_reason", ""),
                   crop_marker_offset_px=num("crop_marker_offset_px"))
