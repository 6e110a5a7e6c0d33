"""TUNE from the host: the protocol lines, RigDriver.tune() against sim:// (the firmware's own
bm_core under a Python plant), the record across a reboot, and every way it ends early."""

from __future__ import annotations

import threading

import pytest

from blurmeter.rig import (
    RigErrorReply,
    RigTuneAborted,
    RigTuneFailed,
    TuneFailEvent,
    TunedEvent,
    open_rig,
    parse_line,
)
from blurmeter.rig.protocol import PROTOCOL_VERSION, SUPPORTED_PROTOCOLS, ProtocolError, Info

# sim://'s default plant (rig/sim/plant.py): 5 m/s at full duty, 3 % dead band, tau 0.3 s.
TRUE_GAIN = 5000.0 / (255 * 0.97)
TRUE_DEADBAND = 0.03 * 255
TRUE_TAU_MS = 300.0


def test_tune_lines_parse_to_typed_events():
    ev = parse_line("EVT,31000,TUNED,20.182,7.652,287")
    assert isinstance(ev, TunedEvent)
    assert (ev.t_ms, ev.gain_mmps_per_count, ev.deadband_counts, ev.tau_ms) == (31000, 20.182, 7.652, 287)
    # A firmware before the fractional dead band sent whole counts.
    assert parse_line("EVT,31000,TUNED,20.182,8,287").deadband_counts == 8.0
    fail = parse_line("EVT,5,TUNE_FAIL,NO_MOTION")
    assert isinstance(fail, TuneFailEvent) and fail.reason == "NO_MOTION"
    assert parse_line("#TUNE,BAD") == Info("TUNE", ("BAD",))
    for bad in ("EVT,5,TUNED,20.1,8", "EVT,5,TUNED,x,8,287", "EVT,5,TUNED,20.1,8.5x,287", "EVT,5,TUNED,20.1,8,28.7",
                "EVT,5,TUNE_FAIL,SLEEPY", "EVT,5,TUNE_FAIL"):
        with pytest.raises(ProtocolError):
            parse_line(bad)
    assert PROTOCOL_VERSION == 3 and SUPPORTED_PROTOCOLS == (1, 2, 3)


def test_tune_identifies_the_sim_motor_and_the_board_keeps_it_across_a_reboot():
    with open_rig("sim://?speedup=max&seed=11&record=none") as rig:
        assert rig.tune_record == "NONE"
        seen: list[float] = []
        result = rig.tune(progress=seen.append)
        assert abs(result.gain_mmps_per_count / TRUE_GAIN - 1) <= 0.05
        assert abs(result.deadband_counts - TRUE_DEADBAND) <= 2
        assert abs(result.tau_ms / TRUE_TAU_MS - 1) <= 0.25
        assert 3.0 < result.duration_s <= 30.5
        assert seen and seen == sorted(seen) and seen[-1] <= result.duration_s
        assert rig.status().duty == 0
        assert float(rig.get("motor_gain")) == result.gain_mmps_per_count
        seen_reset: list = []
        rig.subscribe(lambda m: seen_reset.append(m) if getattr(m, "kind", None) == "reset" else None)
        rig.simulator.reset("BROWNOUT")
        # The driver re-pushes its settings after the reboot and says so (LinkEvent "reset").
        assert rig.wait_until(lambda: bool(seen_reset), 10.0)
        assert rig.tune_record == "OK"
        assert float(rig.get("motor_gain")) == result.gain_mmps_per_count
        assert int(rig.get("motor_tau_ms")) == result.tau_ms


def test_stop_from_another_thread_aborts_tune_with_the_motor_off():
    with open_rig("sim://?speedup=max&seed=12&record=none") as rig:
        errors: list[BaseException] = []

        def run():
            try:
                rig.tune()
            except BaseException as exc:  # noqa: BLE001 - the test inspects it
                errors.append(exc)

        worker = threading.Thread(target=run)
        worker.start()
        assert rig.wait_until(lambda: rig.clock() > 3.0, 30.0)
        rig.stop()
        worker.join(30)
        assert not worker.is_alive()
        assert len(errors) == 1 and isinstance(errors[0], RigTuneAborted)
        assert errors[0].reason == "ABORTED"
        assert rig.status().duty == 0
        assert rig.get("motor_gain") == "30.000", "the old model stays"


def test_a_jammed_rod_is_no_motion_and_a_turning_one_is_refused():
    with open_rig("sim://?speedup=max&seed=13&record=none", settings={"max_duty": 60}) as rig:
        rig.simulator.jam(True)
        with pytest.raises(RigTuneFailed, match="NO_MOTION.*never turned") as info:
            rig.tune()
        assert info.value.reason == "NO_MOTION" and not isinstance(info.value, RigTuneAborted)
        rig.simulator.jam(False)
        rig.set_speed(0.5)
        rig.sleep(2.0)
        with pytest.raises(RigErrorReply) as refused:
            rig.tune()
        assert refused.value.code == 8
        assert rig.tune_record == "NONE"
