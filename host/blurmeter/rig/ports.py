"""Port URLs: device paths, ``sim://``, ``simavr://`` and every URL pyserial knows.

Importing :mod:`blurmeter.rig` registers blurmeter's URL handlers with pyserial (its
``protocol_handler_packages`` mechanism), so one string names a rig everywhere (``--port``,
``--rig``, :func:`blurmeter.rig.open_rig`):

* ``/dev/ttyACM0``, ``/dev/ttyUSB0``, ``COM3`` — a board (see :func:`list_ports`);
* ``sim://?speedup=50&seed=1`` — the simulated rig (docs/rig.md lists the options);
* ``simavr://`` — the real AVR firmware in the simavr virtual rig;
* ``loop://``, ``socket://host:port``, ``rfc2217://...`` — pyserial's own.
"""

from __future__ import annotations

from dataclasses import dataclass

import serial
import serial.tools.list_ports

__all__ = ["PortInfo", "PortBusy", "DEFAULT_BAUD", "list_ports", "open_port",
           "register_url_handlers", "is_simulated"]

_HANDLERS = "blurmeter.rig.urls"
# USB vendor ids of the boards people build the rig with: Arduino, and the USB-serial chips of
# Uno/Nano clones (WCH CH340, FTDI, Silicon Labs CP210x).
_BOARD_VIDS = {0x2341: "Arduino", 0x2A03: "Arduino", 0x1A86: "CH340", 0x0403: "FTDI",
               0x10C4: "CP210x"}


def register_url_handlers() -> None:
    """Make ``sim://`` and ``simavr://`` known to ``serial.serial_for_url`` (idempotent)."""
    if _HANDLERS not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(_HANDLERS)


@dataclass(frozen=True)
class PortInfo:
    """A serial port of this computer, with what USB says about it."""

    device: str           # what to pass as --port
    description: str      # e.g. "Arduino Uno" or "USB2.0-Serial"
    hwid: str             # e.g. "USB VID:PID=2341:0043 SER=... LOCATION=1-1:1.0"
    vid: int | None
    pid: int | None
    serial_number: str | None
    manufacturer: str | None
    likely_rig: bool      # a USB vendor id of Arduino boards or their USB-serial chips

    def to_dict(self) -> dict:
        return {"device": self.device, "description": self.description, "hwid": self.hwid,
                "vid": self.vid, "pid": self.pid, "serial_number": self.serial_number,
                "manufacturer": self.manufacturer, "likely_rig": self.likely_rig}


def list_ports() -> list[PortInfo]:
    """Serial ports found by ``serial.tools.list_ports``; likely rig boards first."""
    found = []
    for p in serial.tools.list_ports.comports():
        found.append(PortInfo(
            device=p.device, description=p.description or "", hwid=p.hwid or "",
            vid=p.vid, pid=p.pid, serial_number=p.serial_number, manufacturer=p.manufacturer,
            likely_rig=p.vid in _BOARD_VIDS,
        ))
    found.sort(key=lambda info: (not info.likely_rig, info.device))
    return found


def is_simulated(url: str) -> bool:
    return url.lower().startswith(("sim://", "simavr://"))


#: The protocol's link speed (docs/protocol.md §1); ``--baud`` changes it for a board built
#: with another ``SERIAL_BAUD``.
DEFAULT_BAUD = 115200


class PortBusy(serial.SerialException):
    """Another program holds the port (pyserial's exclusive lock)."""


def open_port(url: str, *, timeout: float = 0.05, baudrate: int = DEFAULT_BAUD) -> serial.SerialBase:
    """Open ``url`` at ``baudrate`` 8N1 with a short read timeout.

    A device path (a board, a pty of ``make virtual-rig``) is opened exclusively (pyserial's
    ``exclusive=True``: an advisory ``flock`` on POSIX, sole access on Windows), so a second
    program that opens it gets :class:`PortBusy` instead of half of every line. ``sim://`` and
    ``simavr://`` give every opener its own rig and need no lock.

    Raises ``serial.SerialException`` (no such port, busy, bad URL option) or ``ValueError``.
    """
    register_url_handlers()
    extra = {} if "://" in url else {"exclusive": True}
    try:
        return serial.serial_for_url(url, baudrate=baudrate, timeout=timeout, write_timeout=2.0,
                                     **extra)
    except serial.SerialException as exc:
        if extra and "lock" in str(exc).lower():
            raise PortBusy(f"{url} is in use by another program (another `blurmeter rig`, the "
                           "window, a serial terminal); close it first") from None
        raise
