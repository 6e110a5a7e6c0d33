"""The host's copy of the firmware settings (blurmeter.rig.settings) against the firmware.

``defaults.h`` holds the defaults in the firmware's integer units (mm/s, milli-units, µs); the
vectors' defaults block holds what a freshly booted board echoes, which the GoogleTest suite and
the simavr tests replay through the real firmware. Both must agree with the host table."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from blurmeter.rig.settings import SETTINGS, check_value, default, parse_value, setting
from blurmeter.rig.vectors import load_vectors

ROOT = Path(__file__).resolve().parents[2]

# key -> (macro in defaults.h, factor from the firmware's unit to the host's)
_MACROS = {
    "delay_ms": ("DEFAULT_DELAY_US", 1e-3), "focus_ms": ("DEFAULT_FOCUS_LEAD_MS", 1),
    "pulse_ms": ("DEFAULT_PULSE_MS", 1), "release_ms": ("DEFAULT_RELEASE_MS", 1),
    "shots": ("DEFAULT_SHOTS", 1), "stable_to_ms": ("DEFAULT_STABLE_TIMEOUT_MS", 1),
    "edge_to_ms": ("DEFAULT_EDGE_TIMEOUT_MS", 1), "tol": ("DEFAULT_TOLERANCE_MMPS", 1e-3),
    "hold_n": ("DEFAULT_HOLD_COUNT", 1), "hold_ms": ("DEFAULT_HOLD_MS", 1),
    "tel_ms": ("DEFAULT_TELEMETRY_MS", 1), "wdog_ms": ("DEFAULT_WATCHDOG_MS", 1),
    "kp": ("DEFAULT_KP_MILLI", 1e-3), "ki": ("DEFAULT_KI_MILLI", 1e-3),
    "ff_gain": ("DEFAULT_FF_GAIN_MILLI", 1e-3), "ff_offset": ("DEFAULT_FF_OFFSET_MILLI", 1e-3),
    "ramp": ("DEFAULT_RAMP_MMPS_PER_S", 1e-3), "max_speed": ("DEFAULT_MAX_SPEED_MMPS", 1e-3),
    "max_duty": ("DEFAULT_MAX_DUTY", 1), "tach_n": ("DEFAULT_TACH_WINDOW", 1),
    "tach_to_ms": ("DEFAULT_TACH_TIMEOUT_MS", 1), "glitch_pct": ("DEFAULT_GLITCH_PERCENT", 1),
    "stall_duty": ("DEFAULT_STALL_DUTY", 1), "stall_ms": ("DEFAULT_STALL_MS", 1),
    "overspeed": ("DEFAULT_OVERSPEED_MMPS", 1e-3), "laser": ("DEFAULT_LASER_ON", 1),
    "beam_evt": ("DEFAULT_BEAM_EVENTS", 1), "vref": ("DEFAULT_VREF_MV", 1e-3),
    "pulse_rate": ("DEFAULT_PULSE_RATE_MILLI", 1e-3),
    "motor_gain": ("DEFAULT_MOTOR_GAIN_UMPS", 1e-3), "motor_deadband": ("DEFAULT_MOTOR_DEADBAND", 1e-3),
    "motor_tau_ms": ("DEFAULT_MOTOR_TAU_MS", 1),
}


def _macros() -> dict[str, int]:
    text = ""
    for name in ("config.h", "defaults.h"):
        text += (ROOT / "firmware" / "include" / name).read_text()
    raw = dict(re.findall(r"#define\s+(\w+)\s+([^/\n]+)", text))
    values: dict[str, int] = {}

    def value(name: str) -> int:
        if name not in values:
            expr = re.sub(r"(\d+)UL?\b", r"\1", raw[name].strip())
            expr = re.sub(r"[A-Z_][A-Z0-9_]*", lambda m: str(value(m.group(0))), expr)
            values[name] = int(eval(expr, {}))  # integer macros of two trusted headers
        return values[name]

    return {name: value(name) for name in raw if name.startswith("DEFAULT_")}


def test_defaults_match_defaults_h():
    macros = _macros()
    assert set(_MACROS) | {"speed"} == {s.key for s in SETTINGS}
    for key, (macro, factor) in _MACROS.items():
        assert default(key) == pytest.approx(macros[macro] * factor), key


def test_keys_and_defaults_match_what_a_fresh_board_echoes():
    """The vectors' defaults block (every GET of a freshly booted board) names every host key,
    with the host's default and number of decimals."""
    blocks = load_vectors(ROOT / "tests" / "vectors" / "protocol.txt")
    block = next(b for b in blocks if {s.text for s in b} >= {"GET,speed", "GET,pulse_rate", "GET,tol"}
                 and len(b) >= len(SETTINGS))
    echoed = {}
    for step in block:
        m = re.fullmatch(r"OK,GET,(\w+),([-0-9.]+)", step.expects[0][1])
        echoed[m.group(1)] = m.group(2)
    assert list(echoed) == [s.key for s in SETTINGS]
    for s in SETTINGS:
        assert len(echoed[s.key].partition(".")[2]) == s.decimals, s.key
        assert parse_value(s.key, echoed[s.key]) == default(s.key), s.key


def test_values_are_parsed_and_checked_in_the_keys_units():
    assert parse_value("tol", "0.020") == 0.02 and parse_value("focus_ms", "500") == 500
    assert isinstance(parse_value("focus_ms", "500"), int)
    assert check_value("tel_ms", "0") == "0"  # 0 = off, below the range 20..60000
    for bad, why in [("nan", "finite"), ("1.5", "whole number"), ("10", "out of range")]:
        with pytest.raises(ValueError, match=why):
            check_value("tel_ms", bad)
    with pytest.raises(KeyError, match="keys: speed, delay_ms"):
        setting("nope")
