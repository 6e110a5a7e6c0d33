"""The rig: its serial protocol (docs/protocol.md) and the driver that speaks it (docs/rig.md).

>>> from blurmeter.rig import open_rig
>>> with open_rig("sim://?speedup=max") as drv:          # doctest: +SKIP
...     drv.set_speed(0.5); drv.wait_stable(30).measured_mps
"""

from .driver import RigDriver, open_rig
from .errors import RigDisconnected, RigError, RigErrorReply, RigProtocolError, RigTimeout
from .link import LINK_KINDS, LinkEvent
from .ports import PortInfo, is_simulated, list_ports, open_port, register_url_handlers
from .tune import RigTuneAborted, RigTuneFailed, TuneResult
from .protocol import (
    COMMANDS,
    ERROR_TEXTS,
    FAULTS,
    LINE_MAX,
    PROTOCOL_VERSION,
    SUPPORTED_PROTOCOLS,
    TRIGGER_STATES,
    Banner,
    BeamEvent,
    ButtonEvent,
    ErrorCode,
    Event,
    FaultEvent,
    Info,
    ProtocolError,
    Reply,
    ShotEvent,
    StableEvent,
    Status,
    Telemetry,
    TriggerEvent,
    TunedEvent,
    TuneFailEvent,
    TUNE_FAILURES,
    TUNE_RECORD_STATES,
    checksum,
    format_command,
    format_legacy,
    is_unsolicited,
    parse_line,
    parse_status,
)

register_url_handlers()

__all__ = [
    "COMMANDS",
    "ERROR_TEXTS",
    "FAULTS",
    "LINE_MAX",
    "LINK_KINDS",
    "PROTOCOL_VERSION",
    "SUPPORTED_PROTOCOLS",
    "TRIGGER_STATES",
    "Banner",
    "BeamEvent",
    "ButtonEvent",
    "ErrorCode",
    "Event",
    "FaultEvent",
    "Info",
    "LinkEvent",
    "PortInfo",
    "ProtocolError",
    "Reply",
    "RigDisconnected",
    "RigDriver",
    "RigError",
    "RigErrorReply",
    "RigProtocolError",
    "RigTimeout",
    "RigTuneAborted",
    "RigTuneFailed",
    "ShotEvent",
    "StableEvent",
    "Status",
    "Telemetry",
    "TriggerEvent",
    "TUNE_FAILURES",
    "TUNE_RECORD_STATES",
    "TuneFailEvent",
    "TunedEvent",
    "TuneResult",
    "checksum",
    "format_command",
    "format_legacy",
    "is_simulated",
    "is_unsolicited",
    "list_ports",
    "open_port",
    "open_rig",
    "parse_line",
    "parse_status",
    "register_url_handlers",
]
