"""The virtual rig: the real AVR firmware in simavr, real time, its serial port on a pty.

This is what ``make virtual-rig`` runs for people without a board; here pyserial talks to it
exactly as the host application would talk to an Arduino on /dev/ttyACM0.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import os

import pytest
import serial

from blurmeter.rig.simavr import toolchain_missing

from blurmeter.rig import PROTOCOL_VERSION

ROOT = Path(__file__).resolve().parents[2]
BMSIM = ROOT / "build" / "sim" / "bmsim"
HEX = ROOT / "build" / "firmware" / "blurmeter.hex"


if toolchain_missing() is not None and os.environ.get("BM_REQUIRE_SIM"):
    # scripts/test.sh installs the toolchain, so there a missing tool is a failure.
    raise RuntimeError(f"BM_REQUIRE_SIM is set but {toolchain_missing()}")

pytestmark = pytest.mark.skipif(toolchain_missing() is not None,
                                reason=str(toolchain_missing()))


@pytest.fixture(scope="module")
def port(tmp_path_factory):
    # Builds only what is missing or stale (the Makefile tracks dependencies).
    build = subprocess.run(
        ["make", "-s", "-C", str(ROOT), "sim", str(HEX.relative_to(ROOT))],
        capture_output=True, text=True, timeout=600,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    link = tmp_path_factory.mktemp("vrig") / "rig"
    proc = subprocess.Popen(
        [str(BMSIM), "--elf", str(ROOT / "build/firmware/blurmeter.elf"), "--pty", "--realtime",
         "--link", str(link)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        pty = None
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            if line.startswith("PTY "):
                pty = line.split()[1]
                break
        assert pty, "bmsim did not report its pty"
        assert link.resolve() == Path(pty)
        with serial.Serial(str(link), 115200, timeout=3) as s:
            yield s
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def read_line(s) -> str:
    raw = s.readline()
    assert raw.endswith(b"\r\n"), f"timed out or truncated: {raw!r}"
    return raw[:-2].decode("ascii")


def ask(s, request: str) -> str:
    """Sends a request and returns its reply, skipping telemetry, events and info lines."""
    s.write(request.encode("ascii") + b"\n")
    while True:
        line = read_line(s)
        if not line.startswith(("TEL,", "EVT,", "#")):
            return line


def test_banner_then_commands(port):
    banner = read_line(port)
    assert banner.startswith("#BLURMETER,") and f",PROTO,{PROTOCOL_VERSION}," in banner
    assert read_line(port).startswith("#RESET,")
    assert read_line(port) == "#LCD,OK"
    assert ask(port, "PING") == "OK,PING"
    assert ask(port, "SPEED,0.5") == "OK,SPEED,0.500"
    status = ask(port, "STATUS").split(",")
    assert status[:3] == ["OK", "STATUS", "0.500"]


def test_motor_turns_and_telemetry_keeps_simulated_time(port):
    # Judged on the rig's own (simulated) clock only: on a loaded machine the wall clock says
    # nothing reliable about a real-time throttle (lines queue in the pty and arrive in bursts).
    # bench/virtual_rig.py measures the simulated/wall ratio instead.
    measured = 0.0
    # At most ~20 s of polling. Without a motor record (the harness board has none) the speed
    # controller starts below the set speed and learns the rest (issue 14): 0.2 m/s in a few s.
    for _ in range(80):
        time.sleep(0.25)
        measured = float(ask(port, "STATUS").split(",")[3])
        if measured >= 0.2:
            break
    assert measured >= 0.2
    assert ask(port, "SET,tel_ms,100") == "OK,SET,tel_ms,100"
    stamps = []
    while len(stamps) < 8:
        line = read_line(port)
        if line.startswith("TEL,"):
            stamps.append(int(line.split(",")[1]))
    assert ask(port, "SET,tel_ms,0") == "OK,SET,tel_ms,0"
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    # One frame per 100 ms of rig time, in order, none lost or doubled.
    assert all(95 <= g <= 110 for g in gaps), gaps


def test_long_session_of_hundreds_of_lines(port):
    for i in range(300):
        if i % 2:
            assert ask(port, "PING") == "OK,PING"
        else:
            assert ask(port, f"DELAY,{i % 50}") == f"OK,DELAY,{i % 50}.000"
    assert ask(port, "SPEED,0") == "OK,SPEED,0.000"
