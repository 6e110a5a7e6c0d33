"""One conformance suite for every rig backend: the shared vectors plus scenarios.

``sim://`` (the firmware's bm_core under the Python plant) and ``simavr://`` (the AVR build in
simavr, real time) must meet the same expectations; a difference is a bug in the simulator. Time
is judged on the rig's own clock (event ``t_ms``, ``drv.clock()``), never the wall clock.
The simavr side runs at real time, so its scenarios are kept short (hold_n 5, focus 0).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from blurmeter.rig import (ERROR_TEXTS, ErrorCode, FaultEvent, RigErrorReply, ShotEvent,
                           Telemetry, TriggerEvent, open_port, open_rig)
from blurmeter.rig.vectors import load_vectors

from .conftest import BACKENDS, backend_url

VECTORS = Path(__file__).resolve().parents[1] / "vectors" / "protocol.txt"
FAST = {"hold_n": 5, "focus_ms": 0, "release_ms": 50, "pulse_ms": 20}
# Waits below are generous: on simavr drv.clock() is the wall clock, which a loaded machine
# stretches; what is asserted is judged on the board's clock.


def _read_line(port, what: str) -> str:
    raw = port.readline()
    assert raw.endswith(b"\r\n"), f"no complete line ({what}): {raw!r}"
    return raw[:-2].decode("ascii")


def _replies(port, n: int, what: str) -> list[str]:
    """The next ``n`` replies (unsolicited lines skipped)."""
    got = []
    while len(got) < n:
        line = _read_line(port, what)
        if not line.startswith(("TEL,", "EVT,", "#")):
            got.append(line)
    return got


def _check(got, want, step, pending) -> None:
    for line, (kind, text) in zip(got, want):
        if kind == "exact":
            assert line == text, f"vector line {step.line_no} {pending!r}"
        else:
            assert re.fullmatch(text, line), f"vector line {step.line_no}: {line!r} !~ {text!r}"


def _replay_block(url: str, block) -> None:
    port = open_port(url, timeout=5.0)
    try:
        while not _read_line(port, "boot").startswith("#LCD,"):  # the glue's last boot line
            pass
        pending = b""
        for step in block:
            pending += step.request
            port.write(step.request)
            want = step.expects
            got = _replies(port, len(want), f"line {step.line_no}")
            if not step.request.endswith(b"\n"):
                # Half a line (the rest follows in the next step), or one a bare CR ended (a
                # protocol-2 board): no fence, it would join the line.
                _check(got, want, step, pending)
                if want:
                    pending = b""
                continue
            # A fence: the next reply must be its own, so the request produced no extra one.
            port.write(b"PING\n")
            assert _replies(port, 1, "fence") == ["OK,PING"], f"vector line {step.line_no}: extra reply"
            _check(got, want, step, pending)
            pending = b""
    finally:
        port.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_shared_vectors(backend):
    blocks = load_vectors(VECTORS)
    assert len(blocks) > 10
    # The vectors are a fresh board's: untuned (#TUNE,NONE, the default motor model), as a
    # simavr:// board is; a sim:// board comes tuned unless record=none.
    url = backend_url(backend, record="none") if backend == "sim" else backend_url(backend)
    for block in blocks:
        _replay_block(url, block)


def states_now(seen) -> list[str]:
    return [e.state for e in seen if isinstance(e, TriggerEvent)]


def _events(drv):
    seen = []
    drv.subscribe(seen.append)
    return seen


@pytest.mark.parametrize("backend", BACKENDS)
def test_spin_up_to_stable(backend):
    # Timed on the board's own clock (TEL and EVT t_ms): simavr may fall behind the wall clock on
    # a loaded machine, and drv.clock() is the wall clock there.
    with open_rig(backend_url(backend), settings={**FAST, "tel_ms": 50}) as drv:
        seen = _events(drv)
        assert drv.wait_until(lambda: any(isinstance(e, Telemetry) for e in seen), 5)
        drv.set_speed(0.5)
        st = drv.wait_stable(60)
        assert st.stable and st.target_mps == 0.5
        assert abs(st.measured_mps - 0.5) <= 0.010
        before = [e.t_ms for e in seen if isinstance(e, Telemetry) and e.target_mps == 0.0]
        stable = [e.t_ms for e in seen if getattr(e, "name", None) == "STABLE" and e.stable]
        assert stable, "no EVT,STABLE,1"
        took = (stable[0] - before[-1]) / 1000.0  # at most 50 ms early
        # The setpoint ramps at 0.5 m/s per s: not stable before 1 s. simavr's board has no motor
        # record: its controller then learns the motor on the way (issue 14), ~20 s.
        assert 1.0 <= took <= (15.0 if backend == "sim" else 45.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_shot_timing(backend):
    with open_rig(backend_url(backend), settings=FAST) as drv:
        seen = _events(drv)
        drv.set_speed(0.5)
        drv.wait_stable(60)
        drv.set_delay(10.0)
        assert drv.arm(2) == 2
        assert drv.wait_until(lambda: sum(isinstance(e, ShotEvent) for e in seen) >= 2, 30)
        shots = [e for e in seen if isinstance(e, ShotEvent)]
        assert [s.seq for s in shots] == [1, 2]
        for s in shots:
            assert not s.manual and s.delay_ms == 10.0
            assert abs(s.actual_delay_ms - 10.0) <= 0.1  # docs/protocol.md §7: within 0.1 ms
            assert abs(s.measured_mps - 0.5) <= 0.010
        states = [e.state for e in seen if isinstance(e, TriggerEvent)]
        first = states[: states.index("RELEASE") + 1]
        assert first[0] == "ARMED" and first[-3:] == ["DELAY", "SHUTTER", "RELEASE"]
        assert "WAIT_EDGE" in first
        assert drv.wait_until(lambda: states_now(seen)[-1:] == ["IDLE"], 5)
        assert drv.status().shots_done == 2


@pytest.mark.parametrize("backend", BACKENDS)
def test_watchdog_stops_a_silent_host(backend):
    with open_rig(backend_url(backend), settings=FAST, heartbeat_s=None) as drv:
        seen = _events(drv)
        drv.set_speed(0.5)
        drv.arm(1)  # the last line the board hears; its TRIG,ARMED event dates it on the board
        assert drv.wait_until(lambda: any(isinstance(e, FaultEvent) for e in seen), 20)
        armed = next(e.t_ms for e in seen if isinstance(e, TriggerEvent) and e.state == "ARMED")
        fault = next(e for e in seen if isinstance(e, FaultEvent))
        assert fault.fault == "WATCHDOG"
        assert 2000 < fault.t_ms - armed <= 2100  # wdog_ms 2000, one poll late at most
        after = [e.state for e in seen if isinstance(e, TriggerEvent) and e.t_ms >= fault.t_ms]
        assert after[:1] == ["IDLE"]  # the trigger was aborted
        st = drv.status()
        assert st.target_mps == 0.0 and st.last_fault == "WATCHDOG"


@pytest.mark.parametrize("backend", BACKENDS)
def test_heartbeat_keeps_the_motor_running(backend):
    with open_rig(backend_url(backend), settings=FAST) as drv:
        seen = _events(drv)
        drv.set_speed(0.3)
        drv.sleep(5.0)  # more than twice wdog_ms of host silence but for the heartbeat
        assert not [e for e in seen if isinstance(e, FaultEvent)]
        st = drv.status()
        assert st.target_mps == 0.3 and st.duty > 0 and st.last_fault == "NONE"


@pytest.mark.parametrize("backend", BACKENDS)
def test_stall_latches_and_clear(backend):
    with open_rig(backend_url(backend, stall=True), settings=FAST) as drv:
        seen = _events(drv)
        drv.set_speed(0.5)
        # Jammed from rest the fault comes once the duty has reached stall_duty for stall_ms
        # (issue 14); without a motor record (simavr's board) the duty climbs from a lower start.
        assert drv.wait_until(lambda: any(isinstance(e, FaultEvent) for e in seen), 90)
        fault = next(e for e in seen if isinstance(e, FaultEvent))
        assert fault.fault == "STALL"
        st = drv.status()
        assert st.duty == 0 and st.last_fault == "STALL" and st.measured_mps == 0.0
        with pytest.raises(RigErrorReply) as err:
            drv.set_speed(0.5)
        assert err.value.code == ErrorCode.FAULT_LATCHED == 10
        with pytest.raises(RigErrorReply) as err:
            drv.request("DIR", "CCW")
        assert err.value.code == 10
        drv.clear()
        assert drv.status().last_fault == "NONE"
        drv.set_speed(0.0)  # speed 0 is always allowed


@pytest.mark.parametrize("backend", BACKENDS)
def test_error_replies(backend):
    with open_rig(backend_url(backend)) as drv:
        cases = [
            (("ARM",), ErrorCode.INVALID_STATE),   # target speed 0
            (("SET", "nope", 1), ErrorCode.UNKNOWN_KEY),
            (("SPEED", 9.0), ErrorCode.OUT_OF_RANGE),
            (("DIR", "UP"), ErrorCode.BAD_ARGUMENT),
            (("FOCUS", 2.5), ErrorCode.BAD_NUMBER),
        ]
        for args, code in cases:
            with pytest.raises(RigErrorReply) as err:
                drv.request(*args)
            assert err.value.code == code
            assert err.value.text == ERROR_TEXTS[code]
            assert err.value.request.startswith(args[0])
        assert drv.send_raw("FIRE,1") == "ERR,2,bad argument count"
        assert drv.get("tol") == "0.010"  # a refused command changed nothing
        drv.request("PING")
