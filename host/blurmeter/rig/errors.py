"""Exceptions of the rig driver. Every one is a :class:`RigError` with a message for a person."""

from __future__ import annotations

__all__ = ["RigError", "RigErrorReply", "RigTimeout", "RigDisconnected", "RigProtocolError"]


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


class RigProtocolError(RigError):
    """The other end does not speak docs/protocol.md (no banner, wrong version, bad lines)."""
