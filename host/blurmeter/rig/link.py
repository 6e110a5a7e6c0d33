"""Link-state notices the driver delivers to subscribers next to the protocol's own records."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LinkEvent", "LINK_KINDS"]

#: ``connected``: banner received and settings pushed; ``lost``: the port vanished or failed;
#: ``restored``: reconnected after a loss; ``reset``: the board rebooted on its own (banner or
#: ``#RESET`` mid-connection; settings re-pushed); ``garbage``: a line that is not protocol.
LINK_KINDS = ("connected", "lost", "restored", "reset", "garbage")


@dataclass(frozen=True)
class LinkEvent:
    kind: str
    detail: str = ""
    t_s: float = 0.0  # the rig clock (RigDriver.clock) when it happened

    def __post_init__(self):
        if self.kind not in LINK_KINDS:
            raise ValueError(f"unknown link event kind {self.kind!r}")
