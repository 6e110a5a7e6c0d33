"""``blurmeter rig ...`` against sim:// (and status against simavr://)."""

from __future__ import annotations

import json

import pytest

from blurmeter.cli import main

from .conftest import firmware_protocol, simavr_available

SIM = "sim://?speedup=max&seed=1"


def _run(capsys, *argv):
    code = main(["rig", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_status_text_and_json(capsys):
    code, out, _ = _run(capsys, "--port", SIM, "status")
    assert code == 0
    assert out.startswith("target 0.000 m/s  measured 0.000 m/s  duty 0  CW  not stable  trigger IDLE")
    code, out, _ = _run(capsys, "--port", SIM, "status", "--json")
    doc = json.loads(out)
    assert doc["schema"] == 1 and doc["kind"] == "rig-status"
    assert doc["status"]["target_mps"] == 0.0 and doc["status"]["last_fault"] == "NONE"
    assert doc["protocol"] == firmware_protocol() and doc["units"]["measured_mps"] == "m/s"


def test_set_speed_wait_stable_json(capsys):
    code, out, _ = _run(capsys, "-p", SIM, "--set", "hold_n=5", "set-speed", "0.5", "--dir", "ccw",
                        "--wait-stable", "--timeout", "30", "--json")
    assert code == 0
    doc = json.loads(out)
    st = doc["result"]["status"]
    assert st["stable"] and st["direction"] == "CCW" and abs(st["measured_mps"] - 0.5) <= 0.01
    assert 1.0 <= doc["result"]["elapsed_s"] <= 30


def test_wait_stable_timeout_fails_with_exit_1(capsys):
    # Jammed from rest: the fault comes once the controller has raised the duty to stall_duty and
    # held it for stall_ms (issue 14: below that duty a rod is "not moving yet"), ~11 s at 0.5 m/s
    # without a motor record.
    code, out, err = _run(capsys, "-p", SIM + "&stall", "set-speed", "0.5", "--wait-stable",
                          "--timeout", "20")
    assert code == 1
    assert "STALL" in err


def test_get_set_send_and_error_replies(capsys):
    assert _run(capsys, "-p", SIM, "set", "tol", "0.0155")[1].strip() == "0.016"
    assert _run(capsys, "-p", SIM, "get", "ramp")[1].strip() == "0.500"
    assert _run(capsys, "-p", SIM, "send", "GET,tol*0d")[1].strip() == "OK,GET,tol,0.010*26"
    code, out, _ = _run(capsys, "-p", SIM, "send", "SET,nope,1")
    assert code == 1 and out.strip() == "ERR,9,unknown key"
    code, out, err = _run(capsys, "-p", SIM, "set", "tol", "2", "--json")  # range checked here
    assert code == 2 and out == "" and "tol: 2 is out of range (0.001..1.000 m/s)" in err
    code, out, err = _run(capsys, "-p", SIM, "send", "SET,nope,1", "--json")
    assert code == 1
    doc = json.loads(out)
    assert doc["kind"] == "rig-error" and doc["code"] == 9 and "unknown key" in doc["error"]
    assert doc["error_kind"] == "refused" and doc["result"]["reply"] == "ERR,9,unknown key"
    code, _, err = _run(capsys, "-p", SIM, "arm")  # target 0
    assert code == 1 and "ERR 8" in err


def test_usage_errors_exit_2(capsys):
    assert _run(capsys, "status")[0] == 2                       # no --port
    code, _, err = _run(capsys, "-p", "/dev/nonexistent-rig", "status")
    assert code == 2 and "nonexistent-rig" in err
    code, _, err = _run(capsys, "-p", SIM, "--set", "tol", "status")
    assert code == 2 and "KEY=VALUE" in err


def test_monitor_json_lines_on_the_rig_clock(capsys):
    code, out, _ = _run(capsys, "-p", SIM, "monitor", "--duration", "1", "--tel-ms", "100", "--json")
    assert code == 0
    docs = [json.loads(line) for line in out.splitlines()]
    tel = [d for d in docs if d["kind"] == "rig-telemetry"]
    assert 9 <= len(tel) <= 11  # one every 100 ms of rig time for 1 s
    stamps = [d["t_ms"] for d in tel]
    assert all(b - a == 100 for a, b in zip(stamps, stamps[1:]))


def test_monitor_text(capsys):
    code, out, _ = _run(capsys, "-p", SIM, "monitor", "--duration", "0.5")
    lines = out.splitlines()
    assert code == 0 and len(lines) >= 2 and all(" TEL target " in line for line in lines)


SCRIPT = """\
# spin up, shoot twice, stop
set hold_n 5
speed 0.5
wait-stable 30
delay 10
capture 2
get shots
sleep 0.5
stop
"""


def test_script_runs_every_step(tmp_path, capsys):
    path = tmp_path / "run.txt"
    path.write_text(SCRIPT)
    code, out, _ = _run(capsys, "-p", SIM, "script", str(path), "--json")
    assert code == 0
    steps = [json.loads(line) for line in out.splitlines()]
    assert [s["line"] for s in steps] == [2, 3, 4, 5, 6, 7, 8, 9]
    assert all(s["ok"] and s["kind"] == "rig-script-step" for s in steps)
    shots = steps[4]["result"]["shots"]
    assert [s["seq"] for s in shots] == [1, 2]
    assert all(abs(s["actual_delay_ms"] - 10.0) <= 0.1 for s in shots)
    assert steps[5]["result"]["value"] == 1 and steps[5]["result"]["unit"] == "count"
    assert steps[6]["host_s"] - steps[5]["host_s"] == pytest.approx(0.5, abs=0.01)


def test_script_stops_at_the_first_failed_step(tmp_path, capsys):
    path = tmp_path / "bad.txt"
    path.write_text("set tol 0.02\nsend SET,nope,1\nspeed 0.5\n")
    code, out, _ = _run(capsys, "-p", SIM, "script", str(path))
    lines = out.splitlines()
    assert code == 1 and len(lines) == 2
    assert lines[0].endswith("set tol 0.02: tol = 0.020 m/s")
    assert ":2: send SET,nope,1: FAILED" in lines[1] and "unknown key" in lines[1]


def test_script_is_checked_before_the_port_opens(tmp_path, capsys):
    path = tmp_path / "typo.txt"
    path.write_text("speed 0.5\nwait-stabel 30\n")
    code, out, err = _run(capsys, "-p", "/dev/nonexistent-rig", "script", str(path))
    assert code == 2 and ":2: unknown step 'wait-stabel'" in err and out == ""
    path.write_text("speed fast\n")
    assert _run(capsys, "-p", SIM, "script", str(path))[0] == 2


def test_ports_lists_virtual_rigs(capsys):
    code, out, _ = _run(capsys, "ports", "--json")
    doc = json.loads(out)
    assert code == 0 and doc["kind"] == "rig-ports" and doc["virtual"] == ["sim://", "simavr://"]
    assert all({"device", "description", "hwid", "likely_rig"} <= set(p) for p in doc["ports"])


def test_status_against_simavr(capsys):
    simavr_available()
    code, out, _ = _run(capsys, "-p", "simavr://", "status", "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["status"]["trigger_state"] == "IDLE" and doc["firmware"]
    assert doc["protocol"] == firmware_protocol()


def test_ports_put_likely_boards_first_with_their_usb_description(monkeypatch, capsys):
    from types import SimpleNamespace

    import serial.tools.list_ports

    fake = [
        SimpleNamespace(device="/dev/ttyS0", description="n/a", hwid="n/a", vid=None, pid=None,
                        serial_number=None, manufacturer=None),
        SimpleNamespace(device="/dev/ttyUSB0", description="USB2.0-Serial",
                        hwid="USB VID:PID=1A86:7523 LOCATION=1-2", vid=0x1A86, pid=0x7523,
                        serial_number=None, manufacturer="QinHeng"),
        SimpleNamespace(device="/dev/ttyACM0", description="Arduino Uno",
                        hwid="USB VID:PID=2341:0043 SER=7563 LOCATION=1-1:1.0", vid=0x2341,
                        pid=0x0043, serial_number="7563", manufacturer="Arduino (www.arduino.cc)"),
    ]
    monkeypatch.setattr(serial.tools.list_ports, "comports", lambda: fake)
    code, out, _ = _run(capsys, "ports")
    lines = out.splitlines()
    assert code == 0
    assert lines[0].startswith("/dev/ttyACM0") and "Arduino Uno" in lines[0] and "likely the rig" in lines[0]
    assert lines[1].startswith("/dev/ttyUSB0") and "likely the rig" in lines[1]
    assert lines[2].startswith("/dev/ttyS0") and "likely" not in lines[2]
    doc = json.loads(_run(capsys, "ports", "--json")[1])
    assert [p["device"] for p in doc["ports"]] == ["/dev/ttyACM0", "/dev/ttyUSB0", "/dev/ttyS0"]
    assert doc["ports"][0]["vid"] == 0x2341 and doc["ports"][0]["serial_number"] == "7563"
