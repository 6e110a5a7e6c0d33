"""Reading lines of protocol versions this host accepts but ``protocol.py`` may not parse yet.

Protocol 2 (the firmware team's next version) appends one field to ``SHOT``: the speed over the
last slot interval. Until ``protocol.parse_line`` knows it, the driver parses the first nine
fields and keeps the tenth here, so a PROTO 2 board works with this host unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

from .protocol import Line, ProtocolError, ShotEvent, parse_line

__all__ = ["SUPPORTED_PROTOCOLS", "ShotEventV2", "parse_any"]

#: Banner ``PROTO`` values this host speaks.
SUPPORTED_PROTOCOLS = (1, 2)


@dataclass(frozen=True)
class ShotEventV2(ShotEvent):
    last_interval_mps: float | None = None  # PROTO 2: speed over the last slot interval (m/s)


def parse_any(text: str, protocol: int) -> Line:
    """``parse_line``, plus the PROTO 2 ``SHOT`` line; raises ProtocolError like it."""
    try:
        return parse_line(text)
    except ProtocolError:
        fields = text.split(",")
        if protocol >= 2 and len(fields) == 10 and fields[0] == "EVT" and fields[2] == "SHOT":
            base = parse_line(",".join(fields[:9]))
            try:
                extra = float(fields[9])
            except ValueError:
                raise ProtocolError(f"SHOT: bad last-interval speed in {text!r}") from None
            return ShotEventV2(**{k: getattr(base, k) for k in base.__dataclass_fields__},
                               last_interval_mps=extra)
        raise
