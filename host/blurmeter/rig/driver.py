"""The rig driver: docs/protocol.md over a pyserial port, for sessions, the CLI and the GUI.

Three threads per driver:

* the **reader** frames bytes into lines (``\\n`` or ``\\r`` ends a line; over-long lines are
  dropped), parses them, hands replies to the waiting request and everything else to the
  subscribers;
* the **link** thread connects: it waits for the ``#BLURMETER`` banner (a real board reboots when
  its port opens), checks the protocol version, pushes :attr:`RigDriver.settings`, and does all of
  that again after the board reboots on its own (a banner or ``#RESET`` mid-connection) and after
  the port vanished and came back;
* the **heartbeat** sends ``PING`` whenever the host has sent nothing for ``heartbeat_s``, so the
  board's host-silence watchdog never stops the motor while this process is alive.

Requests are one at a time (the board answers every line exactly once, in order); a reply is
matched to its request by the command it names, so a late reply to a request that timed out is
never taken for the next one's. Every wait is on the rig's clock (:mod:`blurmeter.rig.clock`).
"""

from __future__ import annotations

import logging
import threading
from typing import Any, Callable

import serial

from .clock import WallClock
from .errors import (RigDisconnected, RigError, RigErrorReply, RigFault, RigProtocolError,
                     RigReset, RigTimeout)
from .link import LinkEvent
from .ports import DEFAULT_BAUD, open_port
from .protocol import (
    Banner,
    FaultEvent,
    Info,
    ProtocolError,
    SUPPORTED_PROTOCOLS,
    Reply,
    ShotEvent,
    StableEvent,
    Status,
    Telemetry,
    TunedEvent,
    TuneFailEvent,
    format_command,
    parse_line,
    parse_status,
)
from .settings import MOTION_KEYS, SETTINGS, parse_value
from .tune import TUNE_MAX_S, TUNE_MIN_PROTOCOL, RigTuneAborted, RigTuneFailed, TuneResult

__all__ = ["RigDriver", "open_rig"]

log = logging.getLogger(__name__)

#: Longest line accepted from the board; the firmware's own are at most 96 characters.
MAX_RX_LINE = 256
_NO_BANNER_PROBE_S = 2.5  # then ask VER: a board whose DTR does not reset it sends no banner


class _NotSent(RigDisconnected):
    """A write failed: the line never reached the board."""


class _Pending:
    __slots__ = ("line", "expect", "reply", "raw", "error", "done")

    def __init__(self, line: str, expect: str | None):
        self.line = line
        self.expect = expect  # canonical command an OK reply must name; None = any reply
        self.reply: Reply | None = None
        self.raw: str | None = None
        self.error: RigError | None = None
        self.done = False


class RigDriver:
    """A connection to one rig. Use :func:`open_rig`; thread-safe; ``close()`` when done."""

    def __init__(self, url: str, settings: dict | None = None, *, heartbeat_s: float | None = 0.5,
                 connect_timeout_s: float = 10.0, retry_s: float = 1.0,
                 banner_wait_s: float = _NO_BANNER_PROBE_S, baudrate: int = DEFAULT_BAUD,
                 trace: Callable[[str, str], None] | None = None):
        self.url = url
        self.baudrate = baudrate
        #: ``trace(direction, line)`` for every line sent (``">"``) and received (``"<"``), on the
        #: thread that sent or read it; must not block (the CLI's ``--trace FILE``).
        self.trace = trace
        self.settings: dict[str, Any] = dict(settings or {})
        self.heartbeat_s = heartbeat_s or None
        self.connect_timeout_s = connect_timeout_s
        self.retry_s = retry_s
        self.banner_wait_s = banner_wait_s
        self.banner: Banner | None = None
        self.connected = False
        self.garbage_lines = 0
        self.last_status: Status | None = None
        #: The board's TUNE record as its last boot reported it (``#TUNE,OK|NONE|BAD``); None until
        #: a protocol-3 board has booted while connected (older boards have no record).
        self.tune_record: str | None = None
        self._ser: serial.SerialBase | None = None
        self._clock = WallClock()
        self._subs: list[Callable[[Any], None]] = []
        self._subs_lock = threading.Lock()
        self._req_lock = threading.RLock()
        self._pending: _Pending | None = None
        self._ready = False          # connected and settings pushed: user requests may go
        self._port_up = False        # the port is open (the reader may read)
        self._lost: str | None = None  # why the port failed, for the link thread
        self._reboot: str | None = None  # the board rebooted mid-connection
        self._need_sync = False
        self._closing = False
        self._stable: bool | None = None
        self._boot_banner_seen = False
        self._last_tx = 0.0
        self._threads: list[threading.Thread] = []
        self._reader_thread: threading.Thread | None = None
        self.simulator = None

    # ---- lifecycle ----------------------------------------------------------------------------
    def _open_port(self) -> None:
        try:
            ser = open_port(self.url, baudrate=self.baudrate)
        except (serial.SerialException, OSError) as exc:
            raise RigDisconnected(f"cannot open {self.url}: {exc}") from None
        except ValueError as exc:
            raise RigError(f"bad port {self.url!r}: {exc}") from None
        self._ser = ser
        self.simulator = getattr(ser, "simulator", None)
        self._clock = getattr(ser, "rig_clock", None) or WallClock()
        if hasattr(ser, "passive_reads"):
            ser.passive_reads = True  # the reader thread alone must not make sim time run
        self._port_up = True

    def _start(self) -> None:
        self._open_port()
        self._reader_thread = self._spawn(self._reader_loop, "rig-reader")
        try:
            self._handshake(initial=True)
        except BaseException:
            self.close(halt=False)
            raise
        self._spawn(self._link_loop, "rig-link")
        if self.heartbeat_s:
            self._spawn(self._heartbeat_loop, "rig-heartbeat")
        self._emit(LinkEvent("connected", self._describe(), self.clock()))

    def _spawn(self, target, name: str) -> threading.Thread:
        t = threading.Thread(target=target, name=name, daemon=True)
        self._threads.append(t)
        t.start()
        return t

    def close(self, halt: bool = True) -> None:
        """Stop the motor (``HALT``, best effort), end the threads and close the port. Idempotent."""
        if self._closing:
            return
        if halt and self._ready:
            try:
                self._transact(format_command("HALT"), 1.0, "HALT", need_ready=False)
            except RigError:
                pass
        self._closing = True
        self._notify()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=5)
        ser, self._ser = self._ser, None
        self._port_up = False
        self.connected = self._ready = False
        if ser is not None:
            try:
                ser.close()
            except Exception:  # a vanished port may fail to close; nothing is left to save
                pass
            sim = getattr(ser, "simulator", None)
            if sim is not None:
                sim.shutdown()

    def __enter__(self) -> "RigDriver":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- timebase -----------------------------------------------------------------------------
    def clock(self) -> float:
        """Seconds on the rig's timebase (simulated time for ``sim://``, else monotonic)."""
        return self._clock.now()

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` of rig time pass (returns early only when the driver closes)."""
        self._clock.wait_until(lambda: self._closing, seconds)

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float | None) -> bool:
        """Wait on the rig's clock until ``predicate()``; False after ``timeout_s`` rig seconds.

        ``predicate`` must be quick and must not talk to the rig (it runs under the clock's lock);
        look at state your subscriber collected instead."""
        return self._clock.wait_until(lambda: predicate() or self._closing, timeout_s) and not self._closing

    def _notify(self) -> None:
        self._clock.notify()

    # ---- subscribers --------------------------------------------------------------------------
    def subscribe(self, callback: Callable[[Any], None]) -> Callable[[], None]:
        """``callback(msg)`` for every telemetry, event, info line and :class:`LinkEvent`, on the
        reader thread (must not block). Returns the function that unsubscribes it."""
        with self._subs_lock:
            self._subs.append(callback)

        def unsubscribe() -> None:
            with self._subs_lock:
                if callback in self._subs:
                    self._subs.remove(callback)

        return unsubscribe

    def _emit(self, msg: Any) -> None:
        with self._subs_lock:
            subs = list(self._subs)
        for cb in subs:
            try:
                cb(msg)
            except Exception:  # a subscriber's bug must not stop the reader
                log.exception("rig subscriber %r failed on %r", cb, msg)

    # ---- reader -------------------------------------------------------------------------------
    def _reader_loop(self) -> None:
        buf = bytearray()
        dropping = False
        while not self._closing:
            ser = self._ser
            if not self._port_up or ser is None:
                self._clock.wait_until(lambda: self._port_up or self._closing, None, drives=False)
                buf.clear()
                dropping = False
                continue
            try:
                data = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                if self._closing:
                    return
                self._port_failed(str(exc) or type(exc).__name__)
                continue
            if not data:
                continue
            for byte in data:
                if byte in (0x0A, 0x0D):
                    if dropping:
                        dropping = False
                        self._garbage(f"line longer than {MAX_RX_LINE} characters dropped")
                    elif buf:
                        self._handle_line(bytes(buf))
                    buf.clear()
                elif not dropping:
                    buf.append(byte)
                    if len(buf) > MAX_RX_LINE:
                        dropping = True
                        buf.clear()

    def _garbage(self, detail: str) -> None:
        self.garbage_lines += 1
        self._emit(LinkEvent("garbage", detail, self.clock()))

    def _handle_line(self, raw: bytes) -> None:
        if self.trace is not None:
            self.trace("<", raw.decode("ascii", "backslashreplace"))
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            self._garbage(f"non-ASCII line {raw[:80]!r}")
            return
        if not text.strip():
            return
        try:
            msg = parse_line(text)
        except ProtocolError as exc:
            pending = self._pending
            if pending is not None and pending.expect is None and not text.startswith(("TEL,", "EVT,", "#")):
                self._complete(pending, None, text)  # send_raw: the caller judges the line
                return
            self._garbage(f"{exc}")
            return
        if isinstance(msg, Reply):
            pending = self._pending
            if pending is None or pending.done:
                log.info("reply with no request waiting (late or stray): %s", text)
                return
            if msg.ok and pending.expect is not None and msg.command != pending.expect:
                log.info("stale reply %s while waiting for %s", text, pending.expect)
                return
            if pending.expect == "PING" and pending.line == "PING" and not msg.ok:
                log.info("stale error reply %s while synchronising", text)
                return
            self._complete(pending, msg, text)
            return
        if isinstance(msg, Banner):
            self._on_banner(msg)
        elif isinstance(msg, Info) and msg.kind == "RESET":
            if self._boot_banner_seen:
                self._boot_banner_seen = False  # the #RESET that follows every banner
            elif self._ready:
                self._on_reboot(f"#RESET,{','.join(msg.args)} without a banner")
        elif isinstance(msg, Info) and msg.kind == "TUNE" and msg.args:
            self.tune_record = msg.args[0]
            self._notify()
        elif isinstance(msg, StableEvent):
            self._stable = msg.stable
            self._notify()
        elif isinstance(msg, Telemetry):
            self._stable = msg.stable
        self._emit(msg)

    def _complete(self, pending: _Pending, reply: Reply | None, raw: str) -> None:
        pending.reply = reply
        pending.raw = raw
        pending.done = True
        self._notify()

    def _on_banner(self, banner: Banner) -> None:
        self._boot_banner_seen = True
        self.tune_record = None  # until this boot's #TUNE line
        had = self.banner is not None
        self.banner = banner
        if had and self._ready:
            self._on_reboot("banner mid-connection")
        self._notify()

    def _on_reboot(self, why: str) -> None:
        self._ready = False
        self._reboot = why
        self._stable = None
        pending = self._pending
        if pending is not None and not pending.done:
            pending.error = RigReset(f"the board rebooted while {pending.line!r} was pending")
            pending.done = True
        self._notify()

    def _port_failed(self, why: str) -> None:
        was_up = self.connected
        self._port_up = False
        self._ready = self.connected = False
        self._lost = why
        pending = self._pending
        if pending is not None and not pending.done:
            pending.error = RigDisconnected(f"the port vanished while {pending.line!r} was pending: {why}")
            pending.done = True
        ser = self._ser
        if ser is not None:
            try:
                ser.close()
            except Exception:
                pass
        if was_up:
            self._emit(LinkEvent("lost", f"{self.url}: {why}", self.clock()))
        self._notify()

    # ---- link management ----------------------------------------------------------------------
    def _describe(self) -> str:
        b = self.banner
        if b is None:
            return self.url
        return (f"{self.url}: firmware {b.firmware_version}, protocol {b.protocol_version}, "
                f"{len(self.settings)} setting(s) pushed")

    def _handshake(self, initial: bool) -> None:
        """Wait for the banner (or probe with VER), check the version, push the settings."""
        got = self.wait_until(lambda: self.banner is not None or not self._port_up,
                              min(self.banner_wait_s, self.connect_timeout_s))
        if not self._port_up:
            raise RigDisconnected(f"{self.url}: the port failed during connection: {self._lost}")
        if not got:
            self._probe_version()
        self._check_version()
        if got:
            self._await_tune_record()
        self._push_settings(initial)
        self._reboot = None
        self.connected = True
        self._ready = True
        self._notify()

    def _probe_version(self) -> None:
        left = max(0.5, self.connect_timeout_s - self.banner_wait_s)
        try:
            reply = self._transact("VER", min(2.0, left), "VER", need_ready=False).reply
        except RigError:
            reply = None
        if self.banner is not None:
            return  # the banner came after all
        if reply is None or not reply.ok or len(reply.fields) != 2:
            if not self.wait_until(lambda: self.banner is not None, left):
                raise RigProtocolError(
                    f"{self.url}: no #BLURMETER banner within {self.connect_timeout_s:g} s and no "
                    "answer to VER: is this a blurmeter board at 115200 baud?")
            return
        try:
            proto = int(reply.fields[1])
        except ValueError:
            raise RigProtocolError(f"{self.url}: VER answered {reply.fields!r}") from None
        # A board that did not reboot on open: geometry unknown (0) until its next banner.
        self.banner = Banner(reply.fields[0], proto, 0, 0)

    def _check_version(self) -> None:
        b = self.banner
        if b.protocol_version not in SUPPORTED_PROTOCOLS:
            raise RigProtocolError(
                f"{self.url}: the firmware ({b.firmware_version}) speaks protocol "
                f"{b.protocol_version}; this host speaks "
                f"{' and '.join(map(str, SUPPORTED_PROTOCOLS))}: update the "
                f"{'host' if b.protocol_version > max(SUPPORTED_PROTOCOLS) else 'firmware'}")

    def _push_settings(self, initial: bool) -> None:
        for key, value in list(self.settings.items()):
            if not initial and key in MOTION_KEYS:
                continue  # a reset or a replug must never start the motor (docs/rig.md §1.3)
            line = format_command("SET", key, value)
            reply = self._transact(line, 2.0, "SET", need_ready=False).reply
            if not reply.ok:
                raise RigErrorReply(reply.code, reply.text, line)

    def _link_loop(self) -> None:
        while not self._closing:
            self._clock.wait_until(
                lambda: self._closing or not self._port_up or self._reboot is not None, None,
                drives=False)
            if self._closing:
                return
            if self._port_up and self._reboot is not None:
                why = self._reboot
                try:
                    self._handshake(initial=False) if self.banner is None else self._repush()
                    self._emit(LinkEvent("reset", f"board rebooted ({why}); "
                                                  f"{len(self.settings)} setting(s) re-pushed",
                                         self.clock()))
                except RigError as exc:
                    log.warning("after a reboot: %s", exc)
                    self._lost = f"after a reboot: {exc}"  # what a waiting request will report
                    self._emit(LinkEvent("garbage", f"re-pushing settings failed: {exc}", self.clock()))
                    self._clock.wait_until(lambda: self._closing, self.retry_s, drives=False)
                continue
            if not self._port_up:
                self._reconnect()

    def _await_tune_record(self) -> None:
        # #TUNE follows the banner within the board's first loop pass (after #RESET, #LCD).
        if self.banner.protocol_version >= TUNE_MIN_PROTOCOL:
            self.wait_until(lambda: self.tune_record is not None, 0.5)

    def _repush(self) -> None:
        self._check_version()
        self._await_tune_record()
        self._need_sync = True
        self._push_settings(initial=False)
        self._reboot = self._lost = None
        self.connected = self._ready = True
        self._notify()

    def _reconnect(self) -> None:
        while not self._closing:
            # Not a wait *for* the rig: at speedup=max only host threads that need it (a request
            # waiting for the link) make simulated time pass until the port is back.
            self._clock.wait_until(lambda: self._closing, self.retry_s, drives=False)
            if self._closing:
                return
            try:
                self._ser.open()
            except (serial.SerialException, OSError, ValueError):
                continue
            except AttributeError:
                return
            self._lost = None
            self.banner = None
            self.tune_record = None
            self._boot_banner_seen = False
            self._port_up = True
            self._notify()
            try:
                self._handshake(initial=False)
            except RigError as exc:
                log.warning("reconnecting to %s: %s", self.url, exc)
                if self._port_up:
                    self._port_failed(str(exc))
                continue
            self._emit(LinkEvent("restored", self._describe(), self.clock()))
            return

    def _heartbeat_loop(self) -> None:
        keep_pace = getattr(self._clock, "keep_pace", None)
        if keep_pace is not None:
            keep_pace(True)  # a simulated clock never runs past the next beat without us
        try:
            self._beat()
        finally:
            if keep_pace is not None:
                keep_pace(False)

    def _beat(self) -> None:
        period = self.heartbeat_s
        while not self._closing:
            left = self._last_tx + period - self.clock()
            if left > 1e-6:  # (a float remainder below the clock's 1 us must not spin)
                self._clock.wait_until(lambda: self._closing, left, drives=False)
                continue
            if not self._ready:
                self._clock.wait_until(lambda: self._ready or self._closing, None, drives=False)
                continue
            if not self._req_lock.acquire(blocking=False):
                # A request is in flight (its line fed the watchdog); look again shortly, in case
                # it is one that waits long for its reply.
                self._clock.wait_until(lambda: self._closing, period / 10, drives=False)
                continue
            try:
                self._transact("PING", 2.0, "PING", need_ready=False)
            except RigError:
                pass  # the link events tell the story; keep beating
            except Exception:  # a broken port object: keep the thread, say why once per beat
                log.exception("heartbeat to %s failed", self.url)
            finally:
                self._req_lock.release()

    # ---- requests -----------------------------------------------------------------------------
    def _transact(self, line: str, timeout: float, expect: str | None, *,
                  need_ready: bool = True) -> _Pending:
        if threading.current_thread() is self._reader_thread:
            # Its reply could only be delivered by this very thread: it would wait for ever.
            raise RigError("a subscriber callback must not talk to the rig (it runs on the reader "
                           "thread); hand the work to another thread")
        end = self.clock() + timeout
        while True:
            if self._closing:
                raise RigDisconnected("the driver is closed")
            # Wait for the link outside the lock: the link thread needs it to push settings.
            if need_ready and not self._ready and not self.wait_until(lambda: self._ready, end - self.clock()):
                raise RigDisconnected(
                    f"{self.url} is not connected ({self._lost or self._reboot or 'connecting'})")
            with self._req_lock:
                if need_ready and not self._ready:
                    continue
                try:
                    return self._transact_locked(line, timeout, expect)
                except _NotSent:
                    if not need_ready or self.clock() >= end:
                        raise RigDisconnected(f"{self.url}: the port vanished; {line!r} was not sent") from None
                    # Never reached the board, so it is safe to send once the link is back.

    def _transact_locked(self, line: str, timeout: float, expect: str | None) -> _Pending:
        if self._need_sync and line != "PING":
            self._sync(timeout)
        pending = _Pending(line, expect)
        self._pending = pending
        try:
            self._write(line)
            if not self._clock.wait_until(lambda: pending.done or self._closing, timeout):
                self._need_sync = True
                raise RigTimeout(f"no reply to {line!r} within {timeout:g} s (rig time) from {self.url}")
        finally:
            self._pending = None
        if pending.error is not None:
            raise pending.error
        if not pending.done:
            raise RigDisconnected("the driver is closed")
        return pending

    def _sync(self, timeout: float, attempts: int = 3) -> None:
        """After a timeout: a PING whose OK proves every older reply has been seen (a few tries:
        a board that was busy, or a simulator starved of CPU, gets the time to catch up)."""
        for _ in range(attempts):
            pending = _Pending("PING", "PING")
            self._pending = pending
            try:
                self._write("PING")
                answered = self._clock.wait_until(lambda: pending.done or self._closing, timeout)
            finally:
                self._pending = None
            if pending.error is not None:
                raise pending.error
            if answered:
                self._need_sync = False
                return
        raise RigTimeout(f"{self.url} does not answer PING ({attempts} tries of {timeout:g} s, rig time)")

    def _write(self, line: str) -> None:
        ser = self._ser
        if ser is None or not self._port_up:
            raise RigDisconnected(f"{self.url} is not connected")
        try:
            ser.write(line.encode("ascii") + b"\n")
        except (serial.SerialException, OSError) as exc:
            self._port_failed(str(exc))
            raise _NotSent(f"{self.url}: write failed: {exc}") from None
        self._last_tx = self.clock()
        if self.trace is not None:
            self.trace(">", line)

    def request(self, command: str, *args, timeout: float = 2.0) -> Reply:
        """Send one command (docs/protocol.md §5) and return its ``OK`` reply.

        Raises :class:`RigErrorReply` for ``ERR``, :class:`RigTimeout`, :class:`RigDisconnected`;
        ``ProtocolError`` (a ``ValueError``) for a command that cannot be expressed.
        """
        line = format_command(command, *args)
        reply = self._transact(line, timeout, command.upper()).reply
        if not reply.ok:
            raise RigErrorReply(reply.code, reply.text, line)
        return reply

    def send_raw(self, line: str, timeout: float = 2.0) -> str:
        """Send ``line`` as typed (a newline is added) and return the raw reply line.

        Whatever the board answers is returned, ``ERR`` included; an empty line gets no reply
        (returns ``""`` after ``timeout``)."""
        if "\n" in line or "\r" in line:
            raise ValueError("send_raw takes one line without line ends")
        if not line.strip(" \t"):
            with self._req_lock:
                self._write(line)
            return ""
        return self._transact(line, timeout, None).raw

    # ---- the commands, typed ------------------------------------------------------------------
    def status(self) -> Status:
        self.last_status = st = parse_status(self.request("STATUS"))
        self._stable = st.stable
        return st

    def set_speed(self, v_mps: float, direction: str | None = None) -> None:
        """Target marker speed (m/s) and, if given, direction ``"CW"``/``"CCW"``."""
        if direction is not None:
            d = direction.upper()
            if d not in ("CW", "CCW"):
                raise ValueError(f"direction must be CW or CCW, not {direction!r}")
            self.request("DIR", d)
        self.request("SPEED", float(v_mps))

    def wait_stable(self, timeout_s: float) -> Status:
        """Block until the board reports a stable speed; returns that STATUS.

        Raises :class:`RigTimeout` (with the last speeds) if it is not stable within ``timeout_s``
        seconds of rig time, :class:`RigError` if the board faults or the target is 0."""
        end = self.clock() + timeout_s
        faults: list[str] = []

        def on_msg(msg):
            if getattr(msg, "name", None) == "FAULT":
                faults.append(msg.fault)

        unsubscribe = self.subscribe(on_msg)
        try:
            while True:
                st = self.status()
                if faults:
                    raise RigFault(faults[-1], "while waiting for a stable speed")
                if st.target_mps <= 0:
                    raise RigError("wait_stable with a target speed of 0 (never stable at 0)"
                                   + (f"; last fault {st.last_fault}" if st.last_fault != "NONE" else ""))
                if st.stable:
                    return st
                left = end - self.clock()
                if left <= 0:
                    raise RigTimeout(
                        f"speed not stable within {timeout_s:g} s: target {st.target_mps:.3f} m/s, "
                        f"measured {st.measured_mps:.3f} m/s, duty {st.duty}")
                # The STABLE event wakes us at once; the STATUS poll covers a line lost to noise.
                self.wait_until(lambda: self._stable is True or bool(faults), min(left, 1.0))
        finally:
            unsubscribe()

    def tune(self, timeout_s: float = TUNE_MAX_S + 5.0,
             progress: Callable[[float], None] | None = None) -> TuneResult:
        """Identify the motor (``TUNE``, docs/firmware.md "Tuning"): the board drives a bounded
        open-loop test of at most 30 s from rest and keeps the model in its EEPROM.

        Blocks on the calling thread; :meth:`stop` or :meth:`halt` from another thread end the
        test (:class:`RigTuneAborted`), the heartbeat keeps the board's watchdog fed meanwhile.
        ``progress(elapsed_s)`` is called about twice a second. Raises :class:`RigTuneFailed`
        (``reason``) when the board gives up, :class:`RigTimeout` (after sending STOP) if neither
        event comes within ``timeout_s`` of rig time, :class:`RigErrorReply` if the board refuses
        (a latched fault, a busy trigger, a turning rod), :class:`RigError` before protocol 3."""
        b = self.banner
        if b is not None and b.protocol_version < TUNE_MIN_PROTOCOL:
            raise RigError(f"{self.url}: the firmware ({b.firmware_version}) speaks protocol "
                           f"{b.protocol_version}; TUNE needs protocol {TUNE_MIN_PROTOCOL}: "
                           "update the firmware")
        ends: list[Any] = []

        def on_msg(msg):
            if isinstance(msg, (TunedEvent, TuneFailEvent, Banner)):
                ends.append(msg)
                self._notify()

        unsubscribe = self.subscribe(on_msg)
        try:
            start = self.clock()
            self.request("TUNE")
            while not ends:
                elapsed = self.clock() - start
                if progress is not None:
                    progress(elapsed)
                if elapsed >= timeout_s:
                    try:
                        self.request("STOP")
                    except RigError:
                        pass
                    raise RigTimeout(f"TUNE: no result within {timeout_s:g} s; STOP sent")
                self.wait_until(lambda: bool(ends), min(0.5, timeout_s - elapsed))
            end = ends[0]
        finally:
            unsubscribe()
        if isinstance(end, Banner):
            raise RigTuneFailed("REBOOT")
        if isinstance(end, TuneFailEvent):
            raise (RigTuneAborted if end.reason == "ABORTED" else RigTuneFailed)(end.reason)
        self.tune_record = "OK"
        return TuneResult(end.gain_mmps_per_count, end.deadband_counts, end.tau_ms,
                          self.clock() - start)

    def stop(self) -> None:
        self.request("STOP")

    def halt(self) -> None:
        self.request("HALT")

    def clear(self) -> None:
        self.request("CLEAR")

    def abort(self) -> None:
        self.request("ABORT")

    def arm(self, n: int | None = None) -> int:
        """Arm the trigger for ``n`` shots (default: the ``shots`` setting); returns the count."""
        reply = self.request("ARM") if n is None else self.request("ARM", int(n))
        return int(reply.fields[0])

    def fire(self, wait_s: float | None = None) -> ShotEvent | None:
        """A manual shot. The board answers ``OK,FIRE`` at once and takes the shot after its
        focus lead (``focus_ms``); with ``wait_s``, wait up to that many rig seconds for the
        ``SHOT`` event, then for the trigger to be idle again, and return the shot. Raises :class:`RigTimeout` (naming the trigger state)
        when no shot came, :class:`RigFault` on a fault."""
        if wait_s is None:
            self.request("FIRE")
            return None
        shots: list[ShotEvent] = []
        faults: list[str] = []
        trig: list[str] = []

        def on_msg(msg):
            if isinstance(msg, ShotEvent) and msg.manual:
                shots.append(msg)
            elif isinstance(msg, FaultEvent):
                faults.append(msg.fault)
            elif getattr(msg, "name", None) == "TRIG":
                trig.append(msg.state)

        unsubscribe = self.subscribe(on_msg)
        try:
            self.request("FIRE")
            self.wait_until(lambda: bool(shots or faults), wait_s)
            if shots:
                # ... and the pulse and the focus release: the next FIRE or ARM is then not BUSY
                self.wait_until(lambda: bool(faults) or (bool(trig) and trig[-1] == "IDLE"), 12.0)
        finally:
            unsubscribe()
        if faults:
            raise RigFault(faults[0], "before the manual shot")
        if not shots:
            state = trig[-1] if trig else self.status().trigger_state
            raise RigTimeout(f"no shot within {wait_s:g} s (rig time) of FIRE; the trigger is in "
                             f"{state}" + (" (focus_ms lead still running)" if state == "FOCUS" else ""))
        return shots[0]

    def set_delay(self, ms: float) -> None:
        """Beam break → shutter delay (ms); remembered in :attr:`settings` (re-pushed on reset)."""
        reply = self.request("DELAY", float(ms))
        self.settings["delay_ms"] = float(reply.fields[0])

    def get(self, key: str) -> str:
        return self.request("GET", key).fields[1]

    def dump_settings(self) -> dict[str, float | int | str]:
        """Every setting the host knows (:mod:`blurmeter.rig.settings`) as the board holds it now,
        as numbers in the key's unit (grbl's ``$$``)."""
        return {s.key: parse_value(s.key, self.get(s.key)) for s in SETTINGS}

    def set(self, key: str, value) -> str:
        """``SET,key,value``; returns the value as stored and remembers it in :attr:`settings`."""
        reply = self.request("SET", key, value)
        self.settings[reply.fields[0]] = value
        return reply.fields[1]


def open_rig(url: str, settings: dict | None = None, heartbeat_s: float | None = 0.5,
             connect_timeout_s: float = 10.0, **kwargs) -> RigDriver:
    """Open ``url``, wait for the board, check its protocol, push ``settings``; see RigDriver.

    ``settings`` may hold a motion key (``speed``): it is pushed on connect only, never again
    after a board reset or a reconnect (:data:`blurmeter.rig.settings.MOTION_KEYS`).

    ``heartbeat_s=None`` turns the heartbeat off (then the board's watchdog stops the motor when
    the host sends nothing for ``wdog_ms``). Raises :class:`RigError` subclasses.
    """
    drv = RigDriver(url, settings, heartbeat_s=heartbeat_s, connect_timeout_s=connect_timeout_s,
                    **kwargs)
    drv._start()
    return drv
