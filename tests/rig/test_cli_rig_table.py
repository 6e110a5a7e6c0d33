"""``blurmeter rig``'s command table: every number checked once (command line and script), bad
lines, JSON consistency, fire, --baud, the settings dump, help, exclusive ports, resets.

The numeric cases use a port that does not exist: a refusal must come before any port opens
(exit 2 with the checker's message, never "cannot open").
"""

from __future__ import annotations

import json
import os
import threading

import pytest

from blurmeter.cli import main
from blurmeter.rig import LinkEvent, open_rig
from blurmeter.rig.settings import SETTINGS

from .conftest import BACKENDS, backend_url

SIM = "sim://?speedup=max&seed=1"
NOPORT = "/dev/nonexistent-rig"


def _run(capsys, *argv):
    try:
        code = main(["rig", *argv])
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


BAD_NUMBERS = ["nan", "inf", "-1"]  # scripts also get -inf (argparse takes it for an option)

COMMAND_CASES = [
    (["set-speed", "{x}"], "speed"),
    (["set-speed", "0.5", "--timeout", "{x}"], "timeout"),
    (["delay", "{x}"], "delay"),
    (["arm", "{x}"], "shots"),
    (["fire", "{x}"], "timeout"),
    (["monitor", "--duration", "{x}"], "timeout"),
    (["monitor", "--lost-timeout", "{x}"], "timeout"),
    (["monitor", "--tel-ms", "{x}"], "tel_ms"),
    (["--connect-timeout", "{x}", "status"], "timeout"),
    (["--baud", "{x}", "status"], "baud"),
    (["--set", "tol={x}", "status"], "tol"),
    (["set", "tol", "{x}"], "tol"),
]


@pytest.mark.parametrize("bad", BAD_NUMBERS)
@pytest.mark.parametrize("argv,what", COMMAND_CASES, ids=[" ".join(c[0]) for c in COMMAND_CASES])
def test_every_numeric_option_refuses_nan_inf_and_negative(capsys, argv, what, bad):
    code, out, err = _run(capsys, "-p", NOPORT, *[a.format(x=bad) for a in argv])
    assert code == 2 and out == ""
    assert what in err and "nonexistent" not in err and "Traceback" not in err


SCRIPT_CASES = ["speed {x}", "wait-stable {x}", "capture {x}", "capture 1 {x}", "arm {x}",
                "fire {x}", "delay {x}", "sleep {x}", "set tol {x}"]


@pytest.mark.parametrize("bad", BAD_NUMBERS + ["-inf"])
@pytest.mark.parametrize("step", SCRIPT_CASES)
def test_every_numeric_script_step_refuses_nan_inf_and_negative(tmp_path, capsys, step, bad):
    path = tmp_path / "s.txt"
    path.write_text("status\n" + step.format(x=bad) + "\n")
    code, out, err = _run(capsys, "-p", NOPORT, "script", str(path))
    assert code == 2 and out == "" and f"s.txt:2: " in err and "nonexistent" not in err


def test_bad_lines_are_usage_errors_with_reasons(tmp_path, capsys):
    code, _, err = _run(capsys, "-p", NOPORT, "send", "PING\r")
    assert code == 2 and "'\\r'" in err and "without line ends" in err
    code, _, err = _run(capsys, "-p", NOPORT, "send", "")
    assert code == 2 and "the line is empty" in err
    code, _, err = _run(capsys, "-p", NOPORT, "send", "x" * 65)
    assert code == 2 and "65 characters; the firmware accepts 64" in err
    path = tmp_path / "s.txt"
    path.write_text("speed abc\n")
    code, _, err = _run(capsys, "-p", NOPORT, "script", str(path))
    assert code == 2 and "s.txt:1: speed: 'abc' is not a number (m/s)" in err
    path.write_text("get nope\n")
    code, _, err = _run(capsys, "-p", NOPORT, "script", str(path))
    assert code == 2 and "unknown setting 'nope'; keys: speed, delay_ms" in err


def test_a_script_saved_with_a_bom_runs(tmp_path, capsys):
    path = tmp_path / "bom.txt"
    path.write_bytes("\ufeffstatus\nget tol\n".encode("utf-8"))
    code, out, _ = _run(capsys, "-p", SIM, "script", str(path), "--json")
    steps = [json.loads(line) for line in out.splitlines()]
    assert code == 0 and [s["step"] for s in steps] == ["status", "get tol"]
    assert steps[1]["result"] == {"key": "tol", "value": 0.01, "unit": "m/s"}


def test_json_is_consistent(tmp_path, capsys):
    code, out, _ = _run(capsys, "-p", SIM, "send", "FOO", "--json")
    doc = json.loads(out)
    assert code == 1 and doc["kind"] == "rig-error" and doc["code"] == 1
    assert doc["error_kind"] == "refused" and doc["result"]["reply"] == "ERR,1,unknown command"
    doc = json.loads(_run(capsys, "-p", SIM, "get", "focus_ms", "--json")[1])
    assert doc["result"]["value"] == 500 and isinstance(doc["result"]["value"], int)
    doc = json.loads(_run(capsys, "-p", SIM, "set", "kp", "41.5", "--json")[1])
    assert doc["result"]["value"] == 41.5 and doc["result"]["unit"] == "duty/(m/s)"
    doc = json.loads(_run(capsys, "-p", SIM, "set-speed", "0.3", "--json")[1])
    assert doc["result"]["direction"] == "CW"  # as the board holds it, never null
    path = tmp_path / "s.txt"
    path.write_text("sleep 0.25\nsend FOO\n")
    code, out, _ = _run(capsys, "-p", SIM, "script", str(path), "--json")
    steps = [json.loads(line) for line in out.splitlines()]
    assert code == 1 and not steps[1]["ok"] and steps[1]["error_kind"] == "refused"
    assert steps[1]["host_s"] >= steps[0]["host_s"] >= 0.25


def test_monitor_time_bases(capsys):
    """Board time in t_ms (and a BEAM edge on the same origin), host time in host_s everywhere."""
    code, out, _ = _run(capsys, "-p", SIM, "--set", "beam_evt=1", "--set", "speed=0.5",
                        "monitor", "--duration", "3", "--json")
    docs = [json.loads(line) for line in out.splitlines()]
    assert code == 0 and all("host_s" in d for d in docs)
    beams = [d for d in docs if d["kind"] == "rig-event" and d["name"] == "BEAM"]
    assert len(beams) > 5
    # the event follows its edge by up to one 20 ms control tick (as on simavr); before the fix
    # sim:// stamped the edge 1000 ms after the event
    assert all(0 <= b["t_ms"] - b["edge_us"] / 1000 <= 25 for b in beams)


def test_fire_waits_for_the_shot_or_says_it_did_not_happen(tmp_path, capsys):
    code, out, _ = _run(capsys, "-p", SIM, "fire", "--json")
    doc = json.loads(out)
    # focus_ms is 500 by default: the shot comes half a second of board time after FIRE
    assert code == 0 and doc["result"]["shot"]["manual"] and doc["result"]["shot"]["seq"] == 1
    assert doc["result"]["shot"]["t_ms"] >= 500
    code, out, err = _run(capsys, "-p", SIM, "fire", "0.2")
    assert code == 1 and "no shot within 0.2 s" in err and "FOCUS" in err
    path = tmp_path / "s.txt"
    path.write_text("fire\nfire 0.1\n")
    code, out, _ = _run(capsys, "-p", SIM, "script", str(path))
    lines = out.splitlines()
    assert code == 1 and ": fire: shot #1 at" in lines[0]
    assert "FAILED" in lines[1] and "FOCUS" in lines[1] and "fired" not in out


def test_baud_settings_dump_and_help(capsys):
    # An untuned board (sim:// boards come with a TUNE record of their motor otherwise, which sets
    # the motor_* keys): every key but the one set is the firmware's default.
    code, out, _ = _run(capsys, "-p", SIM + "&record=none", "--baud", "57600", "--set", "tol=0.02",
                        "settings", "--json")
    values = json.loads(out)["result"]["settings"]
    assert code == 0 and values["tol"] == 0.02
    assert {k: v for k, v in values.items() if k != "tol"} == \
        {s.key: (int(s.default) if s.decimals == 0 else s.default) for s in SETTINGS if s.key != "tol"}
    # A tuned board reports its record's motor model there instead.
    tuned = json.loads(_run(capsys, "-p", SIM, "settings", "--json")[1])["result"]["settings"]
    assert tuned["motor_tau_ms"] > 0 and tuned["motor_gain"] != values["motor_gain"]
    with open_rig(SIM, baudrate=57600) as drv:
        assert drv._ser.baudrate == 57600
    _run(capsys, "--help")
    out = _run(capsys, "--help")[1]
    assert "delay_ms     0.000..60000.000 ms (default 0.000)" in out and "wdog_ms" in out
    assert "129/130/143" in out
    assert "milliseconds, 0..60000" in _run(capsys, "delay", "--help")[1]
    assert "0 or 20..60000 ms" in _run(capsys, "--help")[1]
    ports_help = _run(capsys, "ports", "--help")[1]
    assert "--json" in ports_help and "--port" not in ports_help and "--set" not in ports_help


def test_a_second_opener_of_a_device_gets_a_clear_error(capsys):
    from blurmeter.rig.ports import PortBusy, open_port

    master, slave = os.openpty()
    path = os.ttyname(slave)
    try:
        first = open_port(path)
        try:
            with pytest.raises(PortBusy, match="in use by another program"):
                open_port(path)
            code, _, err = _run(capsys, "-p", path, "status")
            assert code == 2 and "in use by another program" in err
        finally:
            first.close()
        open_port(path).close()  # free again once the first one closed it
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_board_reset_never_restarts_the_motor(backend):
    """--set speed=... (settings={"speed": ...}) is pushed on connect only; tol is re-pushed."""
    url = backend_url(backend)
    events: list[LinkEvent] = []
    reset = threading.Event()

    def on_msg(msg):
        if isinstance(msg, LinkEvent) and msg.kind == "reset":
            events.append(msg)
            reset.set()

    with open_rig(url, settings={"speed": 0.5, "tol": 0.02}) as drv:
        drv.subscribe(on_msg)
        assert drv.status().target_mps == 0.5
        drv.sleep(1.0)
        assert drv.status().duty > 0
        if backend == "sim":
            drv.simulator.reset("EXTERNAL")
        else:
            os.close(os.open(drv._ser.pty_path, os.O_RDWR | os.O_NOCTTY))  # bmsim: a reopen resets
        assert drv.wait_until(reset.is_set, 10.0)
        drv.sleep(1.0)
        st = drv.status()
        assert st.target_mps == 0.0 and st.duty == 0
        assert drv.get("tol") == "0.020"


def test_set_speed_is_not_pushed_again_when_the_board_comes_back(capsys):
    """The issue's case: the cable out at 2 s, back at 5 s; the board reboots with the motor off
    and stays so (before: the rod spun up again by itself)."""
    code, out, err = _run(capsys, "-p", "sim://?speedup=max&unplug_after=2&replug_after=3",
                          "--set", "speed=0.5", "--set", "tol=0.02", "monitor", "--duration", "8",
                          "--json")
    docs = [json.loads(line) for line in out.splitlines()]
    # The rebooted board reports while the host re-pushes its settings, so its first telemetry
    # may come before "restored": everything after "lost" is the new board's.
    lost = next(i for i, d in enumerate(docs) if d["kind"] == "rig-link" and d["link"] == "lost")
    back = next(i for i, d in enumerate(docs) if d["kind"] == "rig-link" and d["link"] == "restored")
    before = [d for d in docs[:lost] if d["kind"] == "rig-telemetry"]
    after = [d for d in docs[lost:] if d["kind"] == "rig-telemetry"]
    assert code == 0 and "port lost at host" in err and "port back at host" in err and lost < back
    assert before and all(d["target_mps"] == 0.5 for d in before)
    assert len(after) >= 10 and all(d["target_mps"] == 0.0 and d["duty"] == 0 for d in after)
    assert sum(1 for d in docs[back:] if d["kind"] == "rig-telemetry") >= 10
