"""``sim://`` as a pyserial port: URL handler, options, lock-step clock, faults, shot truth."""

from __future__ import annotations

import time

import pytest
import serial

import blurmeter.rig  # noqa: F401  (registers the URL handlers)
from blurmeter.rig import open_rig, parse_line
from blurmeter.rig.sim import SimSerial, parse_sim_url

from .conftest import firmware_protocol


def _lines(port, n):
    return [port.readline().decode().rstrip("\r\n") for _ in range(n)]


def test_serial_for_url_gives_a_booted_board():
    port = serial.serial_for_url("sim://?speedup=max", timeout=1)
    try:
        assert isinstance(port, SimSerial)
        banner, reset, lcd = _lines(port, 3)
        b = parse_line(banner)
        assert (b.protocol_version, b.slots_per_rev, b.radius_mm) == (firmware_protocol(), 20, 500)
        assert (reset, lcd) == ("#RESET,POWERON", "#LCD,OK")
        port.write(b"SPEED,1.2345\r\n")
        assert _lines(port, 1) == ["OK,SPEED,1.235"]
    finally:
        port.close()


def test_reopening_reboots_the_board_like_dtr():
    port = serial.serial_for_url("sim://?speedup=max", timeout=1)
    port.write(b"SET,tol,0.05\n")
    port.close()
    port.open()
    lines = _lines(port, 3)
    assert lines[1] == "#RESET,EXTERNAL"
    port.write(b"GET,tol\n")
    assert _lines(port, 1) == ["OK,GET,tol,0.010"]  # settings live in RAM: back to defaults
    port.close()


@pytest.mark.parametrize("url, message", [
    ("sim://?speedup=fast", "speedup"),
    ("sim://?garbage=2", "garbage"),
    ("sim://?colour=red", "unknown sim:// option 'colour'"),
    ("sim://somehost", "only query options"),
])
def test_bad_options_are_named(url, message):
    with pytest.raises(serial.SerialException, match=message):
        serial.serial_for_url(url)


def test_options_parse():
    o = parse_sim_url("sim://?speedup=max&seed=7&stall=2.5&glitches=3&unplug_after=9&garbage=0.1&tau=0.5")
    assert o.speedup is None and o.seed == 7 and o.stall_after_s == 2.5 and o.glitches_hz == 3
    assert o.unplug_after_s == 9 and o.garbage == 0.1 and o.plant.tau == 0.5
    assert parse_sim_url("sim://?stall").stall_after_s == 0.0
    assert parse_sim_url("sim://?speedup=50").speedup == 50.0


def test_read_timeouts_are_rig_time_and_time_stands_still_otherwise():
    port = serial.serial_for_url("sim://?speedup=max", timeout=2.0)
    try:
        assert _lines(port, 4)[3] == "#TUNE,OK"  # the boot lines, the last with the first poll (tuned)
        clock = port.rig_clock
        t0 = clock.now()
        assert port.read(10) == b""        # nothing to read: 2 s of rig time pass
        assert clock.now() - t0 == pytest.approx(2.0, abs=0.006)
        t1 = clock.now()
        time.sleep(0.2)                    # nobody waits for the rig: no simulated time passes
        assert clock.now() == t1
    finally:
        port.close()


def test_the_rod_turns_and_beam_breaks_match_its_speed():
    with open_rig("sim://?speedup=max&seed=2", settings={"hold_n": 5}) as drv:
        drv.set_speed(1.0)
        drv.wait_stable(30)
        s0 = drv.simulator.state()
        drv.sleep(2.0)
        s1 = drv.simulator.state()
        assert s1["v_mps"] == pytest.approx(1.0, abs=0.01)
        # 20 slots on a 0.5 m radius: one edge per 157.08 mm of marker travel.
        travelled_mm = (s1["x_m"] - s0["x_m"]) * 1000
        assert s1["edges"] - s0["edges"] == pytest.approx(travelled_mm / 157.0796, abs=1)


def test_ccw_moves_the_marker_backwards():
    with open_rig("sim://?speedup=max", settings={"hold_n": 5}) as drv:
        drv.set_speed(0.5, "CCW")
        st = drv.wait_stable(30)
        assert st.direction == "CCW" and drv.simulator.state()["v_mps"] < -0.49


@pytest.mark.parametrize("speed, delay_ms", [(0.5, 10.0), (1.0, 15.0), (0.25, 60.0)])
def test_shot_truth_places_the_marker(speed, delay_ms):
    with open_rig("sim://?speedup=max&camera_mm=15", settings={"hold_n": 5}) as drv:
        shots = []
        drv.subscribe(lambda m: shots.append(m) if getattr(m, "name", "") == "SHOT" else None)
        drv.set_speed(speed)
        drv.wait_stable(60)
        drv.set_delay(delay_ms)
        drv.arm(1)
        assert drv.wait_until(lambda: bool(shots), 30)
        truth = drv.simulator.shot_truth(shots[0].seq)
        assert truth.seq == 1 and truth.delay_ms == delay_ms and not truth.manual
        assert truth.true_speed_mps == pytest.approx(speed, abs=0.01)
        assert truth.direction == "CW"
        # The marker travels (true speed) x delay after the beam; the camera axis is 15 mm
        # downstream. The true speed, not the set one: it wanders within the tolerance.
        assert truth.marker_arc_mm == pytest.approx(truth.true_speed_mps * delay_ms - 15.0, abs=0.3)
        assert truth.t_s - truth.edge_t_s == pytest.approx(delay_ms / 1000, abs=1e-6)
        assert drv.simulator.shot_truth(2) is None


def test_glitches_are_injected_and_the_rig_still_settles():
    with open_rig("sim://?speedup=max&glitches=0.3&seed=4", settings={"hold_n": 5}) as drv:
        drv.set_speed(0.5)
        drv.wait_stable(60)
        # Hold the speed until glitches have been injected (how soon depends on the seed and on
        # how fast the controller settles), then the rig must still be stable at the target.
        assert drv.wait_until(lambda: drv.simulator.state()["glitches"] >= 3, 60)
        st = drv.wait_stable(30)
        assert abs(st.measured_mps - 0.5) <= 0.01


def test_stall_after_jams_the_rod_later():
    with open_rig("sim://?speedup=max&stall=15", settings={"hold_n": 5}) as drv:
        faults = []
        drv.subscribe(lambda m: faults.append(m) if getattr(m, "name", "") == "FAULT" else None)
        drv.set_speed(0.5)
        drv.wait_stable(30)
        assert not faults
        assert drv.wait_until(lambda: bool(faults), 15)
        assert faults[0].fault == "STALL"
        assert drv.simulator.state()["v_mps"] == 0.0


def test_the_button_arms_and_a_long_press_stops():
    with open_rig("sim://?speedup=max", settings={"hold_n": 5, "focus_ms": 0}) as drv:
        seen = []
        drv.subscribe(seen.append)
        drv.set_speed(0.5)
        drv.wait_stable(30)
        drv.simulator.press_button(0.1)  # short: ARM with the shots setting
        assert drv.wait_until(lambda: any(getattr(m, "name", "") == "SHOT" for m in seen), 10)
        presses = [m.press for m in seen if getattr(m, "name", "") == "BUTTON"]
        assert presses == ["SHORT"]
        drv.simulator.press_button(2.0)  # long: STOP after 1.5 s held
        assert drv.wait_until(lambda: sum(getattr(m, "name", "") == "BUTTON" for m in seen) == 2, 5)
        assert [m.press for m in seen if getattr(m, "name", "") == "BUTTON"] == ["SHORT", "LONG"]
        assert drv.status().target_mps == 0.0
