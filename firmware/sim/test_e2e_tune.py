"""TUNE on the real firmware in simavr: the identified model against the harness's plant, the
record in the modelled EEPROM across a reset (simavr keeps EEPROM contents through avr_reset), and
STOP during the test. Run alone: ``BM_REQUIRE_SIM=1 .venv/bin/python -m pytest firmware/sim/test_e2e_tune.py``."""

from __future__ import annotations

import pytest

import simrig
from simrig import HARNESS_TUNE, SimRig

pytestmark = pytest.mark.skipif(not simrig.require_built(), reason=simrig.available() or "")

# The harness's default plant (bmsim.c): vmax 5 m/s at full duty, dead band 3 % of full duty,
# tau 0.3 s (plus its 20 ms mean of the PWM duty).
TRUE_GAIN = 5000.0 / (255 * 0.97)  # mm/s per duty count
TRUE_DEADBAND = 0.03 * 255
TRUE_TAU_MS = 300.0


def _tune(r: SimRig, timeout_s: float = 35.0) -> tuple[str, float]:
    since = r.t_us
    assert r.request("TUNE") == "OK,TUNE"
    hit = r.wait_line(r"^EVT,\d+,(TUNED|TUNE_FAIL),", timeout_s * 1000, step_ms=250, since_us=since,
                      feed=True)
    return hit.text, (hit.t_us - since) / 1e6


def _step(r: SimRig, speed: float) -> tuple[float, float]:
    """SPEED judged on the plant's TRUE speed as the GoogleTest family table does
    (family_steps.h): (overshoot beyond the set speed in the step's direction, in % of it;
    |mean from 8 s to 16 s - set| in mm/s); fails on any fault."""
    since = r.t_us
    up = speed >= abs(r.state()["v"])
    assert r.request(f"SPEED,{speed:.3f}") == f"OK,SPEED,{speed:.3f}"
    beyond, tail = 0.0, []
    for i in range(16 * 50):
        if i % 25 == 0:
            r.send("PING")
        r.run(20)
        v = abs(r.state()["v"])
        beyond = max(beyond, v - speed if up else speed - v)
        if i >= 8 * 50:
            tail.append(v)
    assert not r.find_line(r"^EVT,\d+,FAULT,", since)
    return 100.0 * beyond / speed, abs(sum(tail) / len(tail) - speed) * 1000.0


def test_tune_identifies_the_plant_and_the_record_survives_a_reset():
    with SimRig() as r:
        r.boot()
        r.wait_line(r"^#TUNE,NONE$", 50, since_us=-1)
        line, seconds = _tune(r)
        f = line.split(",")
        assert f[2] == "TUNED", line
        gain, dead, tau = float(f[3]), float(f[4]), int(f[5])
        assert seconds <= 30.5
        # docs/firmware.md's tolerances for gain and dead band; tau is that of the plant plus the
        # harness's 20 ms mean of the duty (a lag the first-order model folds into tau).
        assert abs(gain / TRUE_GAIN - 1) <= 0.01, line
        assert abs(dead - TRUE_DEADBAND) <= 0.25, line
        assert abs(tau / TRUE_TAU_MS - 1) <= 0.1, line
        assert r.status()["duty"] == 0
        assert r.request("GET,motor_gain") == f"OK,GET,motor_gain,{f[3]}"
        # The test's deepest path (its event from the control step) left the stack room; the
        # PlatformIO build has 192 bytes less static RAM to spare than this one.
        free = r.stack_free()
        print(f"stack never touched after TUNE: {free} bytes")
        assert free >= 128 + 192
        mark = r.t_us
        lines = r.reset()
        assert lines[0].startswith("#BLURMETER,") and lines[1].startswith("#RESET,"), lines
        r.wait_line(r"^#TUNE,OK$", 50, since_us=mark)
        assert r.request("GET,motor_gain") == f"OK,GET,motor_gain,{f[3]}"
        assert r.request("GET,motor_deadband") == f"OK,GET,motor_deadband,{f[4]}"
        assert r.request("GET,motor_tau_ms") == f"OK,GET,motor_tau_ms,{f[5]}"
        # The reset did not start the motor.
        r.run(500)
        assert r.state()["duty"] == 0
        # Issue 14's figures with the model this TUNE learned, at the speed where a dead band
        # error shows most (stored as whole counts, 7.65 -> 8 overshot by 15.5 %).
        overshoot, error = _step(r, 0.05)
        print(f"after one TUNE, 0.05 m/s from rest: overshoot {overshoot:.1f} %, error {error:.2f} mm/s")
        assert overshoot <= 10.0 and error <= 2.0


# The slowest, strongest corner of the motor family (motor_family.h): gain 30 mm/s per count, a
# 40-count dead band, tau 2 s, as bmsim's vmax / dead / tau. Before TUNE measured in 1/16 mm/s,
# its tau came out 3.5 % short and 1 -> 0.1 m/s stayed 2.95 mm/s off; and a SPEED straight after
# TUNED (the rod still coasting at 0.8 m/s) braked it below the dead band: FAULT,STALL after 6.3 s.
def test_the_strong_sticky_slow_motor_straight_after_one_tune():
    gain, dead, tau = 30.0, 40.0, 2.0
    with SimRig(params={"vmax": gain * (255 - dead) / 1000, "dead": dead / 255, "tau": tau}) as r:
        r.boot()
        line, seconds = _tune(r)
        f = line.split(",")
        assert f[2] == "TUNED" and seconds <= 30.5, line
        assert abs(float(f[3]) / gain - 1) <= 0.01 and abs(float(f[4]) - dead) <= 0.25, line
        assert abs(int(f[5]) / (tau * 1000) - 1) <= 0.05, line
        coasting = r.state()["v"]
        assert coasting > 0.5
        overshoot, error = _step(r, 0.1)
        print(f"{line}: from {coasting:.3f} (coasting) to 0.1 m/s: overshoot {overshoot:.1f} %, "
              f"error {error:.2f} mm/s")
        assert overshoot <= 10.0 and error <= 2.0


def test_stop_during_tune_switches_the_motor_off_at_once():
    with SimRig() as r:
        r.boot()
        assert r.request("TUNE") == "OK,TUNE"
        r.hold(4000)
        assert r.state()["duty"] > 0.1  # 10 counts/s: ~40 of 255 after 4 s
        since = r.t_us
        assert r.request("STOP") == "OK,STOP"
        r.wait_line(r"^EVT,\d+,TUNE_FAIL,ABORTED$", 50, since_us=since)
        off = r.pin_edges("IN1", 0, since)
        assert off and off[0] - since < 5000, "the bridge is released within 5 ms"
        r.hold(1000)
        assert r.state()["duty"] == 0
        assert r.request("GET,motor_gain") == "OK,GET,motor_gain,30.000"
        r.reset()
        r.wait_line(r"^#TUNE,NONE$", 50, since_us=since)


def test_a_record_in_the_eeprom_is_loaded_at_boot_and_a_damaged_one_is_refused():
    # The e2e suite's tuned board (simrig.HARNESS_TUNE) as TUNE would have left it, then the same
    # bytes with one bit flipped: the checksum refuses it and the defaults stay.
    with SimRig(record=HARNESS_TUNE) as r:
        r.boot()
        r.wait_line(r"^#TUNE,OK$", 50, since_us=-1)
        assert r.request("GET,motor_gain") == "OK,GET,motor_gain,20.136"
        assert r.request("GET,motor_deadband") == "OK,GET,motor_deadband,7.682"
        assert r.request("GET,motor_tau_ms") == "OK,GET,motor_tau_ms,318"
    bad = bytearray(simrig.motor_record(*HARNESS_TUNE))
    bad[5] ^= 0x04
    r = SimRig()
    r._write(f"eeprom {bad.hex()}")  # before the first run: the board has not booted yet
    with r:
        r.boot()
        r.wait_line(r"^#TUNE,BAD$", 50, since_us=-1)
        assert r.request("GET,motor_gain") == "OK,GET,motor_gain,30.000"
        assert r.request("GET,motor_tau_ms") == "OK,GET,motor_tau_ms,0"


def test_a_version_1_record_from_the_older_firmware_still_loads():
    # Written before the fractional dead band (whole counts, 12 bytes): still the board's model.
    with SimRig(record=(20091, 8000, 320, 1)) as r:
        r.boot()
        r.wait_line(r"^#TUNE,OK$", 50, since_us=-1)
        assert r.request("GET,motor_gain") == "OK,GET,motor_gain,20.091"
        assert r.request("GET,motor_deadband") == "OK,GET,motor_deadband,8.000"
        assert r.request("GET,motor_tau_ms") == "OK,GET,motor_tau_ms,320"
