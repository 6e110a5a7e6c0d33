"""Source-level checks of promises the end-to-end tests cannot see directly (run with them by
``make test-e2e``; no simulator needed).

* The main loop never blocks in ``delay()``/``delayMicroseconds()``: a blocked loop would still
  answer eventually, so the e2e tests could miss it, but it would stall beam-edge processing, the
  control loop and the watchdog reset.
* Every LCD operation is one bus transaction (a stuck bus then costs a loop pass one timeout), on
  the project's own bounded I2C master in every build.
* bm_core is hardware-free: no Arduino header, so it builds and is tested on the host as is.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "firmware" / "src"
CORE = ROOT / "firmware" / "lib" / "bm_core"


def without_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r"//[^\n]*", " ", text)


def code_only(text: str) -> str:
    """The text without comments and string literals."""
    return re.sub(r'"(?:\\.|[^"\\\n])*"', '""', without_comments(text))


def sources(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix in (".cpp", ".h", ".c"))


def test_no_blocking_delay_in_the_firmware():
    calls = re.compile(r"\b(delay|delayMicroseconds|_delay_ms|_delay_us)\s*\(")
    found = [
        f"{p.relative_to(ROOT)}: {m.group(0)}"
        for p in sources(SRC) + sources(CORE)
        for m in calls.finditer(code_only(p.read_text()))
    ]
    assert not found, found


def test_bm_core_includes_no_arduino_header():
    includes = re.compile(r'#\s*include\s*[<"]([^>"]+)[>"]')
    bad = [
        f"{p.relative_to(ROOT)}: {inc}"
        for p in sources(CORE)
        for inc in includes.findall(without_comments(p.read_text()))
        if inc in ("Arduino.h", "Wire.h") or (inc.startswith("avr/") and inc != "avr/pgmspace.h")
    ]
    assert sources(CORE), "bm_core not found"
    assert not bad, bad


def test_every_lcd_operation_is_one_bus_transaction():
    # Display::service() runs one operation per loop pass; each must be a single transfer, so a
    # stuck bus costs a pass one bounded timeout (issue 14: LiquidCrystal_I2C's six transactions
    # per character cost 6-7 x 25 ms). The e2e test of a stuck bus shows the effect on the board.
    code = code_only((SRC / "lcd_pcf8574.cpp").read_text())
    starts = [(m.start(), m.group(1)) for m in re.finditer(r"\bLcdPcf8574::(\w+)\s*\(", code)]
    ops = {name: code[at:(starts[i + 1][0] if i + 1 < len(starts) else len(code))]
           for i, (at, name) in enumerate(starts)}
    assert {"probe", "sendNibble", "sendByte"} <= set(ops), sorted(ops)
    for name in ("probe", "sendNibble", "sendByte"):
        assert len(re.findall(r"\btransfer\s*\(", ops[name])) == 1, name
    for name in ("initStep", "setAddress", "writeChar"):
        calls = re.findall(r"\b(transfer|probe|sendNibble|sendByte)\s*\(", ops[name])
        assert calls and all(c in ("probe", "sendNibble", "sendByte") for c in calls), (name, calls)
        # initStep picks one of its three by kind (each its own return): one per call.
        assert len(re.findall(r"\breturn\b", ops[name])) == len(calls), (name, calls)
    assert "i2c::write(" in ops["transfer"]


def test_every_build_drives_the_lcd_through_the_bounded_i2c_master():
    # Wire's twi_stop() waits out its timeout with interrupts off (issue 14); the PlatformIO
    # builds share the Makefile's i2c_master.cpp, so neither a source nor platformio.ini may
    # bring Wire (or an LCD library on top of it) back.
    includes = re.compile(r'#\s*include\s*[<"]([^>"]+)[>"]')
    wire = [f"{p.relative_to(ROOT)}" for p in sources(SRC) + sources(CORE)
            if "Wire.h" in includes.findall(without_comments(p.read_text()))]
    assert not wire, wire
    ini = [line for line in (ROOT / "platformio.ini").read_text().splitlines()
           if not line.lstrip().startswith(";")]
    assert not [line for line in ini if line.startswith("lib_deps")], "no library dependencies"
    assert not [line for line in ini if "BM_USE_WIRE" in line]
