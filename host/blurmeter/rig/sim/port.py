"""``sim://`` as a real pyserial port (a URL handler, like pyserial's own ``loop://``).

``serial.serial_for_url("sim://?speedup=50")`` returns a :class:`SimSerial`; a driver cannot tell
it from a board except by its extra attributes ``simulator`` (the :class:`SimulatedRig`) and
``rig_clock`` (its lock-step clock). Read timeouts are on the rig's clock: ``timeout=1`` means one
second of simulated time (which is the same as the wall clock at ``speedup=1``).
"""

from __future__ import annotations

import numbers

from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

from .board import SimulatedRig, Unplugged
from .options import parse_sim_url

__all__ = ["SimSerial"]


class SimSerial(SerialBase):
    BAUDRATES = (9600, 19200, 38400, 57600, 115200)

    def __init__(self, *args, **kwargs):
        self.simulator: SimulatedRig | None = None
        #: Set by a driver whose reader thread reads all the time: its reads then do not make
        #: simulated time pass at speedup=max (see blurmeter.rig.sim.clock).
        self.passive_reads = False
        super().__init__(*args, **kwargs)

    @property
    def rig_clock(self):
        return None if self.simulator is None else self.simulator.clock

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self.simulator is None:
            try:
                options = parse_sim_url(self._port)
            except ValueError as exc:
                raise SerialException(str(exc)) from None
            self.simulator = SimulatedRig(options)
        try:
            self.simulator.open_port()
        except Unplugged as exc:
            raise SerialException(f"could not open port {self._port}: {exc}") from None
        self._reconfigure_port()
        self.is_open = True

    def close(self) -> None:
        if self.is_open and self.simulator is not None:
            self.simulator.close_port()
        self.is_open = False

    def __del__(self):
        try:
            if self.simulator is not None:
                self.simulator.shutdown()
        except Exception:
            pass

    def _reconfigure_port(self) -> None:
        if not isinstance(self._baudrate, numbers.Integral) or not 0 < self._baudrate < 2**32:
            raise ValueError(f"invalid baudrate: {self._baudrate!r}")

    def _sim(self) -> SimulatedRig:
        if not self.is_open or self.simulator is None:
            raise PortNotOpenError()
        return self.simulator

    @property
    def in_waiting(self) -> int:
        try:
            return self._sim().in_waiting()
        except Unplugged as exc:
            raise SerialException(str(exc)) from None

    def read(self, size: int = 1) -> bytes:
        sim = self._sim()
        out = bytearray()
        timeout = self._timeout
        try:
            while len(out) < size:
                chunk = sim.read(size - len(out), timeout if not out else 0, self.passive_reads)
                if not chunk:
                    break
                out += chunk
        except Unplugged as exc:
            if out:
                return bytes(out)
            raise SerialException(f"device reports readiness to read but returned no data "
                                  f"({exc})") from None
        return bytes(out)

    def write(self, data) -> int:
        sim = self._sim()
        data = to_bytes(data)
        try:
            sim.write(data)
        except Unplugged as exc:
            raise SerialException(f"write failed: {exc}") from None
        return len(data)

    def reset_input_buffer(self) -> None:
        self._sim().discard_input()

    def reset_output_buffer(self) -> None:
        self._sim()

    @property
    def out_waiting(self) -> int:
        self._sim()
        return 0

    def _update_break_state(self):
        pass

    def _update_rts_state(self):
        pass

    def _update_dtr_state(self):
        pass

    @property
    def cts(self):
        return True

    @property
    def dsr(self):
        return True

    @property
    def ri(self):
        return False

    @property
    def cd(self):
        return True
