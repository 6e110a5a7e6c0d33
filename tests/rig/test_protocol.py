"""blurmeter.rig.protocol against the shared vectors and the firmware's own tables.

tests/vectors/protocol.txt is replayed through the C++ Rig by the GoogleTest suite, so every
expected reply in it is what the firmware really sends; these tests hold the Python side to it.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from blurmeter.rig.vectors import load_vectors
from blurmeter.rig import (
    COMMANDS,
    ERROR_TEXTS,
    FAULTS,
    TUNE_FAILURES,
    TUNE_RECORD_STATES,
    LINE_MAX,
    PROTOCOL_VERSION,
    TRIGGER_STATES,
    Banner,
    ButtonEvent,
    ErrorCode,
    Event,
    FaultEvent,
    Info,
    ProtocolError,
    Reply,
    ShotEvent,
    StableEvent,
    Telemetry,
    TriggerEvent,
    checksum,
    format_command,
    format_legacy,
    is_unsolicited,
    parse_line,
    parse_status,
)

ROOT = Path(__file__).resolve().parents[2]
VECTORS = ROOT / "tests" / "vectors" / "protocol.txt"
DOC = ROOT / "docs" / "protocol.md"
BM_CORE = ROOT / "firmware" / "lib" / "bm_core"


BLOCKS = load_vectors(VECTORS)
STEPS = [s for b in BLOCKS for s in b]
EXACT = [(s, t) for s in STEPS for kind, t in s.expects if kind == "exact"]


def test_vectors_are_substantial():
    assert len(BLOCKS) >= 10
    assert len(EXACT) >= 150


@pytest.mark.parametrize("text", sorted({t for _, t in EXACT}))
def test_every_expected_reply_parses(text):
    reply = parse_line(text)
    assert isinstance(reply, Reply)
    assert reply.checksummed == ("*" in text)
    if reply.ok:
        assert reply.command in COMMANDS
    else:
        assert reply.error is not None, text
        assert reply.text == ERROR_TEXTS[reply.error]


def test_vectors_cover_error_codes():
    codes = {parse_line(t).code for _, t in EXACT if t.startswith("ERR,")}
    # ERR,10 needs a latched stall/overspeed, i.e. time and a plant (docs/protocol.md §14);
    # ERR,13 bytes a full receive buffer dropped, which no byte stream can express
    # (firmware/sim/test_e2e_faults.py overflows the real buffer).
    assert codes == {int(c) for c in ErrorCode} - {ErrorCode.FAULT_LATCHED, ErrorCode.INPUT_LOST}


def test_regex_expectations_are_valid_python_regexes():
    patterns = [t for s in STEPS for kind, t in s.expects if kind == "regex"]
    assert patterns
    for p in patterns:
        re.compile(p)


def test_error_table_matches_docs():
    rows = re.findall(r"^\| (\d+) \| `([^`]+)` \|", DOC.read_text(encoding="utf-8"), re.M)
    assert {int(c): t for c, t in rows} == {int(c): t for c, t in ERROR_TEXTS.items()}


def test_error_table_matches_firmware():
    header = (BM_CORE / "protocol.h").read_text()
    enum = {int(v): k for k, v in re.findall(r"\b(ERR_[A-Z_]+) = (\d+),", header)}
    source = (BM_CORE / "protocol.cpp").read_text()
    table = source[source.index("kErrorTexts") : source.index("};", source.index("kErrorTexts"))]
    texts = re.findall(r'"([^"]*)"', table)
    assert texts[0] == "ok"
    firmware = {code: texts[code] for code in enum if code > 0}
    assert firmware == {int(c): t for c, t in ERROR_TEXTS.items()}


def test_name_tables_match_firmware():
    trigger = (BM_CORE / "trigger.cpp").read_text()
    states = re.search(r"kStateNames[^=]*=\s*\{(.*?)\};", trigger, re.S).group(1)
    assert tuple(re.findall(r'"([A-Z_]+)"', states)) == TRIGGER_STATES
    rig = (BM_CORE / "rig.cpp").read_text()
    faults = re.search(r"kFaultNames[^=]*=\s*\{(.*?)\};", rig, re.S).group(1)
    assert tuple(re.findall(r'"([A-Z_]+)"', faults)) == ("NONE",) + FAULTS
    commands = (BM_CORE / "protocol.cpp").read_text()
    names = re.search(r"kCommandNames[^=]*=\s*\{(.*?)\};", commands, re.S).group(1)
    assert tuple(n for n in re.findall(r'"([A-Z]*)"', names) if n) == COMMANDS
    tune = (BM_CORE / "motor_tune.cpp").read_text()
    reasons = re.search(r"kFailureNames[^=]*=\s*\{(.*?)\};", tune, re.S).group(1)
    assert tuple(re.findall(r'"([A-Z_]+)"', reasons)) == ("NONE",) + TUNE_FAILURES
    record = (BM_CORE / "motor_record.cpp").read_text()
    states = re.search(r"kStatusNames[^=]*=\s*\{(.*?)\};", record, re.S).group(1)
    assert tuple(re.findall(r'"([A-Z_]+)"', states)) == TUNE_RECORD_STATES


def test_settings_table_in_docs_matches_firmware_defaults():
    # The vectors' defaults block is checked against the firmware by the GoogleTest replay.
    section = DOC.read_text(encoding="utf-8").split("## 12.")[1].split("\n## ")[0]
    documented = {
        key: (int(decimals), default)
        for key, decimals, default in re.findall(
            r"^\| `([a-z_]+)` \| [^|]+ \| (\d) \| [^|]+ \| ([-\d.]+) \|", section, re.M
        )
    }
    # The block that GETs every key right after boot.
    block = next(b for b in BLOCKS if all((s.text or "").startswith("GET,") for s in b))
    firmware = {}
    for step in block:
        key, value = parse_line(step.expects[0][1]).fields
        firmware[key] = value
    assert set(documented) == set(firmware)
    for key, (decimals, default) in documented.items():
        assert firmware[key] == default, key
        assert (len(default.split(".")[1]) if "." in default else 0) == decimals, key


def _host_args(fields: list[str]) -> list[object] | None:
    """The Python values format_command would turn into exactly these fields, if any."""
    out: list[object] = []
    for f in fields:
        if re.fullmatch(r"-?\d+\.\d{3}", f):
            out.append(float(f))
        elif re.fullmatch(r"-?\d+", f):
            out.append(int(f))
        elif re.fullmatch(r"[A-Za-z_]+", f):
            out.append(f)
        else:
            return None
    return out


def test_format_command_reproduces_every_canonical_request():
    reproduced = 0
    legacy = 0
    for step in STEPS:
        line = step.text
        if line is None:
            continue
        body, star, suffix = line.partition("*")
        if star and (not re.fullmatch(r"[0-9A-F]{2}", suffix) or int(suffix, 16) != checksum(body)):
            continue  # deliberately broken checksums: the formatter never produces them
        fields = body.split(",")
        args = _host_args(fields[1:])
        if args is None:
            continue
        if fields[0] in COMMANDS and fields[0] != "CSV":
            assert format_command(fields[0], *args, checksum=bool(star)) == line
            reproduced += 1
        elif len(fields) == 4 and all(isinstance(a, float) for a in _host_args(fields) or []):
            assert format_legacy(*map(float, fields), checksum=bool(star)) == line
            reproduced += 1
            legacy += 1
    assert reproduced >= 60
    assert legacy >= 1


def test_float_rounding_matches_firmware_echo():
    # Requests with more decimals than the firmware keeps: its echo shows how it rounded them,
    # and format_command must round the same way.
    checked = 0
    for step in STEPS:
        line = step.text
        m = line and re.fullmatch(r"(SPEED|DELAY|PULSE),([-+]?\d*\.\d+)", line)
        if not m or not step.expects or step.expects[0][0] != "exact":
            continue
        reply = parse_line(step.expects[0][1])
        if not reply.ok:
            continue
        assert format_command(m.group(1), float(m.group(2))) == f"{m.group(1)},{reply.fields[0]}"
        checked += 1
    assert checked >= 5


def test_checksums_agree_with_firmware_vectors():
    checked = 0
    for step in STEPS:
        for kind, text in step.expects:
            if kind == "exact" and "*" in text:
                body, _, suffix = text.partition("*")
                assert int(suffix, 16) == checksum(body), text
                checked += 1
        line = step.text
        if line and "*" in line:
            body, _, suffix = line.partition("*")
            rejected = step.expects and step.expects[0][1].startswith("ERR,6,")
            well_formed = bool(re.fullmatch(r"[0-9A-Fa-f]{2}", suffix))
            valid = well_formed and int(suffix, 16) == checksum(body)
            assert valid != bool(rejected), line
            checked += 1
    assert checked >= 20


def test_checksum_known_values():
    assert checksum("PING") == 0x10
    assert checksum("") == 0
    assert format_command("PING", checksum=True) == "PING*10"
    assert format_command("SET", "tol", 0.015, checksum=True) == "SET,tol,0.015*1F"


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (("SPEED", 1.5), "SPEED,1.500"),
        (("speed", 2), "SPEED,2"),
        (("DELAY", 12.3456), "DELAY,12.346"),
        (("DELAY", 0.0004), "DELAY,0.000"),
        (("DELAY", -0.0004), "DELAY,0.000"),
        (("SET", "beam_evt", True), "SET,beam_evt,1"),
        (("DIR", "CCW"), "DIR,CCW"),
        (("ARM",), "ARM"),
        (("ARM", 3), "ARM,3"),
    ],
)
def test_format_command(args, line):
    assert format_command(*args) == line


def test_format_legacy():
    assert format_legacy(12.5, 3.3, 0, 1.2) == "12.500,3.300,0.000,1.200"
    expected = "0.000,5.000,20.000,0.000"
    assert format_legacy(0, 5, 20, 0, checksum=True) == f"{expected}*{checksum(expected):02X}"


@pytest.mark.parametrize(
    "args",
    [
        ("",),
        ("SPEED,1",),
        ("BOGUS",),
        ("CSV", 1, 2, 3, 4),
        ("SPEED", math.nan),
        ("SPEED", math.inf),
        ("SET", "a,b", 1),
        ("SET", "tol*", 1),
        ("SET", " tol", 1),
        ("SET", "", 1),
        ("SET", "t\u00f6l", 1),
        ("SPEED", None),
        ("SET", "x" * 60, 1),
    ],
)
def test_format_command_rejects(args):
    with pytest.raises(ProtocolError):
        format_command(*args)


def test_line_max_is_the_firmware_limit():
    config = (ROOT / "firmware" / "include" / "config.h").read_text()
    assert int(re.search(r"#define LINE_MAX (\d+)", config).group(1)) == LINE_MAX


def test_parse_banner():
    b = parse_line("#BLURMETER,0.1.0,PROTO,1,SLOTS,20,RADIUS_MM,500\r\n")
    assert b == Banner("0.1.0", 1, 20, 500)
    assert is_unsolicited("#BLURMETER,0.1.0,PROTO,1,SLOTS,20,RADIUS_MM,500")


def test_parse_information_lines():
    # The glue reports the reset cause and the LCD after the banner (docs/firmware.md).
    assert parse_line("#RESET,WATCHDOG") == Info("RESET", ("WATCHDOG",))
    assert parse_line("#LCD,ABSENT\r\n") == Info("LCD", ("ABSENT",))
    assert is_unsolicited("#LCD,LOST")


def test_parse_status():
    status = parse_status(parse_line("OK,STATUS,1.500,1.498,87,CCW,1,WAIT_EDGE,3,2,STALL"))
    assert status.target_mps == 1.5
    assert status.measured_mps == pytest.approx(1.498)
    assert status.duty == 87
    assert status.direction == "CCW"
    assert status.stable is True
    assert status.trigger_state == "WAIT_EDGE"
    assert (status.shots_done, status.shots_remaining) == (3, 2)
    assert status.last_fault == "STALL"
    with pytest.raises(ProtocolError):
        parse_status(parse_line("OK,PING"))
    with pytest.raises(ProtocolError):
        parse_status(parse_line("OK,STATUS,1.500"))


def test_protocol_version_matches_firmware():
    config = (ROOT / "firmware" / "include" / "config.h").read_text()
    assert int(re.search(r"#define BM_PROTO_VERSION (\d+)", config).group(1)) == PROTOCOL_VERSION
    assert parse_line("#BLURMETER,0.2.0,PROTO,2,SLOTS,20,RADIUS_MM,500").protocol_version == 2


def test_parse_telemetry():
    t = parse_line("TEL,15020,1.500,1.450,1.498,87,CW,1,WAIT_EDGE")
    assert t == Telemetry(15020, 1.5, 1.45, 1.498, 87, "CW", True, "WAIT_EDGE")
    assert is_unsolicited("TEL,15020,1.500,1.450,1.498,87,CW,1,WAIT_EDGE")


def test_parse_events():
    shot = parse_line("EVT,9000,SHOT,2,1.003,1.000,12.500,12.540,MANUAL")
    assert isinstance(shot, ShotEvent)
    assert (shot.t_ms, shot.seq, shot.manual) == (9000, 2, True)
    assert shot.measured_mps == pytest.approx(1.003)
    assert shot.delay_ms == 12.5 and shot.actual_delay_ms == pytest.approx(12.54)
    assert shot.slot_mps is None, "a protocol-1 SHOT has no slot speed"
    v2 = parse_line("EVT,9000,SHOT,3,1.003,1.000,12.500,12.502,AUTO,0.951\r")
    assert isinstance(v2, ShotEvent) and v2.slot_mps == pytest.approx(0.951)
    assert (v2.seq, v2.manual, v2.actual_delay_ms) == (3, False, pytest.approx(12.502))
    with pytest.raises(ProtocolError):
        parse_line("EVT,9000,SHOT,3,1.003,1.000,12.500,12.502,AUTO,fast")
    with pytest.raises(ProtocolError):
        parse_line("EVT,9000,SHOT,3,1.003,1.000,12.500,12.502,AUTO,0.9,1")
    assert parse_line("EVT,2,FAULT,GLITCH_SHOT").fault == "GLITCH_SHOT"
    trig = parse_line("EVT,1,TRIG,WAIT_STABLE")
    assert trig == TriggerEvent(1, "TRIG", ("WAIT_STABLE",), "WAIT_STABLE")
    assert parse_line("EVT,1,STABLE,0").stable is False
    assert isinstance(parse_line("EVT,1,STABLE,1"), StableEvent)
    assert parse_line("EVT,2,FAULT,WATCHDOG") == FaultEvent(2, "FAULT", ("WATCHDOG",), "WATCHDOG")
    assert isinstance(parse_line("EVT,3,BUTTON,LONG"), ButtonEvent)
    assert parse_line("EVT,4,BEAM,4294967295").edge_us == 4294967295
    future = parse_line("EVT,5,NEWTHING,a,b")
    assert type(future) is Event and future.args == ("a", "b")


@pytest.mark.parametrize(
    "line",
    [
        "",
        "\r\n",
        "HELLO",
        "OK",
        "OK,NOPE",
        "ok,PING",
        "ERR,x,bad number",
        "ERR,0,ok",
        "ERR,3",
        "ERR,3,bad,number",
        "OK,PING*39",
        "OK,PING*3",
        "OK,PING*ZZ",
        "OK,PING\x00",
        "TEL,1,2",
        "TEL,1,1.500,1.500,1.498,87,UP,1,IDLE",
        "TEL,1,1.500,1.500,fast,87,CW,1,IDLE",
        "TEL,1,1.500,1.500,1.498,87,CW,2,IDLE",
        "TEL,1,1.500,1.500,1.498,87,CW,1,NAPPING",
        "TEL,1,1.500,1.500,1.498,87,CW,1,IDLE*00",
        "EVT,1",
        "EVT,x,TRIG,IDLE",
        "EVT,1,TRIG,SLEEP",
        "EVT,1,TRIG",
        "EVT,1,SHOT,1,1.0,1.0,12.5,12.5",
        "EVT,1,SHOT,1,1.0,1.0,12.5,12.5,MAYBE",
        "EVT,1,FAULT,GREMLINS",
        "EVT,1,BEAM,-",
        "EVT,1,bad name",
        "#",
        "#bad name,1",
        "#BLURMETER,0.1.0",
        "#BLURMETER,0.1.0,PROTO,x,SLOTS,20,RADIUS_MM,500",
    ],
)
def test_malformed_lines_raise(line):
    with pytest.raises(ProtocolError):
        parse_line(line)


def test_reply_error_property():
    r = parse_line("ERR,6,bad checksum*39")
    assert r.error is ErrorCode.BAD_CHECKSUM and r.checksummed
    assert parse_line("ERR,99,from the future").error is None
    assert parse_line("OK,GET,tol,0.010").fields == ("tol", "0.010")
