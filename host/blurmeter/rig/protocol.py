"""Host side of the rig's serial protocol (``docs/protocol.md``, protocol version 3).

Pure functions only: nothing here opens a port. :func:`format_command` builds request lines,
:func:`parse_line` turns any line the firmware sends into a typed record, and :func:`checksum`
is the NMEA-style XOR the firmware uses. Speeds are in m/s, times in ms (or µs where the name
says so); every field name carries its unit.

>>> format_command("SPEED", 1.5)
'SPEED,1.500'
>>> format_command("PING", checksum=True)
'PING*10'
>>> parse_line("OK,PING*38").command
'PING'
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass
from decimal import ROUND_HALF_UP, Decimal, InvalidOperation
from typing import Union

__all__ = [
    "PROTOCOL_VERSION",
    "MIN_PROTOCOL_VERSION",
    "SUPPORTED_PROTOCOLS",
    "LINE_MAX",
    "ErrorCode",
    "ERROR_TEXTS",
    "COMMANDS",
    "TRIGGER_STATES",
    "FAULTS",
    "TUNE_FAILURES",
    "TUNE_RECORD_STATES",
    "ProtocolError",
    "Banner",
    "Info",
    "Reply",
    "Status",
    "Telemetry",
    "Event",
    "TriggerEvent",
    "StableEvent",
    "ShotEvent",
    "FaultEvent",
    "ButtonEvent",
    "BeamEvent",
    "TunedEvent",
    "TuneFailEvent",
    "checksum",
    "format_command",
    "format_legacy",
    "parse_line",
    "parse_status",
    "is_unsolicited",
]

#: Protocol version this module speaks (``PROTO`` field of the banner). Version 2 added the slot
#: speed at the end of ``SHOT`` and the ``GLITCH_SHOT`` fault, version 3 ``TUNE`` (its events
#: ``TUNED``/``TUNE_FAIL``, the ``#TUNE`` boot line, the ``motor_*`` keys); lines of a version-1
#: or 2 board parse too (they just never send those).
PROTOCOL_VERSION = 3
#: Oldest protocol version whose lines this module parses.
MIN_PROTOCOL_VERSION = 1
#: Banner ``PROTO`` values this host speaks (v2 appends the last slot speed to ``SHOT``, v3 adds
#: ``TUNE``).
SUPPORTED_PROTOCOLS = tuple(range(MIN_PROTOCOL_VERSION, PROTOCOL_VERSION + 1))
#: Longest request line the firmware accepts, excluding the terminator.
LINE_MAX = 64


class ErrorCode(enum.IntEnum):
    """``ERR,<code>,<text>`` codes (docs/protocol.md section 4). Never renumbered."""

    UNKNOWN_COMMAND = 1
    BAD_ARGUMENT_COUNT = 2
    BAD_NUMBER = 3
    OUT_OF_RANGE = 4
    LINE_TOO_LONG = 5
    BAD_CHECKSUM = 6
    BUSY = 7
    INVALID_STATE = 8
    UNKNOWN_KEY = 9
    FAULT_LATCHED = 10
    BAD_ARGUMENT = 11
    BAD_CHARACTER = 12
    INPUT_LOST = 13


#: The fixed text the firmware sends with each error code.
ERROR_TEXTS: dict[ErrorCode, str] = {
    ErrorCode.UNKNOWN_COMMAND: "unknown command",
    ErrorCode.BAD_ARGUMENT_COUNT: "bad argument count",
    ErrorCode.BAD_NUMBER: "bad number",
    ErrorCode.OUT_OF_RANGE: "out of range",
    ErrorCode.LINE_TOO_LONG: "line too long",
    ErrorCode.BAD_CHECKSUM: "bad checksum",
    ErrorCode.BUSY: "busy",
    ErrorCode.INVALID_STATE: "invalid state",
    ErrorCode.UNKNOWN_KEY: "unknown key",
    ErrorCode.FAULT_LATCHED: "fault latched",
    ErrorCode.BAD_ARGUMENT: "bad argument",
    ErrorCode.BAD_CHARACTER: "bad character",
    ErrorCode.INPUT_LOST: "input lost",
}

#: Canonical command names as echoed in ``OK`` replies (``CSV`` answers the legacy line).
COMMANDS = (
    "PING", "VER", "SPEED", "DIR", "DELAY", "FOCUS", "PULSE", "ARM", "FIRE", "ABORT", "STOP",
    "HALT", "CLEAR", "STATUS", "GET", "SET", "TUNE", "CSV",
)
#: Reasons in ``EVT,...,TUNE_FAIL,<reason>`` (protocol 3), in the firmware's order.
TUNE_FAILURES = ("ABORTED", "NO_MOTION", "STALL", "TOO_FAST", "TIMEOUT", "BAD_FIT")
#: States of the EEPROM record in the ``#TUNE,<state>`` boot line (protocol 3).
TUNE_RECORD_STATES = ("NONE", "OK", "BAD")
#: Trigger state names, in the firmware's order.
TRIGGER_STATES = (
    "IDLE", "ARMED", "FOCUS", "WAIT_STABLE", "WAIT_EDGE", "DELAY", "SHUTTER", "RELEASE",
)
#: Fault names used in ``EVT,...,FAULT,<name>`` and STATUS (``NONE`` only in STATUS).
FAULTS = (
    "WATCHDOG", "STALL", "OVERSPEED", "STABLE_TIMEOUT", "EDGE_TIMEOUT", "NO_SHUTTER",
    "GLITCH_SHOT",
)


class ProtocolError(ValueError):
    """A line does not follow docs/protocol.md, or a request cannot be expressed in it."""


# ---- records -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Banner:
    """``#BLURMETER,<fw>,PROTO,<n>,SLOTS,<n>,RADIUS_MM,<n>`` sent once at boot."""

    firmware_version: str
    protocol_version: int
    slots_per_rev: int
    radius_mm: int


@dataclass(frozen=True)
class Info:
    """Other ``#`` information lines, e.g. ``#RESET,WATCHDOG`` or ``#LCD,ABSENT``."""

    kind: str  # "RESET", "LCD", ...
    args: tuple[str, ...]


@dataclass(frozen=True)
class Reply:
    """``OK,<CMD>,...`` (``ok`` True) or ``ERR,<code>,<text>`` (``ok`` False)."""

    ok: bool
    command: str | None  # OK replies: canonical command name
    fields: tuple[str, ...]  # OK replies: the fields after the command name, as text
    code: int | None  # ERR replies
    text: str | None  # ERR replies
    checksummed: bool  # the line carried a valid *XX suffix

    @property
    def error(self) -> ErrorCode | None:
        """The error as an :class:`ErrorCode` (None for OK or an unknown future code)."""
        if self.code is None:
            return None
        try:
            return ErrorCode(self.code)
        except ValueError:
            return None


@dataclass(frozen=True)
class Status:
    """Fields of ``OK,STATUS,...``."""

    target_mps: float
    measured_mps: float
    duty: int
    direction: str  # "CW" or "CCW" (requested)
    stable: bool
    trigger_state: str
    shots_done: int
    shots_remaining: int
    last_fault: str  # "NONE" or one of FAULTS


@dataclass(frozen=True)
class Telemetry:
    """``TEL,...`` sent every ``tel_ms`` ms."""

    t_ms: int
    target_mps: float
    setpoint_mps: float
    measured_mps: float
    duty: int
    direction: str
    stable: bool
    trigger_state: str


@dataclass(frozen=True)
class Event:
    """``EVT,<t_ms>,<name>,...``; the known names parse to the subclasses below."""

    t_ms: int
    name: str
    args: tuple[str, ...]


@dataclass(frozen=True)
class TriggerEvent(Event):
    state: str


@dataclass(frozen=True)
class StableEvent(Event):
    stable: bool


@dataclass(frozen=True)
class ShotEvent(Event):
    seq: int
    measured_mps: float
    target_mps: float
    delay_ms: float  # the delay the shot was timed with (0 for a manual shot)
    actual_delay_ms: float  # confirmed shutter start minus the beam-break edge
    manual: bool
    #: Protocol 2: marker speed over the last slot interval before the shot (m/s); None from a
    #: protocol-1 board, whose SHOT line has no such field.
    slot_mps: float | None = None


@dataclass(frozen=True)
class FaultEvent(Event):
    fault: str


@dataclass(frozen=True)
class ButtonEvent(Event):
    press: str  # "SHORT" or "LONG"


@dataclass(frozen=True)
class BeamEvent(Event):
    edge_us: int  # micros() timestamp of the accepted edge


@dataclass(frozen=True)
class TunedEvent(Event):
    """``EVT,<t>,TUNED,<gain>,<deadband>,<tau_ms>`` (protocol 3): the motor model TUNE learned."""

    gain_mmps_per_count: float  # steady marker speed per PWM duty count above the dead band
    deadband_counts: float  # duty counts static friction eats (3 decimals; a firmware before the
    # fractional dead band sends whole counts, which parse too)
    tau_ms: int  # time constant of the rod's speed


@dataclass(frozen=True)
class TuneFailEvent(Event):
    """``EVT,<t>,TUNE_FAIL,<reason>`` (protocol 3): TUNE ended without a model (one of
    :data:`TUNE_FAILURES`); the board kept the model it had."""

    reason: str


Line = Union[Banner, Info, Reply, Telemetry, Event]

# ---- checksum and numbers ------------------------------------------------------------------

_HEX2 = re.compile(r"[0-9A-Fa-f]{2}")
_DECIMAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)")
_INT = re.compile(r"-?\d+")
_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def checksum(text: str) -> int:
    """NMEA-style checksum of a line body.

    Parameters
    ----------
    text : str
        The part of a line before ``*`` (ASCII).

    Returns
    -------
    int
        XOR of all its bytes, 0..255; sent as two upper-case hex digits after ``*``.
    """
    value = 0
    for byte in text.encode("ascii"):
        value ^= byte
    return value


def _split_checksum(line: str) -> tuple[str, bool]:
    """Strip and verify a ``*XX`` suffix; returns (body, had_checksum)."""
    if "*" not in line:
        return line, False
    body, _, suffix = line.partition("*")
    if not _HEX2.fullmatch(suffix):
        raise ProtocolError(f"malformed checksum suffix in {line!r}")
    if int(suffix, 16) != checksum(body):
        raise ProtocolError(
            f"checksum mismatch in {line!r}: got {suffix}, computed {checksum(body):02X}"
        )
    return body, True


def _format_arg(value: object) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, (float, Decimal)):
        if isinstance(value, float) and not math.isfinite(value):
            raise ProtocolError(f"cannot send a non-finite number: {value!r}")
        try:
            # str() of a float is its shortest round-trip text, so 1.2345 rounds like the
            # firmware would round the text "1.2345": half away from zero.
            dec = Decimal(str(value)).quantize(Decimal("0.001"), rounding=ROUND_HALF_UP)
        except InvalidOperation as exc:
            raise ProtocolError(f"cannot send {value!r}") from exc
        text = format(dec, "f")
        return "0.000" if text == "-0.000" else text
    if isinstance(value, str):
        if value != value.strip() or not value or any(c in value for c in ",*\r\n"):
            raise ProtocolError(f"argument {value!r} is empty, padded or contains , * or a newline")
        if not all(0x20 <= ord(c) <= 0x7E for c in value):
            raise ProtocolError(f"argument {value!r} has characters outside printable ASCII")
        return value
    raise ProtocolError(f"cannot send an argument of type {type(value).__name__}")


def _finish(body: str, with_checksum: bool) -> str:
    line = f"{body}*{checksum(body):02X}" if with_checksum else body
    if len(line) > LINE_MAX:
        raise ProtocolError(f"request is {len(line)} characters, the firmware accepts {LINE_MAX}")
    return line


def format_command(name: str, *args: object, checksum: bool = False) -> str:
    """Build one request line (without the ``\\n`` terminator).

    Parameters
    ----------
    name : str
        Command name, e.g. ``"SPEED"``; sent upper-case.
    *args
        Arguments: ``float``/``Decimal`` are sent with 3 decimals (m/s, ms; rounded half away
        from zero like the firmware), ``int`` as is, ``bool`` as 1/0, ``str`` verbatim
        (setting keys, ``CW``/``CCW``).
    checksum : bool
        Append the ``*XX`` suffix; the firmware then checksums its reply too.

    Returns
    -------
    str
        The line, at most :data:`LINE_MAX` characters.

    Raises
    ------
    ProtocolError
        For a malformed name or argument, or a line longer than the firmware accepts.
    """
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z]+", name):
        raise ProtocolError(f"bad command name {name!r}")
    upper = name.upper()
    if upper not in COMMANDS or upper == "CSV":
        raise ProtocolError(f"unknown command {name!r} (the legacy line is format_legacy)")
    body = ",".join([upper] + [_format_arg(a) for a in args])
    return _finish(body, checksum)


def format_legacy(
    delay_ms: float,
    vref_v: float,
    pulse_rate_hz: float,
    target_mps: float,
    *,
    checksum: bool = False,
) -> str:
    """Build the paper's CSV line ``delay_ms,vref,pulse_rate,target_speed`` (docs/protocol.md §6).

    Parameters
    ----------
    delay_ms : float
        Capture delay after the beam break (ms).
    vref_v : float
        The original rig's voltage reference (V); stored and reported only.
    pulse_rate_hz : float
        Tachometer pulses per second; the speed setpoint when ``target_mps`` is 0.
    target_mps : float
        Target marker speed (m/s).
    checksum : bool
        Append the ``*XX`` suffix.

    Returns
    -------
    str
        The line, every value with 3 decimals.
    """
    values = (delay_ms, vref_v, pulse_rate_hz, target_mps)
    body = ",".join(_format_arg(float(v) if isinstance(v, int) else v) for v in values)
    return _finish(body, checksum)


def _num(text: str, what: str) -> float:
    if not _DECIMAL.fullmatch(text):
        raise ProtocolError(f"{what}: {text!r} is not a number")
    return float(text)


def _int(text: str, what: str) -> int:
    if not _INT.fullmatch(text):
        raise ProtocolError(f"{what}: {text!r} is not an integer")
    return int(text)


def _flag(text: str, what: str) -> bool:
    if text not in ("0", "1"):
        raise ProtocolError(f"{what}: {text!r} is not 0 or 1")
    return text == "1"


def _choice(text: str, allowed: tuple[str, ...], what: str) -> str:
    if text not in allowed:
        raise ProtocolError(f"{what}: {text!r} is not one of {', '.join(allowed)}")
    return text


def _want(fields: list[str], n: int, line: str) -> None:
    if len(fields) != n:
        raise ProtocolError(f"expected {n} fields, got {len(fields)}: {line!r}")


# ---- parsing -------------------------------------------------------------------------------


def is_unsolicited(line: str) -> bool:
    """True for telemetry, events and the banner: lines that are not replies."""
    return line.startswith(("TEL,", "EVT,", "#"))


def _parse_event(fields: list[str], line: str) -> Event:
    if len(fields) < 3:
        raise ProtocolError(f"event without a name: {line!r}")
    t_ms = _int(fields[1], "event time")
    name = fields[2]
    args = tuple(fields[3:])
    if name == "TRIG":
        _want(fields, 4, line)
        return TriggerEvent(t_ms, name, args, _choice(args[0], TRIGGER_STATES, "trigger state"))
    if name == "STABLE":
        _want(fields, 4, line)
        return StableEvent(t_ms, name, args, _flag(args[0], "stable"))
    if name == "SHOT":
        if len(fields) != 10:  # protocol 1 had no slot speed
            _want(fields, 9, line)
        return ShotEvent(
            t_ms, name, args,
            seq=_int(args[0], "shot sequence"),
            measured_mps=_num(args[1], "measured speed"),
            target_mps=_num(args[2], "target speed"),
            delay_ms=_num(args[3], "delay"),
            actual_delay_ms=_num(args[4], "actual delay"),
            manual=_choice(args[5], ("AUTO", "MANUAL"), "shot kind") == "MANUAL",
            slot_mps=_num(args[6], "slot speed") if len(args) > 6 else None,
        )
    if name == "FAULT":
        _want(fields, 4, line)
        return FaultEvent(t_ms, name, args, _choice(args[0], FAULTS, "fault"))
    if name == "BUTTON":
        _want(fields, 4, line)
        return ButtonEvent(t_ms, name, args, _choice(args[0], ("SHORT", "LONG"), "button press"))
    if name == "BEAM":
        _want(fields, 4, line)
        return BeamEvent(t_ms, name, args, _int(args[0], "edge time"))
    if name == "TUNED":
        _want(fields, 6, line)
        return TunedEvent(t_ms, name, args, _num(args[0], "motor gain"),
                          _num(args[1], "motor dead band"), _int(args[2], "motor time constant"))
    if name == "TUNE_FAIL":
        _want(fields, 4, line)
        return TuneFailEvent(t_ms, name, args, _choice(args[0], TUNE_FAILURES, "tune failure"))
    if not _WORD.fullmatch(name):
        raise ProtocolError(f"bad event name {name!r}")
    # A newer firmware may add events: keep them, untyped, rather than fail.
    return Event(t_ms, name, args)


def parse_line(line: str) -> Line:
    """Parse one line sent by the firmware.

    Parameters
    ----------
    line : str
        The line, with or without its ``\\r\\n`` terminator.

    Returns
    -------
    Banner | Info | Reply | Telemetry | Event
        Events with a known name come back as their subclass (:class:`ShotEvent`, ...);
        ``#`` lines other than the banner are :class:`Info`.

    Raises
    ------
    ProtocolError
        If the line is empty, has a wrong checksum, an unknown kind, a wrong field count or a
        malformed field.
    """
    text = line.rstrip("\r\n")
    if not text:
        raise ProtocolError("empty line")
    if any(not 0x20 <= ord(c) <= 0x7E for c in text):
        raise ProtocolError(f"non-printable character in {line!r}")

    if text.startswith("#"):
        fields = text.split(",")
        if fields[0] != "#BLURMETER":
            if not _WORD.fullmatch(fields[0][1:]):
                raise ProtocolError(f"bad information line: {line!r}")
            return Info(fields[0][1:], tuple(fields[1:]))
        if len(fields) < 8 or fields[2::2][:3] != [
            "PROTO", "SLOTS", "RADIUS_MM"
        ]:
            raise ProtocolError(f"not a blurmeter banner: {line!r}")
        return Banner(
            firmware_version=fields[1],
            protocol_version=_int(fields[3], "protocol version"),
            slots_per_rev=_int(fields[5], "slots"),
            radius_mm=_int(fields[7], "radius"),
        )

    if text.startswith(("TEL,", "EVT,")):
        if "*" in text:
            raise ProtocolError(f"unsolicited lines carry no checksum: {line!r}")
        fields = text.split(",")
        if fields[0] == "EVT":
            return _parse_event(fields, line)
        _want(fields, 9, line)
        return Telemetry(
            t_ms=_int(fields[1], "telemetry time"),
            target_mps=_num(fields[2], "target speed"),
            setpoint_mps=_num(fields[3], "setpoint"),
            measured_mps=_num(fields[4], "measured speed"),
            duty=_int(fields[5], "duty"),
            direction=_choice(fields[6], ("CW", "CCW"), "direction"),
            stable=_flag(fields[7], "stable"),
            trigger_state=_choice(fields[8], TRIGGER_STATES, "trigger state"),
        )

    body, checked = _split_checksum(text)
    fields = body.split(",")
    if fields[0] == "OK":
        if len(fields) < 2 or fields[1] not in COMMANDS:
            raise ProtocolError(f"OK reply without a known command: {line!r}")
        return Reply(True, fields[1], tuple(fields[2:]), None, None, checked)
    if fields[0] == "ERR":
        _want(fields, 3, line)
        code = _int(fields[1], "error code")
        if code < 1:
            raise ProtocolError(f"bad error code in {line!r}")
        return Reply(False, None, (), code, fields[2], checked)
    raise ProtocolError(f"unknown line kind: {line!r}")


def parse_status(reply: Reply) -> Status:
    """Typed fields of an ``OK,STATUS,...`` reply.

    Parameters
    ----------
    reply : Reply
        A parsed ``OK,STATUS`` reply.

    Returns
    -------
    Status

    Raises
    ------
    ProtocolError
        If it is another reply or a field is malformed.
    """
    if not reply.ok or reply.command != "STATUS":
        raise ProtocolError("not a STATUS reply")
    f = reply.fields
    if len(f) != 9:
        raise ProtocolError(f"STATUS has 9 fields, got {len(f)}")
    return Status(
        target_mps=_num(f[0], "target speed"),
        measured_mps=_num(f[1], "measured speed"),
        duty=_int(f[2], "duty"),
        direction=_choice(f[3], ("CW", "CCW"), "direction"),
        stable=_flag(f[4], "stable"),
        trigger_state=_choice(f[5], TRIGGER_STATES, "trigger state"),
        shots_done=_int(f[6], "shots done"),
        shots_remaining=_int(f[7], "shots remaining"),
        last_fault=_choice(f[8], ("NONE",) + FAULTS, "last fault"),
    )
