"""End-to-end test of the PlatformIO configuration (``make firmware-pio``: the firmware built with
platformio.ini's build_flags; its LCD on the project's own I2C master, as in the Makefile build).

One long scenario rather than many short ones (each boot costs simulated time): with the LCD
present the board must run for more than 30 simulated seconds without a single reset, answer,
control the speed, take a beam-timed shot, and notice a panel that is unplugged and plugged in
again. Before the fix, the library's ~1.06 s init() inside the 500 ms hardware watchdog reset the
board every 0.5 s, and its adapter could never report ``#LCD,LOST``; later builds on Wire waited
out its timeouts with interrupts off.
"""

from __future__ import annotations

import pytest

import simrig
from simrig import ROOT, SimRig
from test_e2e import MIN_STACK_FREE, SHUTTER_BUDGET_US, config_define, settle, shot_edges

PIO_ELF = ROOT / "build" / "firmware-pio" / "blurmeter.elf"

pytestmark = pytest.mark.skipif(
    (simrig.available() is not None or not PIO_ELF.exists()) and not simrig.require_built(),
    reason="build/firmware-pio/blurmeter.elf or the harness missing (run 'make test-firmware')",
)


def test_platformio_build_with_the_lcd_runs_30_s_without_a_reset():
    with SimRig(elf=PIO_ELF) as r:
        lines = r.boot()
        assert lines[0].startswith("#BLURMETER,") and lines[1] == "#RESET,POWERON"
        assert "#LCD,OK" in lines
        r.hold(1000)
        assert r.lcd() == [f"blurmeter {config_define('BM_FW_VERSION')}".ljust(16),
                           "r 0.50m cam 1.0m", "tol 0.010 m/s   ",
                           "delay    0.000ms"]

        settle(r, "1.0")
        assert r.request("DELAY,2") == "OK,DELAY,2.000"
        armed = r.t_us
        assert r.request("ARM") == "OK,ARM,1"
        for _ in range(40):
            r.hold(250)
            if r.find_line(r"^EVT,\d+,SHOT,", armed):
                break
        r.hold(500)
        rise, fall, _ = shot_edges(r, armed)
        edge = max(b for b in r.beams(armed) if b <= rise - 1_000)
        assert abs(rise - (edge + 2_000)) <= SHUTTER_BUDGET_US, (rise, edge)
        assert r.lcd()[0] == "set 1.000m/s CW "  # past the start-up screen: running screen

        unplugged = r.t_us
        r.set(lcd=0)
        # A panel is found missing at its next transfer: with a steady screen that can take a
        # while, so PINGs meanwhile keep the host-silence watchdog (2 s) from stopping the motor.
        assert r.wait_line(r"^#LCD,LOST$", 3000, step_ms=50, since_us=unplugged, feed=True)
        r.hold(1000)
        replugged = r.t_us
        r.set(lcd=1)
        # Up to one 2 s probe period, PINGs meanwhile as above.
        back = r.wait_line(r"^#LCD,OK$", 3000, step_ms=50, since_us=replugged, feed=True)
        assert back.t_us - replugged <= 2_100_000  # probed every 2 s
        r.hold(2000)
        assert r.lcd()[0] == "set 1.000m/s CW ", "re-initialised and redrawn"

        while r.t_us < 31_000_000:
            r.hold(1000)
        assert r.request("PING") == "OK,PING"
        assert abs(r.state()["v"] - 1.0) < 0.05
        resets = [e for e in r.events if e.kind == "R"]
        banners = [e for e in r.lines() if e.text.startswith(("#BLURMETER", "#RESET"))]
        assert not resets and len(banners) == 2, (resets, [b.text for b in banners])
        assert r.stack_free() >= MIN_STACK_FREE
