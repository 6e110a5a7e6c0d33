"""Python side of the simavr harness (``build/sim/bmsim``, lockstep mode).

The harness runs the real AVR build of the firmware against a model of the rig and only advances
simulated time when told to (``run``), so a test is deterministic and as fast as the host CPU.
Every event carries the simulated time in microseconds; see the comment at the top of bmsim.c for
the command and event formats.
"""

from __future__ import annotations

import os
import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BMSIM = ROOT / "build" / "sim" / "bmsim"
ELF = ROOT / "build" / "firmware" / "blurmeter.elf"

# Lines the firmware sends on its own; everything else is a reply to a request.
UNSOLICITED = ("TEL,", "EVT,", "#")
EVENT_KINDS = {"U", "P", "C", "B", "G", "I", "R", "X"}


@dataclass
class Event:
    """One harness event: ``kind`` is U (serial line), P (pin), C (what moved the shutter pin),
    B (beam edge), G (glitch), I (I2C start to the LCD), R (the AVR reset itself) or X (core
    stopped); ``t_us`` is simulated time in microseconds."""

    kind: str
    t_us: float
    text: str = ""

    @property
    def pin(self) -> tuple[str, int]:
        name, level = self.text.split()
        return name, int(level)


@dataclass(frozen=True)
class ShutterDrive:
    """One change of D9 and what made it: ``cause`` is "match" (Timer1's compare unit, on a
    compare match), "port" (PORTB1/DDRB1 while OC1A is disconnected), "com" (a TCCR1A write) or
    "reset"; ``tcnt`` and ``ocr`` are TCNT1 and OCR1A at that moment."""

    t_us: float
    level: int
    cause: str
    tcnt: int
    ocr: int

    @property
    def on_the_match_tick(self) -> bool:
        """The pin moved as TCNT1 stepped from OCR1A to OCR1A + 1, where the compare unit acts."""
        return self.cause == "match" and self.tcnt == (self.ocr + 1) & 0xFFFF


def _crc8(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ (0x31 if crc & 0x80 else 0)) & 0xFF
    return crc


def motor_record(gain_umps: int, deadband_mcounts: int, tau_ms: int, version: int = 2) -> bytes:
    """The EEPROM bytes TUNE leaves behind (firmware/lib/bm_core/motor_record.h): version 2 (the
    dead band in thousandths of a count), or the version 1 an older firmware wrote (whole counts)."""
    if version == 1:
        body = (b"BMT\x01" + gain_umps.to_bytes(4, "little") + bytes([deadband_mcounts // 1000])
                + tau_ms.to_bytes(2, "little"))
    else:
        body = (b"BMT\x02" + gain_umps.to_bytes(4, "little") + deadband_mcounts.to_bytes(4, "little")
                + tau_ms.to_bytes(2, "little"))
    return body + bytes([_crc8(body)])


#: What the firmware's TUNE identified on the harness's default plant (EVT TUNED,20.136,7.682,318
#: after 10.3 s; the plant: 20.21 mm/s per count, dead band 7.65 counts, tau 0.3 s behind the
#: harness's 20 ms mean of the PWM duty); test_e2e_tune.py checks a TUNE on that plant against the
#: truth. A board given this record boots as one tuned before (#TUNE,OK).
HARNESS_TUNE = (20136, 7682, 318)


@dataclass
class SimRig:
    """A running harness process with the firmware booted in it. ``record``: (gain um/s per
    count, dead band thousandths of a count, tau ms[, record version]) in the EEPROM before boot,
    as a board tuned before."""

    params: dict = field(default_factory=dict)
    elf: Path = ELF
    bmsim: Path = BMSIM
    record: tuple | None = None

    def __post_init__(self) -> None:
        args = [str(self.bmsim), "--elf", str(self.elf)]
        for key, value in self.params.items():
            args += ["--set", f"{key}={value}"]
        if self.record is not None:
            args += ["--eeprom", motor_record(*self.record).hex()]
        self.proc = subprocess.Popen(
            args,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            bufsize=1,
            errors="replace",
        )
        self.events: list[Event] = []
        self.t_us = 0.0
        self._replies_seen = 0

    # ---- low level ------------------------------------------------------------------------------
    def _write(self, line: str) -> None:
        assert "\n" not in line
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def _read_until(self, prefix: str) -> str:
        """Reads events until a line starting with ``prefix``; returns that line."""
        while True:
            raw = self.proc.stdout.readline()
            if not raw:
                raise RuntimeError(f"bmsim exited (waiting for {prefix!r})")
            raw = raw.rstrip("\n")
            if raw.startswith(prefix):
                return raw
            if raw.startswith("E "):
                raise RuntimeError(f"bmsim: {raw[2:]}")
            kind, _, rest = raw.partition(" ")
            if kind not in EVENT_KINDS:
                continue  # simavr's own chatter ("Loaded 27992 .text ...")
            t, _, text = rest.partition(" ")
            self.events.append(Event(kind, float(t), text))

    # ---- commands -------------------------------------------------------------------------------
    def run(self, ms: float) -> list[Event]:
        """Simulates ``ms`` milliseconds; returns the events that happened meanwhile."""
        start = len(self.events)
        self._write(f"run {ms:.3f}")
        done = self._read_until(". ")
        self.t_us = float(done.split()[1])
        new = self.events[start:]
        if any(e.kind == "X" for e in new):
            raise RuntimeError("the AVR core stopped")
        return new

    def send(self, text: str) -> None:
        """Queues ``text`` and a newline for the firmware's serial input."""
        self._write("send " + text)

    def send_bytes(self, data: bytes) -> None:
        if data:
            self._write("sendraw " + data.hex())

    def set(self, **params) -> None:
        self._write("set " + " ".join(f"{k}={v}" for k, v in params.items()))

    def button(self, pressed: bool) -> None:
        self._write(f"button {1 if pressed else 0}")

    def glitch(self, in_us: float) -> None:
        """One spurious pulse on D3 ``in_us`` microseconds from now (``G`` event if it rises)."""
        self._write(f"glitch {in_us:.3f}")

    def hang(self) -> None:
        """Sends the CPU into an endless loop, as a firmware bug would."""
        self._write("hang")

    def stack_free(self) -> int:
        """Bytes between the end of the static data and the deepest the stack has been."""
        self._write(f"stackfree {static_end(self.elf):#x}")
        return int(self._read_until("K ").split("free=")[1])

    def timer1_wrap_in_us(self) -> float:
        """Microseconds until Timer1 next overflows (its 16-bit count wraps), from simavr's state."""
        self._write("timer1")
        cycles = int(self._read_until("T1 ").split("wrap_in=")[1])
        assert cycles >= 0, "Timer1 is not running"
        return cycles / 16.0

    def state(self) -> dict:
        """The plant's true state: v (m/s, signed), x (m), duty (0..1), dir, edges, glitches."""
        self._write("state")
        line = self._read_until("S ")
        out = {}
        for item in line.split()[2:]:
            key, _, value = item.partition("=")
            out[key] = float(value)
        return out

    def lcd(self) -> list[str]:
        """The four rows the modelled 16x4 panel shows."""
        self._write("lcd")
        line = self._read_until("LCD ")
        return line.split("|")[1:5]

    def reset(self) -> list[str]:
        """Resets the AVR (like the reset button) and boots it again."""
        self._write("reset")
        mark = self.t_us = float(self._read_until(". ").split()[1])
        self.wait_line(r"^#LCD,", 500, since_us=mark)
        return [e.text for e in self.lines(mark)]

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self._write("quit")
                self.proc.wait(timeout=5)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()

    # ---- queries --------------------------------------------------------------------------------
    def lines(self, since_us: float = -1.0) -> list[Event]:
        return [e for e in self.events if e.kind == "U" and e.t_us > since_us]

    def replies(self, since_us: float = -1.0) -> list[str]:
        return [e.text for e in self.lines(since_us) if not e.text.startswith(UNSOLICITED)]

    def pin_edges(self, name: str, level: int, since_us: float = -1.0) -> list[float]:
        return [
            e.t_us
            for e in self.events
            if e.kind == "P" and e.t_us > since_us and e.pin == (name, level)
        ]

    def shutter_drives(self, since_us: float = -1.0) -> list["ShutterDrive"]:
        """What moved D9 at each SHUTTER change after ``since_us`` (the harness's C events)."""
        out = []
        for e in self.events:
            if e.kind == "C" and e.t_us > since_us:
                level, cause, tcnt, ocr = e.text.split()
                out.append(ShutterDrive(e.t_us, int(level), cause, int(tcnt.split("=")[1]),
                                        int(ocr.split("=")[1])))
        return out

    def beams(self, since_us: float = -1.0) -> list[float]:
        return [e.t_us for e in self.events if e.kind == "B" and e.t_us > since_us]

    def glitches(self, since_us: float = -1.0) -> list[float]:
        return [e.t_us for e in self.events if e.kind == "G" and e.t_us > since_us]

    def find_line(self, pattern: str, since_us: float = -1.0) -> Event | None:
        rx = re.compile(pattern)
        for e in self.lines(since_us):
            if rx.search(e.text):
                return e
        return None

    # ---- conveniences ---------------------------------------------------------------------------
    def boot(self, timeout_ms: float = 500) -> list[str]:
        """Runs until setup() has finished (the #LCD line); returns the lines sent so far."""
        self.wait_line(r"^#LCD,", timeout_ms)
        return [e.text for e in self.lines()]

    def wait_line(self, pattern: str, timeout_ms: float, step_ms: float = 5.0,
                  since_us: float | None = None, feed: bool = False) -> Event:
        """Runs until a serial line matching ``pattern`` (after ``since_us``) appears.

        ``feed`` sends a PING every step (``step_ms`` > 20), for waits longer than the firmware's
        host-silence watchdog (2 s), which would otherwise stop the motor meanwhile.
        """
        since = self.t_us if since_us is None else since_us
        end = self.t_us + timeout_ms * 1000.0
        while True:
            hit = self.find_line(pattern, since)
            if hit:
                return hit
            if self.t_us >= end:
                raise AssertionError(f"no line matching {pattern!r} within {timeout_ms} ms")
            if feed:
                self.hold(step_ms)
            else:
                self.run(step_ms)

    def request(self, text: str, timeout_ms: float = 100.0) -> str:
        """Sends one request and returns its reply (unsolicited lines skipped)."""
        since = self.t_us
        self.send(text)
        end = since + timeout_ms * 1000.0
        while self.t_us < end:
            self.run(2.0)
            got = self.replies(since)
            if got:
                return got[0]
        raise AssertionError(f"no reply to {text!r} within {timeout_ms} ms")

    def hold(self, ms: float, ping_every_ms: float = 500.0) -> None:
        """Lets ``ms`` pass while feeding the host-silence watchdog with PINGs."""
        end = self.t_us + ms * 1000.0
        while self.t_us < end:
            left_ms = (end - self.t_us) / 1000.0
            # No PING in the last 20 ms, so no reply is still in flight when this returns.
            if left_ms > 20.0:
                self.send("PING")
            self.run(max(0.001, min(ping_every_ms, left_ms)))

    def status(self) -> dict:
        """Parsed STATUS reply (docs/protocol.md section 5)."""
        reply = self.request("STATUS")
        f = reply.split(",")
        assert f[:2] == ["OK", "STATUS"], reply
        return {
            "target": float(f[2]), "measured": float(f[3]), "duty": int(f[4]), "dir": f[5],
            "stable": f[6] == "1", "trigger": f[7], "shots": int(f[8]),
            "remaining": int(f[9]), "fault": f[10],
        }

    def __enter__(self) -> "SimRig":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def static_end(elf: Path) -> int:
    """SRAM address just past .data/.bss/.noinit (the linker's ``_end``)."""
    out = subprocess.run(["avr-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    for line in out.splitlines():
        fields = line.split()
        if len(fields) == 3 and fields[2] == "_end":
            return int(fields[0], 16) & 0xFFFF
    raise RuntimeError(f"no _end symbol in {elf}")


def available() -> str | None:
    """None if the harness and the firmware are built, else the reason they are not."""
    for path in (BMSIM, ELF):
        if not path.exists():
            return f"{path.relative_to(ROOT)} missing (run 'make test-firmware')"
    return None


def require_built() -> bool:
    """True when the tests must not skip (make test-firmware sets BM_REQUIRE_SIM=1)."""
    return os.environ.get("BM_REQUIRE_SIM") == "1"
