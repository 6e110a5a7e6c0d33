"""End-to-end tests of the real AVR build (build/firmware/blurmeter.elf) running in simavr.

Everything is judged from outside the chip, as a bench instrument would: the serial lines the
firmware sends, the pin edges it produces (timestamped to the CPU cycle by the harness) and the
state of the modelled motor, disk and LCD. Run by ``make test-firmware`` (simavr's exit code is
always 0, so these checks are the verdict).

All tests run the firmware with its default settings (defaults.h) against the default plant
(bmsim.c: 5 m/s at full duty, 0.3 s time constant, 3 % static-friction dead band). The ``rig``
fixture's board has been tuned (the TUNE record of that plant in its EEPROM, simrig.HARNESS_TUNE),
as issue 14 has a lab do once per motor; tests without a record say so.
"""

from __future__ import annotations

import random
import re
from pathlib import Path

import pytest

import simrig
from simrig import HARNESS_TUNE, ROOT, SimRig

from blurmeter.rig.vectors import load_vectors

pytestmark = pytest.mark.skipif(
    simrig.available() is not None and not simrig.require_built(),
    reason=str(simrig.available()),
)

VECTORS = ROOT / "tests" / "vectors" / "protocol.txt"
CONFIG_H = ROOT / "firmware" / "include" / "config.h"

SLOT_ARC_M = 2 * 3.141592653589793 * 0.5 / 20
TOLERANCE_MPS = 0.010  # the paper's stability band; the firmware default (defaults.h)
SHUTTER_BUDGET_US = 5.0  # the shutter edge must land within 5 us of edge + delay (issue 10)
# The SHOT event's actual delay (1 us steps) must be the pin's to this: it is the compare match's
# tick, less the beam edge's Timer1 count (0.5 us ticks).
REPORT_BUDGET_US = 1.5
# An edge that meets Timer0's (~5 us) and a UART interrupt is read, and shot, this much late at
# most: the documented limit of timing the edge in its interrupt rather than by input capture.
ISR_COLLISION_US = 12.0
# SRAM the stack must never have touched (the harness paints the RAM at boot): the deepest call
# chain seen, with whatever interrupts nested on it, leaves at least this much of the 2 KB.
MIN_STACK_FREE = 128


@pytest.fixture
def rig():
    r = SimRig(record=HARNESS_TUNE)
    r.boot()
    yield r
    r.close()


def config_define(name: str) -> str:
    m = re.search(rf"#define\s+{name}\s+(\S+)", CONFIG_H.read_text())
    assert m, name
    return m.group(1).strip('"')


def settle(r: SimRig, speed: str, timeout_s: float = 40.0) -> float:
    """Commands a speed and runs (feeding the watchdog) until the firmware reports STABLE,1."""
    since = r.t_us
    assert r.request(f"SPEED,{speed}") == f"OK,SPEED,{float(speed):.3f}"
    for _ in range(int(timeout_s)):
        r.hold(1000)
        hit = r.find_line(r"^EVT,\d+,STABLE,1$", since)
        if hit:
            return hit.t_us
    raise AssertionError(f"not stable at {speed} m/s within {timeout_s} s: {r.status()}")


# ---- boot ---------------------------------------------------------------------------------------
def test_banner_reset_cause_and_lcd_detected():
    with SimRig() as r:
        lines = r.boot()
        assert lines[0] == (
            f"#BLURMETER,{config_define('BM_FW_VERSION')},PROTO,{config_define('BM_PROTO_VERSION')}"
            f",SLOTS,{config_define('SLOTS_PER_REV')},RADIUS_MM,{config_define('MARKER_RADIUS_MM')}"
        )
        assert lines[1].startswith("#RESET,")
        assert lines[1].split(",")[1] in {"POWERON", "EXTERNAL", "BROWNOUT", "WATCHDOG", "UNKNOWN"}
        assert "#LCD,OK" in lines
        # The banner goes out within the first 20 ms: setup() never waits for the LCD.
        assert r.lines()[0].t_us < 20_000
        assert r.request("PING") == "OK,PING"


def test_missing_lcd_is_detected_and_firmware_runs_on():
    with SimRig(params={"lcd": 0}, record=HARNESS_TUNE) as r:
        lines = r.boot()
        assert "#LCD,ABSENT" in lines
        for _ in range(20):
            assert r.request("PING") == "OK,PING"
        r.run(2000)
        assert r.request("VER").startswith("OK,VER,")
        assert r.lcd() == [" " * 16] * 4
        # Not just the serial side: speed control and the tachometer work without the panel.
        assert r.request("SPEED,0.5") == "OK,SPEED,0.500"
        r.hold(4000)
        assert r.state()["v"] > 0.3
        assert r.status()["measured"] > 0.3


def test_reset_button_reboots_with_banner(rig):
    lines = rig.reset()
    assert lines[0].startswith("#BLURMETER,")
    assert rig.request("PING") == "OK,PING"


# ---- LCD ----------------------------------------------------------------------------------------
def test_startup_parameters_shown_for_10_s_while_protocol_is_live(rig):
    rig.run(1000)
    rows = rig.lcd()
    assert rows[0] == f"blurmeter {config_define('BM_FW_VERSION')}".ljust(16)
    assert rows[1] == "r 0.50m cam 1.0m"
    assert rows[2] == "tol 0.010 m/s   "
    assert rows[3] == "delay    0.000ms"
    # The serial protocol answers during the start-up display, which follows the settings.
    assert rig.request("DELAY,12.5") == "OK,DELAY,12.500"
    assert rig.request("SET,tol,0.02") == "OK,SET,tol,0.020"
    rig.run(1000)
    assert rig.lcd()[3] == "delay   12.500ms"
    assert rig.lcd()[2] == "tol 0.020 m/s   "  # the setting, not the compile-time default
    rig.run(7000)
    assert rig.lcd()[1] == "r 0.50m cam 1.0m"
    rig.run(1500)  # past 10 s: the running screen, rows at the 16x4 DDRAM offsets
    rows = rig.lcd()
    assert rows[0] == "set 0.000m/s CW "
    assert rows[1] == "got 0.000m/s -- "
    assert rows[2].startswith("pwm   0 shot")
    assert rows[3].startswith("IDLE")


def test_lcd_unplugged_while_running_is_dropped_and_firmware_runs_on(rig):
    rig.button(True)  # leave the (static) start-up screen for the changing running screen
    rig.run(100)
    rig.button(False)
    rig.request("SPEED,0.5")
    rig.hold(1500)
    since = rig.t_us
    rig.set(lcd=0)
    lost = rig.wait_line(r"^#LCD,LOST$", 3000, step_ms=50, feed=True)  # found at its next transfer
    assert lost.t_us > since
    rig.hold(1000)
    assert rig.request("PING") == "OK,PING"
    assert rig.status()["target"] == 0.5


def test_button_ends_startup_display_early(rig):
    rig.run(500)
    rig.button(True)
    rig.run(100)
    rig.button(False)
    rig.run(700)
    assert rig.lcd()[0].startswith("set ")
    assert rig.find_line(r"^EVT,\d+,BUTTON,SHORT$") is not None


# ---- speed control ------------------------------------------------------------------------------
def tach_readings(edges: list[float], replied: float) -> list[tuple[float, float]]:
    """(low, high) ranges the firmware's speed reading may be in, given the beam edges up to a
    STATUS request and the time of its reply (m/s; Tachometer::onEdge and ::poll).

    The mean over the last 20 slot intervals; while the next edge is overdue (later than the last
    interval) at most one slot per time since the last edge, a bound falling until the reply; and
    while the last edge's beam break is not yet confirmed (~6 ms), the window before it, bounded
    the same way by that interval if it was the longer one.
    """
    def mean(k: int) -> float:
        return 20 * SLOT_ARC_M / ((edges[k] - edges[k - 20]) * 1e-6)

    def slot(interval_us: float) -> float:
        return SLOT_ARC_M / (interval_us * 1e-6)

    out = [(mean(-1), mean(-1)), (mean(-2), mean(-2))]
    if replied - edges[-1] > edges[-1] - edges[-2]:
        out.append((min(mean(-1), slot(replied - edges[-1])), mean(-1)))
    if edges[-1] - edges[-2] > edges[-2] - edges[-3]:
        bound = min(mean(-2), slot(edges[-1] - edges[-2]))
        out.append((bound, bound))
    return out


@pytest.mark.parametrize(
    "speed, params",
    [("1.0", {}), ("0.5", {}), ("1.0", {"jitter_us": 30, "glitch_hz": 0.3, "seed": 7})],
    ids=["1.0", "0.5", "1.0-jitter-glitches"],
)
def test_speed_converges_and_reported_speed_matches_the_plant(speed, params):
    with SimRig(params=params) as r:
        r.boot()
        settle(r, speed)
        target = float(speed)
        for _ in range(5):
            r.hold(400)
            asked = r.t_us
            status, true = r.status(), r.state()
            assert status["stable"], status
            assert abs(true["v"] - target) <= TOLERANCE_MPS, true
            assert abs(status["measured"] - target) <= TOLERANCE_MPS, status
            # The firmware's figure is the plant's real speed, not just close to the target.
            assert abs(status["measured"] - true["v"]) <= TOLERANCE_MPS, (status, true)
            assert status["dir"] == "CW" and true["dir"] == 1
            # More precisely, it is the plant's mean speed over the last revolution (tach_n = 20
            # slots): 20 slot arcs over the time between the beam edges the plant generated.
            # An edge may arrive while STATUS is handled, so either window is right.
            beams = r.beams()
            replied = r.find_line(r"^OK,STATUS,", asked).t_us
            ranges = [rng for cut in (asked, asked + 3_000)
                      for rng in tach_readings([b for b in beams if b <= cut], replied)]
            window_start = [b for b in beams if b <= asked][-21]
            glitched = [g for g in r.glitches(window_start) if g <= asked + 3_000]
            if not glitched:  # an accepted glitch pulse is (correctly) part of the firmware's mean
                assert any(lo - 0.002 <= status["measured"] <= hi + 0.002 for lo, hi in ranges), (
                    status, ranges)
        if params.get("glitch_hz"):
            assert r.state()["glitches"] > 0


def test_spin_up_and_reversal_stay_within_10_percent_of_the_target(rig):
    # Issue 10: from rest to 0.2 m/s the rod overshot to 0.59 m/s (no slot for ~1 s while the
    # integrator wound up), and a reversal at 1.0 m/s drove it to 2-3 m/s (the edges of the rod
    # speeding up after the stop were thrown away as glitches). The plant's true speed is the
    # judge; bench/step_response.py prints every step of the issue.
    def peak(seconds: float, sign: float) -> float:
        top = 0.0
        for i in range(int(seconds * 50)):
            if i % 25 == 0:
                rig.send("PING")
            rig.run(20)
            top = max(top, sign * rig.state()["v"])
        return top

    assert rig.request("SPEED,0.2") == "OK,SPEED,0.200"
    assert peak(6.0, 1.0) <= 0.2 * 1.10
    assert rig.request("SPEED,1.0") == "OK,SPEED,1.000"
    rig.hold(10_000)
    since = rig.t_us
    assert rig.request("DIR,CCW") == "OK,DIR,CCW"
    assert peak(14.0, -1.0) <= 1.0 * 1.10
    assert rig.find_line(r"^EVT,\d+,STABLE,1$", since), "stable again in the new direction"
    assert not rig.find_line(r"^EVT,\d+,FAULT,", since)


def test_step_up_from_slow_settles_no_later_than_before_issue_10(rig):
    # Issue 10: the fix for the spin-up overshoot (gains scaled down below 1.5 m/s) made
    # 0.2 -> 0.5 m/s settle in 14.5 s against 13.2 s on the firmware before it: the PI loop pushed
    # on the lag of the ramp and of the 0.8 s-old slot reading, overshot and then corrected slowly.
    # Measured against a lagged reference it overshoots ~4 % and is stable at ~12.8 s
    # (simulated time; the harness is deterministic without jitter and glitches).
    def watch(seconds: float, since: float) -> tuple[float, float | None]:
        top, stable_at = 0.0, None
        for i in range(int(seconds * 50)):
            if i % 25 == 0:
                rig.send("PING")
            rig.run(20)
            top = max(top, rig.state()["v"])
            hit = stable_at is None and rig.find_line(r"^EVT,\d+,STABLE,1$", since)
            if hit:
                stable_at = (hit.t_us - since) / 1e6
        return top, stable_at

    assert rig.request("SPEED,0.2") == "OK,SPEED,0.200"
    assert watch(25.0, rig.t_us)[1] is not None
    since = rig.t_us
    assert rig.request("SPEED,0.5") == "OK,SPEED,0.500"
    top, stable_s = watch(16.0, since)
    assert top <= 0.5 * 1.10
    assert stable_s is not None and stable_s <= 13.2, stable_s
    assert not rig.find_line(r"^EVT,\d+,FAULT,", since)


# The motor family of issue 14 (docs/firmware.md, "Motor family"; motor_family.h): gain in mm/s per
# duty count, dead band in counts, time constant in s, as bmsim's vmax / dead / tau.
FAMILY = {
    "strong-free-fast": (30.0, 0.0, 0.3),
    "weak-sticky-slow": (7.5, 40.0, 2.0),
    "middle": (15.0, 20.0, 1.0),
}


@pytest.mark.parametrize("motor, speed", [("strong-free-fast", 0.05), ("weak-sticky-slow", 1.0),
                                          ("middle", 0.2)])
def test_family_motor_without_a_record_is_safe(motor, speed):
    # Issue 14: with no motor model the firmware must still be safe on every motor of the family:
    # overshoot of the TRUE speed <= 25 %, no false fault, turning. Protocol 2's fixed PI loop
    # overshot 0.05 m/s by up to 500 % on the strong motors and faulted STALL while every
    # 40-count motor spun up.
    gain, dead, tau = FAMILY[motor]
    with SimRig(params={"vmax": gain * (255 - dead) / 1000, "dead": dead / 255, "tau": tau}) as r:
        r.boot()
        since = r.t_us
        assert r.request(f"SPEED,{speed:.3f}") == f"OK,SPEED,{speed:.3f}"
        peak = 0.0
        for i in range(20 * 50):
            if i % 25 == 0:
                r.send("PING")
            r.run(20)
            peak = max(peak, r.state()["v"])
        assert speed * 0.5 < peak <= speed * 1.25, peak
        assert not r.find_line(r"^EVT,\d+,FAULT,", since)


def test_direction_ccw_drives_the_second_bridge_input(rig):
    assert rig.request("DIR,CCW") == "OK,DIR,CCW"
    assert rig.request("SPEED,0.3") == "OK,SPEED,0.300"
    rig.hold(2000)
    assert rig.state()["v"] < -0.1
    assert rig.pin_edges("IN2", 1) and not rig.pin_edges("IN1", 1)
    assert rig.status()["dir"] == "CCW"


# ---- trigger ------------------------------------------------------------------------------------
def shot_edges(r: SimRig, since: float) -> tuple[float, float, float]:
    """(shutter rise, shutter fall, focus rise) of the first shot after ``since``."""
    rise = r.pin_edges("SHUTTER", 1, since)[0]
    fall = [t for t in r.pin_edges("SHUTTER", 0, since) if t > rise][0]
    focus = [t for t in r.pin_edges("FOCUS", 1, since) if t < rise][-1]
    return rise, fall, focus


@pytest.mark.parametrize("delay_ms", [123.457])
def test_shot_fires_when_stable_delay_from_the_beam_edge(delay_ms):
    with SimRig(params={"i2clog": 1}) as r:
        r.boot()
        assert r.request(f"DELAY,{delay_ms}") == f"OK,DELAY,{delay_ms:.3f}"
        armed_at = r.t_us
        # Armed before the speed is stable: the shot must wait for the stability gate.
        assert r.request("SPEED,1.0") == "OK,SPEED,1.000"
        assert r.request("ARM") == "OK,ARM,1"
        for _ in range(40):
            r.hold(1000)
            if r.find_line(r"^EVT,\d+,SHOT,", armed_at):
                break
        shot = r.find_line(r"^EVT,\d+,SHOT,", armed_at)
        assert shot, r.status()
        r.hold(600)  # pulse and focus release are over

        stable = r.find_line(r"^EVT,\d+,STABLE,1$", armed_at)
        wait_edge = r.find_line(r"^EVT,\d+,TRIG,WAIT_EDGE$", armed_at)
        rise, fall, focus = shot_edges(r, armed_at)
        assert len(r.pin_edges("SHUTTER", 1, armed_at)) == 1  # exactly one shot per ARM
        assert stable.t_us < rise
        assert focus < rise - 500_000 + 1_000  # focus lead (focus_ms default 500)
        assert r.pin_edges("FOCUS", 0, rise)[0] > fall  # focus held through the pulse

        # The shot is timed from a beam-break edge the harness generated, to within 0.1 ms, and
        # that edge is one of the first two after the rig began waiting for an edge (the rig
        # enters WAIT_EDGE while processing an edge, a few ms before its EVT line is out).
        edge = min(r.beams(armed_at), key=lambda b: abs(rise - (b + delay_ms * 1000.0)))
        assert abs(rise - (edge + delay_ms * 1000.0)) <= SHUTTER_BUDGET_US, (rise, edge)
        assert edge in r.beams(wait_edge.t_us - 5_000)[:2]
        assert abs((fall - rise) - 100_000) <= SHUTTER_BUDGET_US  # pulse_ms default 100

        f = shot.text.split(",")
        assert f[2] == "SHOT" and f[3] == "1" and f[8] == "AUTO" and len(f) == 10
        # The actual delay the firmware reports is the pin's.
        assert abs(float(f[7]) * 1000.0 - (rise - edge)) <= REPORT_BUDGET_US, (f, rise - edge)
        # Protocol 2: the speed over the slot interval that ended at the shot's edge.
        prev = max(b for b in r.beams() if b < edge)
        assert abs(float(f[9]) - SLOT_ARC_M / ((edge - prev) * 1e-6)) <= 0.002, (f, edge - prev)
        assert abs(float(f[4]) - 1.0) <= TOLERANCE_MPS

        # No LCD traffic between the beam edge and the end of the pulse.
        i2c = [e.t_us for e in r.events if e.kind == "I"]
        assert i2c, "the LCD was never updated"
        assert not [t for t in i2c if edge <= t <= fall]
        assert r.stack_free() >= MIN_STACK_FREE


def assert_driven_by_the_compare_unit(r: SimRig, since: float, rise: float, fall: float) -> None:
    """Both shutter edges after ``since`` were Timer1's compare unit acting on a compare match.

    The harness tells what moved D9 (bmsim.c, "D9 = OC1A"): a pin set from software (PORTB1, as
    the firmware did before) shows as "port" at whatever TCNT1 the code got there; an edge the
    compare unit made shows as "match" with TCNT1 just stepped from OCR1A to OCR1A + 1.
    """
    drives = r.shutter_drives(since)
    assert [(d.t_us, d.level) for d in drives] == [(rise, 1), (fall, 0)], drives
    assert all(d.on_the_match_tick for d in drives), drives


@pytest.mark.parametrize("params", [{}, {"jitter_us": 30, "seed": 7}], ids=["clean", "jitter"])
def test_every_delay_lands_within_5_us_of_the_beam_edge(params):
    # Issue 10: the shutter rose 12-30 us after edge + delay and the SHOT event under-reported that
    # by 9-13 us. The shot is timed on Timer1 from the count the beam-break interrupt read a dozen
    # cycles after the edge, and the compare unit raises D9 on the target tick (delays up to 50 us
    # set up by the interrupt's entry stub, longer ones laps ahead by the compare interrupt of the
    # lap before); the SHOT event reports that tick. 100 ms and 250 ms span 3 and 7 Timer1 laps
    # (32.768 ms), as does every 100 ms pulse. Delay 0 rises on the earliest match the stub can
    # set up, ~3 us after the edge. (Glitch pulses while armed: below and test_rig.cpp.)
    with SimRig(params=params) as r:
        r.boot()
        assert r.request("SET,shots,1") == "OK,SET,shots,1"
        settle(r, "1.0")
        collided: list[float] = []
        for delay_ms in (0.0, 0.003, 0.01, 0.05, 0.3, 2.0, 10.0, 40.0, 100.0, 250.0):
            assert r.request(f"DELAY,{delay_ms}") == f"OK,DELAY,{delay_ms:.3f}"
            armed_at = r.t_us
            assert r.request("ARM") == "OK,ARM,1"
            shot = None
            for _ in range(40):
                r.hold(100)
                shot = r.find_line(r"^EVT,\d+,SHOT,", armed_at)
                if shot:
                    break
            assert shot, (delay_ms, r.status())
            r.hold(400)  # pulse and focus release are over
            assert r.status()["trigger"] == "IDLE"

            rises = r.pin_edges("SHUTTER", 1, armed_at)
            assert len(rises) == 1, (delay_ms, rises)  # one shot per ARM, never a second one
            rise, fall, focus = shot_edges(r, armed_at)
            assert_driven_by_the_compare_unit(r, armed_at, rise, fall)
            wait_edge = r.find_line(r"^EVT,\d+,TRIG,WAIT_EDGE$", armed_at)
            # Timed from the first beam break after the rig armed for one: the WAIT_EDGE line
            # goes out just after arming, so that edge is at most the first one after the line.
            edge = min(r.beams(armed_at), key=lambda b: abs(rise - (b + delay_ms * 1000.0)))
            late = rise - (edge + delay_ms * 1000.0)
            if abs(late) > SHUTTER_BUDGET_US:
                # The edge met Timer0's or a UART interrupt and was read that much later, the
                # documented limit of timing it in its interrupt (docs/firmware.md, known limits):
                # a few us, at most one edge of the sweep (Timer0's ISR is ~5 us in 1024 us).
                collided.append(late)
                assert 0 < late <= ISR_COLLISION_US and len(collided) <= 1, (delay_ms, rise, edge, collided)
            assert wait_edge.t_us - 5_000 < edge <= r.beams(wait_edge.t_us)[0], (wait_edge, edge)
            assert rise >= edge  # never before the edge, also with delay 0
            assert focus <= rise - 500_000 + 1_000  # focus first, its lead (focus_ms 500) elapsed
            assert r.pin_edges("FOCUS", 0, rise)[0] > fall  # focus held through the pulse
            assert abs((fall - rise) - 100_000) <= 1.0  # match to match: to the 0.5 us tick

            f = shot.text.split(",")
            assert len(f) == 10 and f[8] == "AUTO" and float(f[6]) == delay_ms
            # The reported actual delay is what the pins show.
            # (A collided edge's report cannot see the lateness: it is timed from the late read.)
            report_late = late if abs(late) > SHUTTER_BUDGET_US else 0.0
            assert abs(float(f[7]) * 1000.0 - (rise - edge - report_late)) <= REPORT_BUDGET_US, (
                f, rise - edge, report_late)
        assert r.stack_free() >= MIN_STACK_FREE


def arm_just_after_an_edge(r: SimRig) -> float:
    """Waits for a beam edge, ARMs and waits for WAIT_EDGE; returns the time of the ARM (us)."""
    n = len(r.beams())
    while len(r.beams()) == n:
        r.run(0.5)
    since = r.t_us
    assert r.request("ARM") == "OK,ARM,1"
    r.wait_line(r"^EVT,\d+,TRIG,WAIT_EDGE$", 2000, step_ms=1, since_us=since)
    return since


def hold_until_the_shot(r: SimRig, since: float) -> None:
    """Runs (feeding the watchdog) until a SHOT event after ``since``, then 400 ms more."""
    for _ in range(60):
        r.hold(100)
        if r.find_line(r"^EVT,\d+,SHOT,", since):
            break
    r.hold(400)


def test_an_edge_shot_whose_isr_straddles_a_timer1_overflow_fires_on_time():
    # A beam break that starts a few us before Timer1 wraps: the wrap falls while the beam ISR
    # sets up the compare. The ISR used to drop a stale OCF1A by writing TIFR1, which in simavr
    # also cleared the pending TOV1; the overflow count then lagged a lap and the shutter fired
    # one lap (32.768 ms) late. The break is a pulse as wide as a real one (10 ms), half a slot
    # away from the rod's edges, placed from the harness's view of Timer1.
    lap_us = 65536 * 0.5
    with SimRig(params={"glitch_us": 10000}) as r:
        r.boot()
        assert r.request("DELAY,2") == "OK,DELAY,2.000"
        assert r.request("FOCUS,0") == "OK,FOCUS,0"
        settle(r, "1.0")
        for lead_us in (1.0, 6.0, 12.0):
            for _ in range(40):  # the previous break was an extra slot: the gate may have broken
                if r.status()["stable"]:
                    break
                r.hold(500)
            since = arm_just_after_an_edge(r)
            beams = r.beams()
            mid = beams[-1] + 0.5 * (beams[-1] - beams[-2]) - r.t_us  # from now
            wrap = r.timer1_wrap_in_us()
            at = wrap + round((mid - wrap) / lap_us) * lap_us - lead_us
            assert at > 500
            r.glitch(at)
            hold_until_the_shot(r, since)
            starts = r.glitches(since)
            assert len(starts) == 1, (lead_us, starts)
            rises = r.pin_edges("SHUTTER", 1, since)
            assert len(rises) == 1, (lead_us, rises)
            assert abs(rises[0] - (starts[0] + 2000)) <= SHUTTER_BUDGET_US, (lead_us, rises, starts)


def test_glitches_at_any_phase_neither_time_the_shot_nor_touch_the_speed():
    # A 200 us spurious pulse on D3 at 10, 40, 60, 80 and 95 % of a slot period while the rig
    # waits for the edge (delay 2 ms): the width of the beam break tells it from a real one, so
    # the shot is timed from the next real edge, the stability gate never breaks and the
    # tachometer never counts it. Before, a glitch at 80 % timed the shot and one at 40-75 %
    # broke the gate. (At 10 % it falls inside a real beam break and only shortens it.)
    with SimRig(params={"glitch_us": 200}) as r:
        r.boot()
        assert r.request("DELAY,2") == "OK,DELAY,2.000"
        assert r.request("FOCUS,0") == "OK,FOCUS,0"  # armed at once: the ARM sets the phase
        settle(r, "1.0")
        stable_since = r.t_us
        for frac in (0.10, 0.40, 0.60, 0.80, 0.95):
            since = arm_just_after_an_edge(r)
            beams = r.beams()
            period = beams[-1] - beams[-2]
            glitch_at = beams[-1] + frac * period
            assert glitch_at > r.t_us + 500, (frac, "armed too late in the slot for this test")
            r.glitch(glitch_at - r.t_us)
            hold_until_the_shot(r, since)
            glitches = r.glitches(since)
            rises = r.pin_edges("SHUTTER", 1, since)
            assert len(rises) == 1, (frac, rises)
            edge = max(b for b in r.beams(since) if b <= rises[0])
            assert abs(rises[0] - (edge + 2000)) <= SHUTTER_BUDGET_US, (frac, rises[0], edge)
            assert edge > glitch_at, (frac, "timed from the first real edge after the glitch")
            if frac > 0.3:  # otherwise the glitch falls inside a beam break: no G event
                assert glitches and abs(glitches[0] - glitch_at) < 5, (frac, glitches)
            assert r.status()["trigger"] == "IDLE"
        assert not r.find_line(r"^EVT,\d+,STABLE,0$", stable_since), "the gate never broke"
        assert not r.find_line(r"^EVT,\d+,FAULT,", stable_since)

        # Speed at the shot (protocol 2) just after a load step (a wide tolerance keeps the gate
        # open): the SHOT's last field is the speed over the slot interval that ended at the
        # shot's edge, which is what the image was taken at.
        assert r.request("SET,tol,0.5") == "OK,SET,tol,0.500"
        r.hold(4000)  # a new tolerance restarts the gate's count (hold_n 20 slots)
        r.set(load=0.3)
        r.hold(600)
        since = r.t_us
        assert r.request("ARM") == "OK,ARM,1"
        shot = None
        for _ in range(20):
            r.hold(100)
            shot = r.find_line(r"^EVT,\d+,SHOT,", since)
            if shot:
                break
        assert shot
        f = shot.text.split(",")
        rise = r.pin_edges("SHUTTER", 1, since)[0]
        edge = max(b for b in r.beams(since) if b <= rise)
        prev = max(b for b in r.beams() if b < edge)
        true_slot = SLOT_ARC_M / ((edge - prev) * 1e-6)
        assert abs(float(f[9]) - true_slot) <= 0.002, (f, true_slot)


def test_abort_cancels_a_scheduled_shutter(rig):
    assert rig.request("DELAY,3000") == "OK,DELAY,3000.000"
    since = rig.t_us
    rig.request("SPEED,1.0")
    rig.request("ARM")
    for _ in range(30):
        rig.hold(500)
        if rig.find_line(r"^EVT,\d+,TRIG,DELAY$", since):
            break
    assert rig.find_line(r"^EVT,\d+,TRIG,DELAY$", since)
    assert rig.pin_edges("LED", 1, since)  # the glue has a shot scheduled
    assert rig.request("ABORT") == "OK,ABORT"
    aborted = rig.t_us
    rig.hold(4000)  # well past edge + 3 s
    assert not rig.pin_edges("SHUTTER", 1, since)
    assert rig.pin_edges("FOCUS", 0, aborted - 5_000)  # focus released by the abort
    assert rig.pin_edges("LED", 0, aborted - 5_000)  # and nothing left scheduled
    assert rig.status()["trigger"] == "IDLE"


def test_abort_and_the_watchdog_drop_a_pulse_the_compare_unit_drives(rig):
    # While OC1A drives D9 no PORTB write reaches the pin, and OC1A's own register would put a
    # high level back on it as soon as the next shot connects OC1A again. ABORT switches the unit
    # to "clear", forces a match and only then gives the pin back to PORTB1 (0): the line drops
    # while the command is handled, and the next shot rises on its own match, not earlier.
    assert rig.request("PULSE,1000") == "OK,PULSE,1000.000"
    since = rig.t_us
    assert rig.request("FIRE") == "OK,FIRE"
    rig.run(600)
    (rise,) = rig.shutter_drives(since)
    assert rise.level == 1 and rise.on_the_match_tick, rise
    sent = rig.t_us
    assert rig.request("ABORT") == "OK,ABORT"
    reply = rig.find_line(r"^OK,ABORT$", sent)
    rig.run(10)
    (fall,) = rig.shutter_drives(sent)
    assert fall.level == 0 and fall.on_the_match_tick, fall
    assert 0 < reply.t_us - fall.t_us < 1_000  # the 10-byte reply takes ~0.93 ms on the wire

    since = rig.t_us
    assert rig.request("FIRE") == "OK,FIRE"
    rig.run(1700)
    drives = rig.shutter_drives(since)
    assert [d.level for d in drives] == [1, 0] and all(d.on_the_match_tick for d in drives), drives
    focus = rig.pin_edges("FOCUS", 1, since)[0]
    assert 499_000 <= drives[0].t_us - focus <= 520_000
    assert abs((drives[1].t_us - drives[0].t_us) - 1_000_000) <= 1.0  # 1 s: 30 Timer1 laps

    # A firmware hang while the shutter is open: the watchdog's reset disconnects OC1A and makes
    # D9 an input again, which leaves the optocoupler off.
    since = rig.t_us
    assert rig.request("FIRE") == "OK,FIRE"
    rig.run(600)
    assert [d.level for d in rig.shutter_drives(since)] == [1]
    hung_at = rig.t_us
    rig.hang()
    rig.run(700)
    (dropped,) = rig.shutter_drives(hung_at)
    resets = [e.t_us for e in rig.events if e.kind == "R" and e.t_us > hung_at]
    assert dropped.level == 0 and dropped.cause == "reset", dropped
    assert len(resets) == 1 and 0 <= resets[0] - dropped.t_us <= 1_000  # R: noticed <= 0.4 ms on
    assert 400_000 <= dropped.t_us - hung_at <= 600_000  # WDTO_500MS


def test_fire_is_manual_and_immediate_after_focus(rig):
    since = rig.t_us
    assert rig.request("FIRE") == "OK,FIRE"
    rig.run(900)
    rise, fall, focus = shot_edges(rig, since)
    assert 499_000 <= rise - focus <= 520_000
    assert rig.find_line(r"^EVT,\d+,SHOT,1,.*,MANUAL,[0-9.]+$", since)


# ---- safety -------------------------------------------------------------------------------------
def test_host_silence_stops_the_motor_with_a_fault_event(rig):
    rig.request("SPEED,1.0")
    rig.hold(3000)
    assert rig.state()["duty"] > 0.1
    last_line = rig.t_us
    rig.send("PING")
    fault = rig.wait_line(r"^EVT,\d+,FAULT,WATCHDOG$", 3000, step_ms=10)
    assert 2_000_000 <= fault.t_us - last_line <= 2_100_000
    duty_at_fault = rig.state()["duty"]
    rig.run(300)
    assert rig.state()["duty"] < duty_at_fault  # ramping down straight away
    rig.run(3000)  # ramp 0.5 m/s per s from < 1 m/s
    state = rig.state()
    assert state["duty"] < 0.005 and abs(state["v"]) < 0.2
    assert rig.pin_edges("IN1", 0, fault.t_us)  # bridge released
    assert len([e for e in rig.lines(last_line) if "FAULT,WATCHDOG" in e.text]) == 1


def test_stalled_rotor_switches_the_motor_off_and_latches(rig):
    rig.set(jam=1)
    commanded = rig.t_us
    rig.request("SPEED,1.0")
    fault = None
    for _ in range(12):
        rig.hold(500)
        fault = rig.find_line(r"^EVT,\d+,FAULT,STALL$")
        if fault:
            break
    assert fault
    # stall_ms (2000) of drive at or above stall_duty without a beam break, not sooner.
    assert 2_000_000 <= fault.t_us - commanded <= 5_000_000
    rig.run(100)
    assert rig.state()["duty"] < 0.005  # off at once, not ramped
    assert rig.pin_edges("IN1", 0, fault.t_us - 5_000)  # bridge released
    assert not rig.pin_edges("IN1", 1, fault.t_us)
    assert rig.status()["fault"] == "STALL"
    rig.hold(max(0.0, 10_600 - rig.t_us / 1000))  # past the 10 s start-up screen
    assert rig.lcd()[3] == "! STALL         "  # "! " + name: every fault name fits 16 columns
    assert rig.request("SPEED,0.5") == "ERR,10,fault latched"
    assert rig.request("CLEAR") == "OK,CLEAR"


def test_watchdog_resets_a_hung_firmware_and_reports_it(rig):
    rig.request("SPEED,0.5")
    rig.hold(1500)
    assert rig.state()["duty"] > 0.05
    hung_at = rig.t_us
    rig.hang()
    rig.run(700)
    resets = [e.t_us for e in rig.events if e.kind == "R"]
    assert len(resets) == 1 and 400_000 <= resets[0] - hung_at <= 600_000  # WDTO_500MS
    lines = [e.text for e in rig.lines(hung_at)]
    assert lines[0].startswith("#BLURMETER,")
    assert lines[1] == "#RESET,WATCHDOG"
    rig.run(100)
    assert rig.state()["duty"] < 0.005  # the reboot left the motor off
    assert rig.request("PING") == "OK,PING"


# ---- serial robustness --------------------------------------------------------------------------
def test_garbage_never_stops_it_answering(rig):
    rng = random.Random(20260813)
    since = rig.t_us
    sent_lines = 0
    for _ in range(8):
        chunk = bytes(rng.randrange(256) for _ in range(rng.randrange(20, 200)))
        # CR, LF and CR LF each end one line (docs/protocol.md section 1).
        sent_lines += chunk.replace(b"\r\n", b"\n").count(b"\n") + chunk.count(b"\r") \
            - chunk.count(b"\r\n")
        rig.send_bytes(chunk)
        rig.run(30)
    rig.send_bytes(b"A" * 300 + b"\n")
    rig.run(40)
    rig.send_bytes(b"\n")
    assert rig.request("PING") == "OK,PING"
    replies = rig.replies(since)
    assert replies[-1] == "OK,PING"
    assert "ERR,5,line too long" in replies
    assert all(re.fullmatch(r"(OK|ERR),[ -~]*", x) for x in replies), replies
    assert len(replies) <= sent_lines + 3  # at most one reply per line
    # No reboot happened, and the stack stayed clear of the static data.
    assert not [e for e in rig.lines(since) if e.text.startswith("#BLURMETER")]
    assert rig.stack_free() >= MIN_STACK_FREE


def test_legacy_csv_line_then_button_starts_the_shot_sequence(rig):
    # The paper's workflow: parameters over the CSV line, then the push button.
    assert rig.request("12.5,3.3,0,1.2") == "OK,CSV,12.500,3.300,0.000,1.200"
    status = rig.status()
    assert status["target"] == 1.2
    rig.hold(2500)
    assert rig.state()["v"] > 0.5  # the line drives the motor, not just the settings
    assert rig.request("GET,delay_ms") == "OK,GET,delay_ms,12.500"
    assert rig.request("1,2,3") == "ERR,2,bad argument count"
    since = rig.t_us
    rig.button(True)
    rig.run(150)
    rig.button(False)
    rig.hold(300)
    assert rig.find_line(r"^EVT,\d+,BUTTON,SHORT$", since)
    assert rig.status()["trigger"] != "IDLE"


def test_button_fires_while_armed_and_a_long_press_stops_the_motor(rig):
    # Stability is kept out of reach (10 minutes of hold time), so only the button can fire.
    assert rig.request("SET,hold_ms,600000") == "OK,SET,hold_ms,600000"
    assert rig.request("SPEED,1.0") == "OK,SPEED,1.000"
    assert rig.request("ARM") == "OK,ARM,1"
    rig.hold(3000)  # ramped up and focused, waiting for a stability that does not come
    status = rig.status()
    assert status["trigger"] == "WAIT_STABLE" and not status["stable"], status
    pressed = rig.t_us
    rig.button(True)
    rig.run(100)
    rig.button(False)
    rig.hold(400)
    assert rig.find_line(r"^EVT,\d+,BUTTON,SHORT$", pressed)
    shot = rig.find_line(r"^EVT,\d+,SHOT,1,.*,MANUAL,[0-9.]+$", pressed)
    assert shot  # short press while armed = FIRE, without waiting for stability
    rises = rig.pin_edges("SHUTTER", 1, pressed)
    assert len(rises) == 1 and rig.pin_edges("FOCUS", 1)[-1] < rises[0]
    rig.hold(500)
    assert rig.status()["trigger"] == "IDLE"

    assert rig.state()["v"] > 0.5
    held = rig.t_us
    rig.button(True)
    rig.hold(1400)
    assert not rig.find_line(r"^EVT,\d+,BUTTON,LONG$", held)
    rig.hold(200)
    long_press = rig.find_line(r"^EVT,\d+,BUTTON,LONG$", held)
    assert long_press and 1_500_000 <= long_press.t_us - held <= 1_600_000  # before the release
    assert rig.status()["target"] == 0.0
    rig.button(False)
    rig.hold(3000)  # ramps down (0.5 m/s per s)
    state = rig.state()
    assert state["duty"] < 0.005 and abs(state["v"]) < 0.2
    assert not rig.find_line(r"^EVT,\d+,BUTTON,SHORT$", held)  # that release was no short press


def test_long_serial_session_does_not_stall(rig):
    # A host that waits for each reply, as blurmeter.rig does: hundreds of exchanges in a row
    # (a simulated link was reported upstream to stall after a few hundred lines).
    for i in range(300):
        if i % 3 == 2:
            assert rig.request("VER").startswith("OK,VER,")
        else:
            assert rig.request(f"DELAY,{i}") == f"OK,DELAY,{i}.000"
    assert rig.request("GET,delay_ms") == "OK,GET,delay_ms,298.000"


# ---- shared protocol vectors --------------------------------------------------------------------
def test_protocol_vectors_replayed_against_the_firmware():
    blocks = [[(step.request, step.expects) for step in block] for block in load_vectors(VECTORS)]
    assert blocks
    failures = []
    with SimRig() as r:
        r.boot()
        for n, block in enumerate(blocks):
            if n:
                r.reset()
            for data, expected in block:
                since = r.t_us
                r.send_bytes(data)
                # Enough time for the bytes and any reply; then a quiet spell proves no extra reply.
                r.run(2 + len(data) * 0.1)
                for _ in range(20):
                    if len(r.replies(since)) >= len(expected):
                        break
                    r.run(2)
                r.run(5)
                got = r.replies(since)
                ok = len(got) == len(expected) and all(
                    (g == e) if kind == "exact" else re.fullmatch(e, g) is not None
                    for g, (kind, e) in zip(got, expected)
                )
                if not ok:
                    failures.append((n, data, expected, got))
            # Each block reboots (which repaints the RAM): check the stack before the next one.
            assert r.stack_free() >= MIN_STACK_FREE, f"block {n}"
    assert not failures, "\n".join(
        f"block {n}: sent {d!r} expected {e} got {g}" for n, d, e, g in failures[:20]
    )
