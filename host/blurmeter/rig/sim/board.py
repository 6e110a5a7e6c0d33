"""The simulated rig: the firmware's own ``bm::Rig`` (via ``_core``) under the plant model.

The Python side plays the board's glue exactly where ``firmware/test/host/rig_sim.h`` does: it
steps the plant 1 ms at a time, hands each beam-break edge (exact, interpolated time) first to
the edge-shot "interrupt" and then to the rig, fires a scheduled shutter at its planned instant
(a timer compare lands exactly), polls the rig, and sends its lines to the host as ``\\r\\n``
terminated bytes. Faults from the URL (stall, glitches, unplug, garbage) and from tests
(:meth:`reset`, :meth:`unplug`, :meth:`jam`, :meth:`press_button`) act on that loop.
"""

from __future__ import annotations

import collections
import ctypes
import heapq
import logging
import random
import threading
import time
from dataclasses import dataclass

from ..protocol import ShotEvent, parse_line
from ._core import load_core
from .clock import SimClock
from .options import SimOptions
from .plant import Plant, slot_arc_m

__all__ = ["SimulatedRig", "ShotTruth", "Unplugged"]

log = logging.getLogger(__name__)

_STEP_US = 1000
_CHUNK_US = 5000
#: The board's EEPROM (an ATmega328P's 1 KiB) carried across a reboot.
_EEPROM_BYTES = 1024
_M32 = 0xFFFFFFFF
# Geometry of firmware/include/config.h (the banner repeats it; checked at boot).
_SLOTS = 20
_RADIUS_MM = 500


class Unplugged(Exception):
    """The simulated USB cable is out."""


@dataclass(frozen=True)
class ShotTruth:
    """What really happened at a shot (the simulator knows; a real rig never does).

    ``t_s``: rig time the shutter opened; ``true_speed_mps``: the rod's speed then;
    ``marker_arc_mm``: signed arc distance of the marker from the camera's optical axis at that
    instant, positive = downstream in the direction of motion (0 = centred); ``delay_ms``: the
    delay the shot was timed with; ``edge_t_s``: the beam break it was timed from (a manual
    shot: the last beam break before it); ``boot``: which boot of the board (seq restarts at 1
    after every reset).
    """

    seq: int
    t_s: float
    true_speed_mps: float
    direction: str
    marker_arc_mm: float
    delay_ms: float
    manual: bool = False
    edge_t_s: float | None = None
    boot: int = 0


def _unwrap(ref_us: int, t32: int) -> int:
    """Full-width time of a 32-bit micros() value near ``ref_us``."""
    d = (t32 - (ref_us & _M32)) & _M32
    if d >= 1 << 31:
        d -= 1 << 32
    return ref_us + d


class SimulatedRig:
    """One simulated board and rod. Thread-safe: every entry point takes ``clock.cond``."""

    def __init__(self, options: SimOptions):
        self.options = options
        self.clock = SimClock(options.speedup)
        self._core = load_core()
        self._b = self._core.bm_new()
        self._rng = random.Random(options.seed)
        self.plant = Plant(options.plant, slot_arc_m(_RADIUS_MM, _SLOTS))
        self._out = bytearray()
        self._truth: dict[int, ShotTruth] = {}
        self._edges: collections.deque[tuple[int, float]] = collections.deque(maxlen=4096)
        self._linebuf = ctypes.create_string_buffer(256)
        self._u1, self._u2 = ctypes.c_uint32(), ctypes.c_uint32()
        self.boots = 0
        self._boot_us = 0
        self.powered = True
        self.port_open = False
        self._unplug_at: int | None = None
        self._replug_at: int | None = None
        self._stall_at: int | None = None
        self._button_release_at: int | None = None
        self._beam = False                 # the beam is interrupted now
        self._fall_at: int | None = None   # when it comes back
        self._runner: threading.Thread | None = None
        self._stop = False
        self._reader_busy = False
        self._urgent = False  # unread output that time must wait for (see _loop)
        self.lines_sent = 0
        self.edges = 0
        self.glitches = 0

    # ---- port side (SimSerial) ----------------------------------------------------------------
    def open_port(self) -> None:
        with self.clock.cond:
            if self._replug_at is not None:
                raise Unplugged("the simulated rig is unplugged")
            first = self.boots == 0
            self.port_open = True
            self._out.clear()
            self._urgent = False
            now = self.clock.t_us
            if first:
                o = self.options
                if o.stall_after_s is not None:
                    self._stall_at = now + int(o.stall_after_s * 1e6)
                if o.unplug_after_s is not None:
                    self._unplug_at = now + int(o.unplug_after_s * 1e6)
            # Opening the port pulls DTR, which reboots an Uno: the host reads the banner.
            self._boot("POWERON" if first or not self.powered else "EXTERNAL")
            self.clock.notify()
        self._start_runner()

    def close_port(self) -> None:
        with self.clock.cond:
            self.port_open = False
            keep_running = self._replug_at is not None
            self.clock.cond.notify_all()
        if not keep_running:
            self._stop_runner()

    def shutdown(self) -> None:
        self.close_port()
        self._stop_runner()

    def write(self, data: bytes) -> None:
        with self.clock.cond:
            self._check_plugged()
            if self.powered:
                now = self._b32(self.clock.t_us)
                core, b = self._core, self._b
                for byte in data:
                    core.bm_byte(b, bytes((byte,)), now)
                    if byte == 0x0A:
                        core.bm_poll(b, now)  # the glue's loop polls between serial bursts
                core.bm_poll(b, now)
                self._collect()
            self.clock.cond.notify_all()

    def read(self, size: int, timeout_s: float | None, passive: bool = False) -> bytes:
        """Up to ``size`` bytes; waits up to ``timeout_s`` of rig time for the first one.

        A plain read makes simulated time pass while it waits (the host waits for the rig); a
        ``passive`` one (the driver's reader thread) does not, and also gives up after
        ``timeout_s`` of wall time so its thread can look around."""
        clock = self.clock
        with clock.cond:
            if passive and self._reader_busy:
                self._reader_busy = False
                clock.cond.notify_all()
            self._check_plugged()
            if not self._out and timeout_s != 0:
                def ready() -> bool:
                    return bool(self._out) or self._replug_at is not None or not self.port_open

                if passive:
                    end_us = None if timeout_s is None else clock.t_us + int(timeout_s * 1e6)
                    end_wall = None if timeout_s is None else time.monotonic() + timeout_s
                    while not ready():
                        if end_us is not None and (clock.t_us >= end_us or time.monotonic() >= end_wall):
                            break
                        clock.cond.wait(0.05 if timeout_s is None else min(0.05, timeout_s))
                else:
                    clock.wait_until(ready, timeout_s)
                self._check_plugged()
            n = min(size, len(self._out))
            data = bytes(self._out[:n])
            del self._out[:n]
            if passive:
                # Until it comes back for more, the reader is handling what it got.
                self._reader_busy = n > 0 and self._urgent
            if not self._out:
                self._urgent = False
                if n:
                    clock.cond.notify_all()  # the runner may be holding time until this was read
            return data

    def in_waiting(self) -> int:
        with self.clock.cond:
            self._check_plugged()
            return len(self._out)

    def discard_input(self) -> None:
        with self.clock.cond:
            self._out.clear()
            self._urgent = False
            self._urgent = False

    def _check_plugged(self) -> None:
        if self.clock.failure is not None:
            raise Unplugged(self.clock.failure)
        if self._replug_at is not None:
            raise Unplugged("device disconnected (simulated unplug)")

    # ---- test and fault API -------------------------------------------------------------------
    def shot_truth(self, seq: int) -> ShotTruth | None:
        """The truth of shot ``seq`` of the current boot (None if there was no such shot)."""
        with self.clock.cond:
            return self._truth.get(seq)

    def reset(self, cause: str = "WATCHDOG") -> None:
        """The board reboots on its own (a brown-out, the AVR watchdog): settings to defaults."""
        with self.clock.cond:
            self._boot(cause)
            self.clock.cond.notify_all()

    def unplug(self, duration_s: float) -> None:
        """Pull the USB cable now for ``duration_s`` of rig time (the board loses power)."""
        with self.clock.cond:
            self._unplug_now(duration_s)

    def jam(self, jammed: bool = True) -> None:
        """A hand on the rod: it stops dead and produces no beam breaks."""
        with self.clock.cond:
            self.plant.jammed = jammed

    def press_button(self, hold_s: float = 0.1) -> None:
        """Press the rig's button now and release it ``hold_s`` later (rig time)."""
        with self.clock.cond:
            self._core.bm_button(self._b, 1, self._b32(self.clock.t_us))
            self._button_release_at = self.clock.t_us + int(hold_s * 1e6)

    def inject(self, data: bytes) -> None:
        """Bytes that reach the host as if the board had sent them (line noise)."""
        with self.clock.cond:
            self._out += data
            self._urgent = True
            self.clock.cond.notify_all()

    def state(self) -> dict:
        """The plant's true state: ``v_mps`` (signed), ``x_m``, ``duty`` (0..255), ``t_s``."""
        with self.clock.cond:
            return {"t_s": self.clock.now(), "v_mps": self.plant.v, "x_m": self.plant.x,
                    "duty": self._core.bm_duty(self._b), "ccw": bool(self._core.bm_ccw(self._b)),
                    "focus": bool(self._core.bm_focus(self._b)), "edges": self.edges,
                    "glitches": self.glitches, "powered": self.powered, "boots": self.boots}

    def advance(self, seconds: float) -> None:
        """Run the simulation ``seconds`` of rig time now, in the calling thread (for tests that
        drive the raw port without a reader; the host then sees everything at once)."""
        with self.clock.cond:
            self._advance_to(self.clock.t_us + int(seconds * 1e6))
            self.clock.cond.notify_all()

    # ---- the loop ----------------------------------------------------------------------------
    def _start_runner(self) -> None:
        if self._runner is not None and self._runner.is_alive():
            return
        self._stop = False
        self._runner = threading.Thread(target=self._run, name="sim-rig", daemon=True)
        self._runner.start()

    def _stop_runner(self) -> None:
        with self.clock.cond:
            self._stop = True
            self.clock.cond.notify_all()
        r = self._runner
        if r is not None and r is not threading.current_thread():
            r.join(timeout=5)

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # a simulator bug must not freeze the host's clock waits
            log.exception("the simulated rig stopped")
            with self.clock.cond:
                self.clock.fail(f"the simulated rig stopped: {exc!r}")

    def _loop(self) -> None:
        clock = self.clock
        with clock.cond:
            while not self._stop:
                # Lock-step: at speedup=max the host reads what the board said before time
                # moves on (a reply, an event), as it would have had the time to in reality.
                # Likewise an unplug: time waits until the host has noticed (closed the port).
                if clock.speedup is None and self.port_open and (
                        self._urgent or self._reader_busy or self._replug_at is not None):
                    clock.cond.wait(0.05)
                    continue
                target = clock.target_us(_CHUNK_US)
                if target is None:
                    clock.cond.wait(0.002 if clock.speedup is not None else 0.05)
                    continue
                self._advance_to(target)
                clock.cond.notify_all()
                clock.cond.wait(0)  # let host threads in between chunks (the lock is not fair)

    def _advance_to(self, target_us: int) -> None:
        while self.clock.t_us < target_us:
            self._step()

    def _b32(self, t_us: int) -> int:
        """``t_us`` as the board's ``micros()``: counted from its last boot, like an Uno's (so a
        BEAM ``edge_us`` and an event's ``t_ms`` share one origin), 32 bits wide."""
        return (t_us - self._boot_us) & _M32

    def _boot(self, cause: str) -> None:
        self.boots += 1
        self.powered = True
        self._truth.clear()
        self._boot_us = self.clock.t_us
        if self.boots > 1:
            # A reboot clears the whole board, its peripherals too (the shutter timer, the edge
            # capture): a fresh one, not only Rig::begin on the old state. Its EEPROM (TUNE's
            # record) survives, as a real board's does.
            eeprom = ctypes.create_string_buffer(_EEPROM_BYTES)
            n = self._core.bm_eeprom(self._b, eeprom, _EEPROM_BYTES, 0)
            self._core.bm_free(self._b)
            self._b = self._core.bm_new()
            self._core.bm_eeprom(self._b, eeprom, n, 1)
        elif self.options.record:
            # The board was tuned before (#TUNE,OK at boot): the record holds its plant's model
            # (the dead band in thousandths of a count), what a perfect TUNE stores. record=none: an untuned board, which TUNE (or a plan's tune = "auto") tunes.
            p = self.options.plant
            dead = p.dead * 255.0
            gain = p.vmax * 1e6 / max(255.0 - dead, 1.0)
            self._core.bm_record(self._b, round(gain), round(dead * 1000), max(20, round(p.tau * 1000)))
        self._core.bm_begin(self._b, 0)
        self._collect()
        self._emit(f"#RESET,{cause}")
        self._emit("#LCD,OK")

    def _unplug_now(self, duration_s: float) -> None:
        self._unplug_at = None
        self._replug_at = self.clock.t_us + int(duration_s * 1e6)
        self.powered = False  # a USB-powered board: motor off, the rod coasts
        self._out.clear()
        self._urgent = False
        self.clock.cond.notify_all()

    def _step(self) -> None:
        core, b = self._core, self._b
        t0 = self.clock.t_us
        t1 = t0 + _STEP_US
        if self._unplug_at is not None and t0 >= self._unplug_at:
            self._unplug_now(self.options.replug_after_s)
        if self._replug_at is not None and t0 >= self._replug_at:
            self._replug_at = None  # plugged back; the board boots when the host opens the port
            self.port_open = False
        if self._stall_at is not None and t0 >= self._stall_at:
            self.plant.jammed = True
            self._stall_at = None
        duty = core.bm_duty(b) if self.powered else 0
        ccw = bool(core.bm_ccw(b))
        x0 = self.plant.x
        crossings = self.plant.step(duty, ccw, _STEP_US * 1e-6, self._rng)
        v = self.plant.v
        # Beam transitions in time order: slot crossings interrupt the beam for pulse_frac of a
        # slot period, a glitch for glitch_us (cutting short a real break it falls into).
        events = [(t0 + max(1, round(dt * 1e6)), 1) for dt in crossings]
        if self.options.glitches_hz and self._rng.random() < self.options.glitches_hz * _STEP_US * 1e-6:
            events.append((t0 + self._rng.randint(1, _STEP_US), 2))
        if self._fall_at is not None and self._fall_at <= t1:
            events.append((self._fall_at, 0))
        heapq.heapify(events)
        if self.powered:
            p = self.options.plant
            while events:
                t_edge, kind = heapq.heappop(events)
                if kind == 0:
                    if self._fall_at != t_edge:
                        continue  # superseded by a glitch that ended the break sooner
                    self._beam = False
                    self._fall_at = None
                    core.bm_release(b, self._b32(t_edge))
                    continue
                if kind == 1:
                    self.edges += 1
                    width = max(50, round(p.pulse_frac * self.plant.arc_m / max(abs(v), 1e-6) * 1e6))
                else:
                    self.glitches += 1
                    width = max(1, round(p.glitch_us))
                if not self._beam:
                    self._beam = True
                    # Every rising edge the board sees, glitches too: a shot timed from a glitch
                    # is measured from it, and lands off centre as it would on the rig.
                    self._edges.append((t_edge, x0 + v * (t_edge - t0) * 1e-6))
                    core.bm_edge(b, self._b32(t_edge))
                fall = t_edge + width
                if self._fall_at is None or fall < self._fall_at or kind == 1:
                    self._fall_at = fall
                    if fall <= t1:
                        heapq.heappush(events, (fall, 0))
            if core.bm_shutter_pending(b, ctypes.byref(self._u1), ctypes.byref(self._u2)):
                at = _unwrap(t0 - self._boot_us, self._u1.value) + self._boot_us
                if at <= t1:
                    # A timer compare fires on time; one scheduled in the past fires at once.
                    start = max(at, t0)
                    core.bm_shutter_fired(b, self._b32(start))
                    self._collect(shot_at=(start, x0 + v * (start - t0) * 1e-6, v))
            if self._button_release_at is not None and t1 >= self._button_release_at:
                core.bm_button(b, 0, self._b32(self._button_release_at))
                self._button_release_at = None
        else:
            self._beam, self._fall_at = False, None  # nobody is looking at the beam
        self.clock.t_us = t1
        if self.powered:
            core.bm_poll(b, self._b32(t1))
            self._collect()

    def _collect(self, shot_at=None) -> None:
        buf = self._linebuf
        while True:
            n = self._core.bm_take_line(self._b, buf, 256)
            if n < 0:
                return
            text = buf.raw[:n].decode("ascii", "replace")
            if shot_at is not None and text.startswith("EVT,") and ",SHOT," in text:
                self._record_shot(text, *shot_at)
            self._emit(text)

    def _emit(self, text: str) -> None:
        if not self.port_open or self._replug_at is not None:
            return  # nobody listening: a board writes into the void
        self._out += text.encode("ascii", "replace") + b"\r\n"
        self.lines_sent += 1
        # Every line holds the clock at speedup=max until the host has read it, telemetry too:
        # what a subscriber sees is then never behind the rig (a plot, a log, the last lines
        # before close()).
        self._urgent = True
        p = self.options.garbage
        if p and self._rng.random() < p:
            self._out += self._noise(text) + b"\r\n"

    def _noise(self, text: str) -> bytes:
        kind = self._rng.randrange(3)
        if kind == 0:  # bytes a bad cable or a reset produces
            return bytes(self._rng.choice((0x00, 0xFF, 0xFE, 0x1B, 0x80, 0x07)) for _ in range(6))
        if kind == 1 and text.startswith(("TEL,", "EVT,")) and ",BEAM," not in text:
            cut = text.rfind(",") + 1
            return text[: self._rng.randint(cut, len(text) - 1)].encode()  # last field cut short
        return b"X" * 300  # over-long

    def _record_shot(self, text: str, start_us: int, x_start: float, v: float) -> None:
        try:
            ev = parse_line(text)
        except ValueError:
            fields = text.split(",")  # a newer SHOT with extra fields: the first nine still hold
            ev = parse_line(",".join(fields[:9]))
        if not isinstance(ev, ShotEvent):
            return
        if ev.manual:
            before = [e for e in self._edges if e[0] <= start_us]
            edge = before[-1] if before else None
        else:
            edge_us = start_us - round(ev.actual_delay_ms * 1000)
            edge = next((e for e in reversed(self._edges) if abs(e[0] - edge_us) <= 1), None)
        if edge is None:
            arc_mm = float("nan")
            edge_t = None
        else:
            arc_mm = abs(x_start - edge[1]) * 1000.0 - self.options.camera_mm
            edge_t = edge[0] / 1e6
        self._truth[ev.seq] = ShotTruth(
            seq=ev.seq, t_s=start_us / 1e6, true_speed_mps=abs(v),
            direction="CCW" if v < 0 else "CW", marker_arc_mm=arc_mm, delay_ms=ev.delay_ms,
            manual=ev.manual, edge_t_s=edge_t, boot=self.boots,
        )

    def __del__(self):
        try:
            self._core.bm_free(self._b)
        except Exception:
            pass
