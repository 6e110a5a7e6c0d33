"""Exceptions of the rig driver. Every one is a :class:`RigError` with a message for a person."""

from __future__ import annotations

__all__ = ["RigError", "RigErrorReply", "RigTimeout", "RigDisconnected", "RigProtocolError",
           "RigFault", "RigReset", "ERROR_KINDS", "error_kind"]


class RigError(Exception):
    """Anything that went wrong talking to the rig."""


class RigErrorReply(RigError):
    """The board answered ``ERR,<code>,<text>`` (docs/protocol.md §4)."""

    def __init__(self, code: int, text: str, request: str):
        self.code = code
        self.text = text
        self.request = request
        super().__init__(f"the rig refused {request!r}: ERR {code} ({text})")


class RigTimeout(RigError):
    """No answer (or no awaited condition) within the time allowed, on the rig's timebase."""


class RigDisconnected(RigError):
    """The port is closed, vanished, or could not be opened."""


class RigReset(RigDisconnected):
    """The board rebooted while a request waited for its reply (the reply will never come; the
    driver re-pushes the settings and the motor is off)."""


class RigProtocolError(RigError):
    """The other end does not speak docs/protocol.md (no banner, wrong version, bad lines)."""


class RigFault(RigError):
    """The board reported ``EVT,...,FAULT,<name>`` (STALL, OVERSPEED, WATCHDOG, ...) while the host
    waited for something; ``fault`` is the name (docs/protocol.md), so callers match on it, never
    on the message."""

    def __init__(self, fault: str, context: str = ""):
        self.fault = fault
        super().__init__(f"the rig faulted{' ' + context if context else ''}: {fault}")


#: The ``error_kind`` of every RigError, most specific first: what --json documents carry.
ERROR_KINDS = ((RigErrorReply, "refused"), (RigFault, "fault"), (RigTimeout, "timeout"),
               (RigReset, "reset"), (RigDisconnected, "disconnected"), (RigProtocolError, "protocol"), (RigError, "rig"))


def error_kind(exc: BaseException) -> str:
    """``refused``, ``fault``, ``timeout``, ``reset``, ``disconnected``, ``protocol`` or ``rig``."""
    for cls, kind in ERROR_KINDS:
        if isinstance(exc, cls):
            return kind
    return "rig"
