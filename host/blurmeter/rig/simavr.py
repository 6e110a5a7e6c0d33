"""``simavr://``: the real AVR build of the firmware in the simavr virtual rig, as a serial port.

Opening ``simavr://`` builds ``build/sim/bmsim`` and ``build/firmware/blurmeter.hex`` (of the
checkout, or for an installed wheel of its sources copied to ``~/.cache/blurmeter``) if they are
missing or stale (``make -s sim build/firmware/blurmeter.hex``), starts ``bmsim --pty --realtime``
(the same as ``make virtual-rig``) and opens the pseudo-terminal it reports; the AVR boots when the
port opens, like an Uno on its DTR line, so the driver reads the banner. Closing the port stops
the process. Query options are the harness's plant parameters (``docs/firmware.md``):
``simavr://?vmax=5&tau=0.3&jitter_us=20&glitch_hz=2&lcd=0&seed=1``; ``stall`` jams the rotor from
the start (bmsim's ``jam=1``); ``elf=PATH`` runs another firmware image.
"""

from __future__ import annotations

import os
import select
import shutil
import subprocess
import time
from pathlib import Path
from typing import NamedTuple
from urllib.parse import parse_qsl, urlsplit

import serial
from serial.serialutil import SerialException

__all__ = ["SimavrSerial", "SimavrError", "build_virtual_rig", "toolchain_missing"]



def _root() -> Path:
    """Where make runs: the checkout, or the wheel's sources copied to the user cache."""
    from ._sources import MissingFirmware, make_root

    try:
        return make_root()
    except MissingFirmware as exc:
        raise SimavrError(f"simavr:// builds the firmware and its harness, but {exc}") from None


class _Paths(NamedTuple):
    root: Path
    bmsim: Path
    elf: Path
    hex: Path


def _paths() -> _Paths:
    root = _root()
    fw = root / "build" / "firmware"
    return _Paths(root, root / "build" / "sim" / "bmsim", fw / "blurmeter.elf", fw / "blurmeter.hex")


def __getattr__(name: str) -> Path:
    # ROOT, BMSIM, ELF, HEX: resolved when asked (a wheel's cache copy is made on first use)
    if name in ("ROOT", "BMSIM", "ELF", "HEX"):
        return getattr(_paths(), name.lower())
    raise AttributeError(name)


_PARAMS = {"vmax", "tau", "dead", "load", "jitter_us", "glitch_hz", "glitch_us", "pulse_frac",
           "lcd", "jam", "seed"}
_APT = "gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev libelf-dev make gcc"
_START_TIMEOUT_S = 30.0


class SimavrError(SerialException):
    """simavr:// could not be built or started (the message says what to install or fix)."""


def toolchain_missing() -> str | None:
    """What is missing to build the virtual rig, or None."""
    for tool in ("make", "avr-gcc", "avr-g++", "gcc"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed"
    if not Path("/usr/include/simavr/sim_avr.h").exists():
        return "the simavr headers (libsimavr-dev) are not installed"
    if not Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino").is_dir():
        return "the Arduino AVR core (arduino-core-avr) is not installed"
    return None


def build_virtual_rig() -> None:
    """Build bmsim and the firmware if needed (make only rebuilds what is stale)."""
    p = _paths()
    missing = toolchain_missing()
    if missing is not None:
        if p.bmsim.exists() and p.elf.exists():
            return  # built earlier; without the toolchain it cannot be checked for staleness
        raise SimavrError(f"simavr:// needs the AVR toolchain and simavr to build the virtual rig, "
                          f"but {missing}. On Debian: sudo apt-get install {_APT}")
    done = subprocess.run(["make", "-s", "-C", str(p.root), "sim", str(p.hex.relative_to(p.root))],
                          capture_output=True, text=True, timeout=900)
    if done.returncode != 0:
        raise SimavrError("building the virtual rig (make sim build/firmware/blurmeter.hex) failed:\n"
                          + (done.stderr or done.stdout)[-3000:])


def _options(url: str) -> tuple[list[str], Path]:
    parts = urlsplit(url)
    if parts.netloc or parts.path not in ("", "/"):
        raise SimavrError(f"simavr:// takes only query options (simavr://?jitter_us=20), got {url!r}")
    args: list[str] = []
    elf = _paths().elf
    for key, value in parse_qsl(parts.query, keep_blank_values=True):
        k = key.lower()
        if k == "elf":
            elf = Path(value)
        elif k == "stall":
            if value not in ("", "0", "1"):
                raise SimavrError("simavr:// supports only 'stall' (jammed from the start); "
                                  "sim://?stall=S jams after S seconds")
            if value != "0":
                args += ["--set", "jam=1"]
        elif k in _PARAMS:
            try:
                float(value)
            except ValueError:
                raise SimavrError(f"simavr:// option {key}={value!r} is not a number") from None
            args += ["--set", f"{k}={value}"]
        else:
            raise SimavrError(f"unknown simavr:// option {key!r}; known: elf, stall, "
                              + ", ".join(sorted(_PARAMS)))
    return args, elf


class SimavrSerial(serial.Serial):
    """A pty serial port backed by a ``bmsim`` process it owns."""

    def __init__(self, *args, **kwargs):
        self._proc: subprocess.Popen | None = None
        self._url: str | None = None
        self.pty_path: str | None = None
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self._port and str(self._port).lower().startswith("simavr://"):
            self._url = str(self._port)
        if self._url is None:
            raise SerialException("simavr:// port without a URL")
        if self._proc is None or self._proc.poll() is not None:
            try:
                self._start()
            except BaseException:  # a signal while it starts: never leave bmsim behind
                self._stop()
                raise
        self._port = self.portstr = self.pty_path
        try:
            super().open()
        except BaseException:
            self._stop()
            raise

    def _start(self) -> None:
        extra, elf = _options(self._url)
        p = _paths()
        if elf == p.elf:
            build_virtual_rig()
        elif not elf.exists():
            raise SimavrError(f"simavr://: no firmware image {elf}")
        cmd = [str(p.bmsim), "--elf", str(elf), "--pty", "--realtime", *extra]
        try:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, start_new_session=True)
        except OSError as exc:
            raise SimavrError(f"cannot start {p.bmsim}: {exc}") from None
        self._proc = proc
        deadline = time.monotonic() + _START_TIMEOUT_S
        line = b""
        while time.monotonic() < deadline:
            ready, _, _ = select.select([proc.stdout], [], [], 0.2)
            if ready:
                chunk = os.read(proc.stdout.fileno(), 256)
                if not chunk:
                    break
                line += chunk
                # simavr prints its own chatter ("Loaded 25408 .text ...") before the PTY line.
                for text in line.split(b"\n")[:-1]:
                    if text.startswith(b"PTY "):
                        self.pty_path = text[4:].decode().strip()
                        return
            elif proc.poll() is not None:
                break
        err = b""
        if proc.poll() is not None:
            err = proc.stderr.read() or b""
        self._stop()
        raise SimavrError(f"bmsim did not report its pty within {_START_TIMEOUT_S:g} s"
                          + (f": {err.decode(errors='replace').strip()}" if err else ""))

    def _stop(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()

    def close(self) -> None:
        try:
            super().close()
        finally:
            self._stop()

    def __del__(self):
        try:
            self._stop()
        except Exception:
            pass
