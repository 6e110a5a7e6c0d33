"""End-to-end tests of the real-board faults of issue 14, item 6, on both builds in simavr:
the Makefile's and PlatformIO's configuration (both on the project's own polled I2C master; the
PlatformIO one used the Arduino core's Wire until its flash was needed).

* A stuck I2C bus (bmsim ``i2cstuck``: 1 = a START never completes, 2 = a STOP never completes)
  must cost the main loop so little that PING still answers within 20 ms, shots keep their
  timing and the hardware watchdog (500 ms) never fires; the panel is given up (``#LCD,LOST``)
  and found again once the bus is free.
* A bouncing button must never lose its last level: a bouncy tap is one short press, not a long
  one (which would stop the motor).
* Requests dropped by a full receive buffer are answered with ``ERR,13`` instead of vanishing.
"""

from __future__ import annotations

import pytest

import simrig
from simrig import ELF, SimRig
from test_e2e import ISR_COLLISION_US, SHUTTER_BUDGET_US, settle, shot_edges
from test_e2e_pio import PIO_ELF

pytestmark = pytest.mark.skipif(
    (simrig.available() is not None or not PIO_ELF.exists()) and not simrig.require_built(),
    reason="the harness or a firmware build is missing (run 'make test-firmware')",
)

BUILDS = pytest.mark.parametrize("elf", [ELF, PIO_ELF], ids=["make", "pio"])
PING_BUDGET_US = 20_000  # issue 14: PING answers within 20 ms whatever the bus does


def ping_latency_us(r: SimRig) -> float:
    """Sends a PING and steps the simulation in 0.25 ms slices until its reply; returns the time
    from the request's first byte to the reply line."""
    since = r.t_us
    r.send("PING")
    while r.t_us - since < 200_000:
        r.run(0.25)
        for e in r.lines(since):
            if e.text == "OK,PING":
                return e.t_us - since
    raise AssertionError("no reply to PING within 200 ms")


@BUILDS
@pytest.mark.parametrize("mode", [1, 2], ids=["start-held", "stop-held"])
def test_a_stuck_i2c_bus_never_holds_the_loop_up(elf, mode):
    with SimRig(elf=elf) as r:
        r.boot()
        settle(r, "0.8")  # the running screen redraws the speed: the LCD is busy
        stuck = r.t_us
        r.set(i2cstuck=mode)
        worst = 0.0
        while r.t_us - stuck < 2_500_000:  # across the give-up and one 2 s re-probe
            worst = max(worst, ping_latency_us(r))
            r.run(20)
        assert r.find_line(r"^#LCD,LOST$", stuck), "the wedged panel is given up"
        assert worst <= PING_BUDGET_US, worst
        # The bus is down, the shots are not: beam-timed shots land where they should. (An edge
        # that meets Timer0's or the UART's interrupt is read a few us late, a documented limit
        # of timing the edge in its interrupt; a Wire wait with interrupts off would be ~1 ms.)
        assert r.request("DELAY,3") == "OK,DELAY,3.000"
        assert r.request("SET,release_ms,0") == "OK,SET,release_ms,0"
        errors = []
        for _ in range(3):
            armed = r.t_us
            assert r.request("ARM") == "OK,ARM,1"
            r.wait_line(r"^EVT,\d+,SHOT,", 3000, step_ms=50, since_us=armed, feed=True)
            r.hold(300)
            rise, fall, _ = shot_edges(r, armed)
            edge = max(b for b in r.beams(armed) if b <= rise - 1_000)
            errors.append(abs(rise - (edge + 3_000)))
        assert sorted(errors)[1] <= SHUTTER_BUDGET_US, errors
        assert max(errors) <= ISR_COLLISION_US, errors
        freed = r.t_us
        r.set(i2cstuck=0)
        back = r.wait_line(r"^#LCD,OK$", 3000, step_ms=50, since_us=freed, feed=True)
        assert back.t_us - freed <= 2_100_000
        assert not [e for e in r.events if e.kind == "R"], "the hardware watchdog fired"
        assert abs(r.state()["v"] - 0.8) < 0.05


@BUILDS
def test_a_bouncy_tap_is_one_short_press_and_keeps_the_motor_running(elf):
    with SimRig(elf=elf) as r:
        r.boot()
        settle(r, "0.5")
        since = r.t_us
        # 41 contact changes 12 us apart on press and on release (a worn switch), far faster than
        # the loop drains the 8-entry queue while it talks to the LCD.
        r._write("bounce 12 41")
        r.hold(150)
        r._write("bounce 12 41")
        r.hold(2000)
        buttons = [e.text.split(",")[3] for e in r.lines(since) if ",BUTTON," in e.text]
        assert buttons == ["SHORT"], buttons
        st = r.status()
        assert st["target"] == 0.5, st
        assert r.state()["v"] > 0.4


@BUILDS
def test_requests_dropped_by_a_full_receive_buffer_are_answered_err_13(elf):
    with SimRig(elf=elf) as r:
        r.boot()
        r.run(20)
        since = r.t_us
        # 40 STATUS requests in one burst: the replies (~50 bytes each) fill the transmit buffer,
        # the loop waits on it, and the 64-byte receive buffer overflows.
        r.send_bytes(b"STATUS\n" * 40)
        r.run(1500)
        replies = r.replies(since)
        ok = [x for x in replies if x.startswith("OK,STATUS,")]
        lost = [x for x in replies if x == "ERR,13,input lost"]
        assert len(ok) + len(lost) == len(replies), replies
        assert len(ok) < 40, "the burst did overflow the buffer"
        assert lost, "a loss is never silent"
        assert r.request("PING") == "OK,PING"
