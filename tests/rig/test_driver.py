"""The rig driver under faults: line noise, ERR replies, board resets, a vanishing port, versions.

Most tests run against ``sim://?speedup=max`` (the firmware's own logic) and inject faults with
the simulator's API; the version and framing tests use a scripted fake port. Times are judged on
the rig clock only.
"""

from __future__ import annotations

import threading

import pytest
import serial

import blurmeter.rig.driver as driver_mod
from blurmeter.rig import (FaultEvent, LinkEvent, RigDisconnected, RigErrorReply,
                           RigProtocolError, RigTimeout, ShotEvent, Telemetry,
                           open_rig)

SIM = "sim://?speedup=max&seed=3"


def _links(seen, kind=None):
    return [m for m in seen if isinstance(m, LinkEvent) and (kind is None or m.kind == kind)]


# ---- line noise ------------------------------------------------------------------------------


def test_garbage_truncated_and_overlong_lines_are_reported_and_skipped():
    with open_rig(SIM, settings={"tel_ms": 100}) as drv:
        seen = []
        drv.subscribe(seen.append)
        sim = drv.simulator
        sim.inject(b"\x00\xff\xfe garbage\r\n")             # bytes outside ASCII
        sim.inject(b"TEL,1000,0.000,0.000\r\n")              # a telemetry line cut short
        sim.inject(b"Z" * 5000 + b"\r\n")                    # far longer than any real line
        sim.inject(b"OK,NOTACOMMAND\r\n")                    # a reply kind that does not exist
        drv.sleep(0.5)
        garbage = _links(seen, "garbage")
        assert len(garbage) == 4
        assert "longer than" in " ".join(g.detail for g in garbage)
        assert drv.garbage_lines == 4
        # The link still works and real telemetry kept coming through between the noise.
        assert drv.get("tel_ms") == "100"
        assert sum(isinstance(m, Telemetry) for m in seen) >= 4


def test_garbage_option_never_costs_a_reply():
    with open_rig("sim://?speedup=max&seed=5&garbage=0.5", settings={"tel_ms": 50}) as drv:
        seen = []
        drv.subscribe(seen.append)
        for i in range(40):
            assert drv.set("delay_ms", float(i)) == f"{i}.000"
        drv.sleep(1.0)
        assert len(_links(seen, "garbage")) >= 10  # ~half of ~60 lines
        assert not [m for m in seen if isinstance(m, FaultEvent)]


def test_error_reply_carries_code_text_and_request():
    with open_rig(SIM) as drv:
        with pytest.raises(RigErrorReply) as err:
            drv.set("hold_n", 2.5)
        assert (err.value.code, err.value.text) == (3, "bad number")
        assert err.value.request == "SET,hold_n,2.500"
        assert "hold_n" not in drv.settings  # a refused value is not re-pushed later
        assert "ERR 3" in str(err.value)


# ---- resets and reconnects ---------------------------------------------------------------------


def test_board_reset_mid_run_repushes_settings():
    with open_rig(SIM, settings={"tol": 0.02, "hold_n": 5}) as drv:
        seen = []
        drv.subscribe(seen.append)
        drv.set_delay(12.5)
        drv.set("shots", 3)
        drv.set_speed(0.5)
        drv.wait_stable(30)
        drv.simulator.reset("WATCHDOG")
        assert drv.wait_until(lambda: bool(_links(seen, "reset")), 5)
        assert "4 setting(s) re-pushed" in _links(seen, "reset")[0].detail
        assert drv.get("tol") == "0.020" and drv.get("hold_n") == "5"
        assert drv.get("delay_ms") == "12.500" and drv.get("shots") == "3"
        # The board came back with the motor off; the speed is the session's business.
        assert drv.status().target_mps == 0.0
        assert drv.simulator.state()["boots"] == 2


def test_port_vanishes_and_returns():
    with open_rig(SIM, settings={"tol": 0.02}, retry_s=0.5) as drv:
        seen = []
        drv.subscribe(seen.append)
        drv.set_speed(0.4)
        drv.sleep(1.0)
        t_unplug = drv.clock()
        drv.simulator.unplug(3.0)
        # A request during the outage waits (up to its timeout) for the link to come back.
        assert drv.request("GET", "tol", timeout=10.0).fields == ("tol", "0.020")
        lost, restored = _links(seen, "lost"), _links(seen, "restored")
        assert len(lost) == 1 and len(restored) == 1
        assert lost[0].t_s < restored[0].t_s
        assert restored[0].t_s - t_unplug >= 3.0  # not before the cable is back
        assert drv.connected
        assert drv.simulator.state()["boots"] == 2  # a USB-powered board reboots
        assert drv.status().target_mps == 0.0


def test_request_during_outage_times_out_on_the_rig_clock():
    with open_rig(SIM) as drv:
        drv.simulator.unplug(30.0)
        start = drv.clock()
        with pytest.raises(RigDisconnected, match="not connected"):
            drv.request("PING", timeout=2.0)
        assert 2.0 <= drv.clock() - start < 3.0


def test_unplug_after_option():
    with open_rig("sim://?speedup=max&unplug_after=2&replug_after=1", retry_s=0.25) as drv:
        seen = []
        drv.subscribe(seen.append)
        drv.sleep(5.0)
        assert [m.kind for m in _links(seen) if m.kind in ("lost", "restored")] == ["lost", "restored"]
        assert 2.0 <= _links(seen, "lost")[0].t_s - 1.0 < 2.1  # the clock starts at 1.0 s
        assert drv.connected


def test_timed_out_reply_is_not_taken_for_the_next_request():
    port = _ScriptedPort(lambda line: None if line == "STATUS" else _default_answer(line))
    with _driver_on(port) as drv:
        with pytest.raises(RigTimeout):
            drv.request("STATUS", timeout=0.3)
        port.push("OK,STATUS,0.000,0.000,0,CW,0,IDLE,0,0,NONE")  # the late reply arrives
        assert drv.get("tol") == "0.010"
        assert port.written[-2:] == ["PING", "GET,tol"]  # re-synchronised with a PING first


# ---- versions, framing and close ---------------------------------------------------------------


class _ScriptedPort:
    """A fake port: sends a banner, answers each line with ``answer(line)`` (None = silence)."""

    def __init__(self, answer, banner="#BLURMETER,0.1.0,PROTO,1,SLOTS,20,RADIUS_MM,500",
                 eol=b"\r\n"):
        self.answer = answer
        self.eol = eol
        self.written: list[str] = []
        self._buf = bytearray()
        self._cond = threading.Condition()
        self.is_open = True
        self.in_waiting = 0
        if banner:
            self.push(banner)

    def push(self, line: str) -> None:
        with self._cond:
            self._buf += line.encode() + self.eol
            self._cond.notify_all()

    def write(self, data: bytes) -> int:
        for line in data.decode().splitlines():
            self.written.append(line)
            reply = self.answer(line)
            if reply is not None:
                self.push(reply)
        return len(data)

    def read(self, size=1) -> bytes:
        with self._cond:
            if not self._buf:
                self._cond.wait(0.05)
            if not self.is_open:
                raise serial.SerialException("closed")
            data = bytes(self._buf[:size])
            del self._buf[:size]
            return data

    def close(self) -> None:
        self.is_open = False

    def open(self) -> None:
        raise serial.SerialException("gone")


def _default_answer(line: str) -> str:
    name = line.split(",")[0]
    if name == "GET":
        return f"OK,GET,{line.split(',')[1]},0.010"
    if name == "SET":
        return f"OK,SET,{line.split(',')[1]},{line.split(',')[2]}"
    if name == "VER":
        return "OK,VER,0.1.0,1"
    return f"OK,{name}"


def _driver_on(port, **kw):
    drv = driver_mod.RigDriver("fake://", **kw)
    orig = driver_mod.open_port
    driver_mod.open_port = lambda url, **kw: port
    try:
        drv._start()
    finally:
        driver_mod.open_port = orig
    return drv


def test_unsupported_protocol_version_is_refused():
    port = _ScriptedPort(_default_answer, banner="#BLURMETER,9.0.0,PROTO,4,SLOTS,20,RADIUS_MM,500")
    with pytest.raises(RigProtocolError, match="protocol 4.*1 and 2 and 3.*update the host"):
        _driver_on(port)


def test_protocol_2_shot_and_cr_only_lines():
    port = _ScriptedPort(_default_answer, banner="#BLURMETER,0.2.0,PROTO,2,SLOTS,20,RADIUS_MM,500",
                         eol=b"\r")
    with _driver_on(port) as drv:
        seen = []
        drv.subscribe(seen.append)
        assert drv.banner.protocol_version == 2
        port.push("EVT,9000,SHOT,2,1.003,1.000,12.500,12.540,AUTO,1.004")
        drv.request("PING")
        shot = next(m for m in seen if isinstance(m, ShotEvent))
        assert isinstance(shot, ShotEvent)
        assert (shot.seq, shot.measured_mps, shot.slot_mps) == (2, 1.003, 1.004)


def test_no_banner_falls_back_to_ver():
    port = _ScriptedPort(_default_answer, banner=None)  # a board whose DTR does not reset it
    with _driver_on(port, connect_timeout_s=5, banner_wait_s=0.3) as drv:
        assert drv.banner.protocol_version == 1 and drv.banner.slots_per_rev == 0
        assert "VER" in port.written


def test_not_a_blurmeter_is_a_clear_error():
    with pytest.raises(RigProtocolError, match="no #BLURMETER banner"):
        open_rig("loop://", connect_timeout_s=1, banner_wait_s=0.3)


def test_bad_port_names_are_clear_errors():
    with pytest.raises(RigDisconnected, match="/dev/nonexistent-rig"):
        open_rig("/dev/nonexistent-rig")
    with pytest.raises(RigDisconnected, match="unknown sim:// option 'sped'"):
        open_rig("sim://?sped=3")


def test_close_halts_the_motor_and_is_idempotent():
    drv = open_rig(SIM)
    drv.set_speed(0.5)
    drv.sleep(2.0)
    sim = drv.simulator
    assert sim.state()["duty"] > 0
    drv.close()
    drv.close()
    assert sim.state()["duty"] == 0
    with pytest.raises(RigDisconnected):
        drv.status()


def test_subscriber_errors_do_not_stop_the_reader():
    with open_rig(SIM, settings={"tel_ms": 100}) as drv:
        good = []
        drv.subscribe(lambda m: 1 / 0)
        unsubscribe = drv.subscribe(good.append)
        drv.sleep(0.55)
        n = sum(isinstance(m, Telemetry) for m in good)
        assert n >= 4
        unsubscribe()
        drv.sleep(0.5)
        assert sum(isinstance(m, Telemetry) for m in good) == n


def test_manual_shot_truth():
    with open_rig(SIM, settings={"focus_ms": 0}) as drv:
        seen = []
        drv.subscribe(seen.append)
        drv.set_speed(0.5)
        drv.sleep(4.0)
        drv.fire()
        assert drv.wait_until(lambda: any(isinstance(m, ShotEvent) for m in seen), 2)
        shot = next(m for m in seen if isinstance(m, ShotEvent))
        truth = drv.simulator.shot_truth(shot.seq)
        assert shot.manual and truth.manual
        assert truth.edge_t_s is not None and truth.edge_t_s <= truth.t_s
        travelled = (truth.t_s - truth.edge_t_s) * truth.true_speed_mps * 1000.0
        assert truth.marker_arc_mm == pytest.approx(travelled - 15.0, abs=0.5)


def test_a_crashed_simulator_fails_requests_instead_of_hanging():
    with open_rig(SIM) as drv:
        def boom():
            raise RuntimeError("simulated simulator bug")

        drv.simulator._step = boom  # the next simulation step raises
        with pytest.raises((RigDisconnected, RigTimeout)):
            drv.sleep(1.0)
            drv.request("PING", timeout=1.0)


def test_reset_line_without_a_banner_also_repushes():
    with open_rig(SIM, settings={"tol": 0.03}) as drv:
        seen = []
        drv.subscribe(seen.append)
        drv.simulator.reset("BROWNOUT")
        assert drv.wait_until(lambda: len(_links(seen, "reset")) == 1, 5)
        sim = drv.simulator
        with sim.clock.cond:  # atomically, before the reader sees anything:
            sim.reset("BROWNOUT")
            sim.discard_input()  # its banner lost to noise: only the #RESET line arrives
            sim.inject(b"#RESET,BROWNOUT\r\n#LCD,OK\r\n")
        assert drv.wait_until(lambda: len(_links(seen, "reset")) == 2, 5)
        assert "without a banner" in _links(seen, "reset")[1].detail
        assert drv.get("tol") == "0.030"


def test_a_subscriber_that_calls_the_rig_gets_an_error_not_a_deadlock():
    with open_rig(SIM, settings={"tel_ms": 100}) as drv:
        errors = []

        def bad(msg):
            if isinstance(msg, Telemetry) and not errors:
                try:
                    drv.status()
                except Exception as exc:  # noqa: BLE001
                    errors.append(exc)

        drv.subscribe(bad)
        drv.sleep(0.3)
        assert errors and "subscriber callback must not talk to the rig" in str(errors[0])
        assert drv.get("tel_ms") == "100"
