"""TUNE: the board identifies its motor once (docs/protocol.md §5, docs/firmware.md "Tuning").

:meth:`RigDriver.tune <blurmeter.rig.RigDriver.tune>` sends ``TUNE``, waits for the board's
``TUNED`` or ``TUNE_FAIL`` event and returns a :class:`TuneResult` or raises one of the errors
below. The board keeps the model in its EEPROM and says at every boot whether it has one
(``#TUNE,OK|NONE|BAD``, :attr:`RigDriver.tune_record`).
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import RigError

__all__ = ["TuneResult", "RigTuneFailed", "RigTuneAborted", "TUNE_MIN_PROTOCOL", "explain_failure"]

#: The first protocol version with ``TUNE``.
TUNE_MIN_PROTOCOL = 3
#: Longest the board's test may take (firmware ``kTuneMaxMs``), s of rig time.
TUNE_MAX_S = 30.0

_REASONS = {
    "ABORTED": "it was stopped (STOP, HALT, speed 0, the host-silence watchdog or a fault)",
    "NO_MOTION": "the rod never turned, even at max_duty: is it jammed, the laser on, the "
                 "tachometer wired, or max_duty too low for this motor?",
    "STALL": "the rod stopped turning during the test (a jam?)",
    "TOO_FAST": "the rod went faster than min(max_speed, 1.5 m/s): lower max_duty or raise max_speed",
    "TIMEOUT": "the speed did not settle within the test's 30 s",
    "BAD_FIT": "the speeds measured do not fit a motor model (a slipping belt, an uneven load?)",
    "REBOOT": "the board rebooted during the test",
}


def explain_failure(reason: str) -> str:
    """A sentence for a person about a ``TUNE_FAIL`` reason."""
    return _REASONS.get(reason, f"the board reported {reason}")


@dataclass(frozen=True)
class TuneResult:
    """The motor model the board identified and now uses (and keeps in EEPROM)."""

    gain_mmps_per_count: float  # marker speed per PWM duty count above the dead band, mm/s
    deadband_counts: float  # PWM duty counts static friction eats (thousandths)
    tau_ms: int  # time constant of the rod's speed, ms
    duration_s: float  # how long the test took, s of rig time

    def as_dict(self) -> dict:
        return {"gain_mmps_per_count": self.gain_mmps_per_count,
                "deadband_counts": self.deadband_counts, "tau_ms": self.tau_ms,
                "duration_s": round(self.duration_s, 3)}


class RigTuneFailed(RigError):
    """TUNE ended without a model; the board kept the one it had. ``reason`` is the board's
    (``NO_MOTION``, ``STALL``, ...) or ``REBOOT``."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(f"TUNE failed ({reason}): {explain_failure(reason)}")


class RigTuneAborted(RigTuneFailed):
    """TUNE was stopped before it finished (reason ``ABORTED``)."""
