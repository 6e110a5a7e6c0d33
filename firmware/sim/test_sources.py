"""Source-level checks of promises the end-to-end tests cannot see directly (run with them by
``make test-e2e``; no simulator needed).

* The main loop never blocks in ``delay()``/``delayMicroseconds()``: a blocked loop would still
  answer eventually, so the e2e tests could miss it, but it would stall beam-edge processing, the
  control loop and the watchdog reset.
* The PlatformIO build's LCD adapter never calls LiquidCrystal_I2C's blocking methods.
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


def test_liquidcrystal_i2c_blocking_calls_are_never_made():
    # The library's init()/begin() block ~1.06 s (twice the hardware watchdog), clear()/home()
    # 2 ms each and setCursor() uses 20x4 offsets; the PlatformIO build's adapter goes through
    # command()/write() only (the e2e test of build/firmware-pio shows the effect on the board).
    calls = re.compile(r"\blcd_\s*\.\s*(init|begin|clear|home|setCursor)\s*\(")
    found = [
        f"{p.relative_to(ROOT)}: {m.group(0)}"
        for p in sources(SRC)
        for m in calls.finditer(code_only(p.read_text()))
    ]
    assert not found, found
