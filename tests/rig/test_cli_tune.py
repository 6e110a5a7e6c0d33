"""``blurmeter rig tune``: text and --json, a failed test's exit status and reason, the script step."""

from __future__ import annotations

import json

from blurmeter.cli import main

SIM = "sim://?speedup=max&seed=21"
TRUE_GAIN = 5000.0 / (255 * 0.97)  # sim://'s default plant, mm/s per count


def _run(capsys, *argv):
    code = main(["rig", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_tune_json_reports_the_model_with_units(capsys):
    code, out, _ = _run(capsys, "-p", SIM, "tune", "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["kind"] == "rig-command" and doc["command"] == "tune"
    r = doc["result"]
    assert abs(r["gain_mmps_per_count"] / TRUE_GAIN - 1) <= 0.05
    assert abs(r["deadband_counts"] - 7.65) <= 2 and abs(r["tau_ms"] / 300 - 1) <= 0.25
    assert 3 < r["duration_s"] <= 30.5 and r["record"] == "OK"
    assert doc["units"]["gain_mmps_per_count"] == "mm/s of marker speed per PWM duty count"
    assert doc["units"]["tau_ms"] == "ms"


def test_tune_text_and_a_jammed_rod_fails_with_its_reason(capsys):
    code, out, _ = _run(capsys, "-p", SIM, "tune")
    assert code == 0 and out.startswith("motor gain ") and "kept in the board's EEPROM" in out
    code, out, err = _run(capsys, "-p", SIM + "&stall=0", "--set", "max_duty=50", "tune", "--json")
    assert code == 1
    doc = json.loads(out)
    assert doc["kind"] == "rig-error" and doc["reason"] == "NO_MOTION"
    assert "never turned" in err and "Traceback" not in err


def test_tune_as_a_script_step(tmp_path, capsys):
    script = tmp_path / "s.txt"
    script.write_text("tune\nget motor_tau_ms\n")
    code, out, _ = _run(capsys, "-p", SIM, "script", str(script))
    assert code == 0
    lines = out.splitlines()
    assert ":1: tune: motor gain" in lines[0]
    tau = lines[0].split("time constant ")[1].split(" ms")[0]
    assert lines[1].endswith(f"get motor_tau_ms: motor_tau_ms = {tau} ms")
