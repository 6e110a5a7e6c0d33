"""The firmware's run-time settings as the host knows them: key, unit, decimals, range, default.

This is the host's one copy of ``firmware/include/defaults.h`` (docs/protocol.md §12). The CLI's
help and its settings dump, the key checks of ``blurmeter rig set`` and the session runner's
defaults all read it; ``tests/rig/test_settings.py`` holds it to ``defaults.h`` and to the
defaults block of ``tests/vectors/protocol.txt`` (which the firmware's own suites run), as
``tests/rig/test_protocol.py`` does for ``LINE_MAX``. To add a key: add the firmware setting, its
row in protocol.md §12 and in the vectors' defaults block, then one :class:`Setting` line here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Setting", "SETTINGS", "MOTION_KEYS", "setting", "default", "parse_value",
           "check_value", "finite_number"]


@dataclass(frozen=True)
class Setting:
    key: str
    unit: str
    decimals: int      # as the firmware echoes it; 0 = a whole number
    low: float
    high: float
    default: float
    meaning: str
    #: the firmware also accepts 0 below ``low`` (0 = off), e.g. ``tel_ms``
    zero_ok: bool = False

    def parse(self, text: str) -> float | int:
        """The firmware's echo of this key as a number (an int for 0-decimal keys)."""
        value = float(text)
        return int(round(value)) if self.decimals == 0 else value

    def range_text(self) -> str:
        rng = f"{self._fmt(self.low)}..{self._fmt(self.high)} {self.unit}"
        return f"0 or {rng}" if self.zero_ok else rng

    def describe(self) -> str:
        return f"{self.key:<12} {self.range_text()} (default {self._fmt(self.default)}): {self.meaning}"

    def _fmt(self, v: float) -> str:
        return f"{v:.{self.decimals}f}"


_S = Setting
#: Every key the firmware accepts in GET/SET, in protocol.md's order.
SETTINGS: tuple[Setting, ...] = (
    _S("speed", "m/s", 3, 0, 5.0, 0.0, "target speed; same as SPEED (<= max_speed)"),
    _S("delay_ms", "ms", 3, 0, 60000.0, 0.0, "beam-break edge -> shutter; same as DELAY"),
    _S("focus_ms", "ms", 0, 0, 10000, 500, "focus lead time before a shot; same as FOCUS"),
    _S("pulse_ms", "ms", 3, 0.001, 10000.0, 100.0, "shutter pulse width; same as PULSE"),
    _S("release_ms", "ms", 0, 0, 10000, 200, "focus held after the pulse"),
    _S("shots", "count", 0, 1, 1000, 1, "shots per ARM without a count"),
    _S("stable_to_ms", "ms", 0, 0, 3600000, 30000, "ARM -> stable budget per shot; 0 = for ever"),
    _S("edge_to_ms", "ms", 0, 0, 3600000, 5000, "stable -> beam-break budget; 0 = for ever"),
    _S("tol", "m/s", 3, 0.001, 1.0, 0.010, "stability tolerance (paper: 0.01 m/s)"),
    _S("hold_n", "readings", 0, 1, 1000, 20, "consecutive in-tolerance readings"),
    _S("hold_ms", "ms", 0, 0, 600000, 0, "minimum in-tolerance time; 0 = count only"),
    _S("tel_ms", "ms", 0, 20, 60000, 0, "telemetry period; 0 = off", zero_ok=True),
    _S("wdog_ms", "ms", 0, 100, 600000, 2000, "host-silence watchdog; 0 = off", zero_ok=True),
    _S("kp", "duty/(m/s)", 3, 0, 1000.0, 0.0, "firmware 0.2's proportional gain; stored, unused"),
    _S("ki", "duty/(m/s*s)", 3, 0, 1000.0, 0.0, "firmware 0.2's integral gain; stored, unused"),
    _S("ff_gain", "duty/(m/s)", 3, 0, 1000.0, 0.0, "firmware 0.2's feed-forward slope; stored, unused"),
    _S("ff_offset", "duty", 3, 0, 255.0, 0.0, "firmware 0.2's feed-forward offset; stored, unused"),
    _S("ramp", "m/s per s", 3, 0, 100.0, 0.5, "setpoint slew limit; 0 = steps"),
    _S("max_speed", "m/s", 3, 0, 5.0, 5.0, "run-time speed ceiling"),
    _S("max_duty", "duty", 0, 0, 255, 255, "PWM ceiling"),
    _S("tach_n", "slots", 0, 1, 20, 20, "tachometer averaging window"),
    _S("tach_to_ms", "ms", 0, 100, 60000, 3000, "no beam break this long -> measured speed 0"),
    _S("glitch_pct", "%", 0, 0, 90, 40, "an edge sooner than this share of a period is a glitch"),
    _S("stall_duty", "duty", 0, 1, 255, 60, "stall detection threshold"),
    _S("stall_ms", "ms", 0, 100, 600000, 2000, "duty >= stall_duty this long, no beam -> STALL",
       zero_ok=True),
    _S("overspeed", "m/s", 3, 0, 10.0, 5.5, "measured above this -> OVERSPEED; 0 = off"),
    _S("laser", "0/1", 0, 0, 1, 1, "laser line (the tachometer needs it)"),
    _S("beam_evt", "0/1", 0, 0, 1, 0, "EVT,...,BEAM per accepted beam break"),
    _S("vref", "V", 3, 0, 50.0, 5.0, "legacy CSV field, stored and reported only"),
    _S("pulse_rate", "pulses/s", 3, 0, 1000.0, 0.0, "legacy CSV field (speed alternative)"),
    _S("motor_gain", "mm/s per duty", 3, 1.0, 200.0, 30.0,
       "motor model: marker speed per duty count above the dead band (TUNE sets it)"),
    _S("motor_deadband", "duty", 3, 0, 200.0, 0.0, "motor model: duty static friction eats (TUNE)"),
    _S("motor_tau_ms", "ms", 0, 20, 10000, 0, "motor model: time constant; 0 = not known (TUNE)",
       zero_ok=True),
)
_BY_KEY = {s.key: s for s in SETTINGS}

#: Keys that make the motor turn. Pushed once on connect when asked for, never again after a
#: board reset or a reconnect: a board comes back with the motor off and stays so (docs/rig.md §1.3).
MOTION_KEYS = frozenset({"speed", "pulse_rate"})


def setting(key: str) -> Setting:
    """The :class:`Setting` of ``key`` (case-insensitive); ``KeyError`` names every key."""
    s = _BY_KEY.get(key.strip().lower())
    if s is None:
        raise KeyError(f"unknown setting {key!r}; keys: {', '.join(_BY_KEY)}")
    return s


def default(key: str) -> float | int:
    """The firmware's default of ``key`` in its unit (an int for whole-number keys)."""
    s = setting(key)
    return int(s.default) if s.decimals == 0 else s.default


def parse_value(key: str, text: str) -> float | int | str:
    """A reply's value as a number in the key's unit; an unknown key's text stays text."""
    s = _BY_KEY.get(key.lower())
    if s is None:
        return text
    try:
        return s.parse(text)
    except ValueError:
        return text


def finite_number(text: str, what: str, unit: str) -> float:
    """``float(text)``, or a ``ValueError`` naming ``what`` and its unit for text that is not a
    number or is NaN/inf (which the protocol cannot carry)."""
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{what}: {text!r} is not a number ({unit})") from None
    if not math.isfinite(value):
        raise ValueError(f"{what}: {text!r} is not a finite number ({unit})")
    return value


def check_value(key: str, text: str) -> str:
    """``text`` as the value of ``key`` if it is a finite number the firmware could take.

    Raises ``KeyError`` (unknown key) or ``ValueError`` (not a number, not finite, a fraction on
    a whole-number key, outside the range) with a message naming the key's unit and range; the
    board would refuse these too, but a script should learn it before anything moves."""
    s = setting(key)
    value = finite_number(text, s.key, s.unit)
    if s.decimals == 0 and value != int(value):
        raise ValueError(f"{s.key}: {text!r} must be a whole number ({s.unit})")
    if not (s.low <= value <= s.high or (s.zero_ok and value == 0)):
        raise ValueError(f"{s.key}: {text} is out of range ({s.range_text()})")
    return text.strip()
