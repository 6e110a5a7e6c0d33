"""The virtual rig (bmsim --pty) behaves like a board on a USB port: every open of the port resets
the AVR, as an Uno's DTR line does, so host drivers meet the reset they will meet on hardware
(settings lost, a fresh banner to wait for); --no-reset-on-open keeps it running instead.

The harness runs free (no --realtime) and the test judges only what the port delivers: the
timeouts below bound a failure, they measure nothing.
"""

from __future__ import annotations

import subprocess

import pytest
import serial

import simrig
from simrig import BMSIM, ELF

pytestmark = pytest.mark.skipif(
    simrig.available() is not None and not simrig.require_built(),
    reason=str(simrig.available()),
)


def start(tmp_path, *flags: str):
    link = tmp_path / "rig"
    proc = subprocess.Popen([str(BMSIM), "--elf", str(ELF), "--pty", "--link", str(link), *flags],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    for _ in range(20):  # simavr prints a line or two of its own first
        line = proc.stdout.readline()
        if line.startswith("PTY ") or not line:
            break
    assert line.startswith("PTY "), line
    return proc, str(link)


def lines_until(port, prefix: str, limit: int = 10) -> list[str]:
    got = []
    for _ in range(limit):
        raw = port.readline()
        assert raw.endswith(b"\r\n"), f"timed out after {got}: {raw!r}"
        got.append(raw.decode("ascii").strip())
        if got[-1].startswith(prefix):
            return got
    raise AssertionError(f"no {prefix!r} line in {got}")


def ask(port, request: str) -> str:
    port.write(request.encode("ascii") + b"\n")
    for _ in range(20):
        line = port.readline().decode("ascii").strip()
        if line and not line.startswith(("TEL,", "EVT,", "#")):
            return line
    raise AssertionError(f"no reply to {request!r}")


@pytest.mark.parametrize("reset_on_open", [True, False], ids=["default", "no-reset-on-open"])
def test_opening_the_port_resets_the_board_like_dtr(tmp_path, reset_on_open):
    proc, link = start(tmp_path, *([] if reset_on_open else ["--no-reset-on-open"]))
    try:
        with serial.Serial(link, 115200, timeout=5) as port:
            assert lines_until(port, "#LCD,")[0].startswith("#BLURMETER,")
            assert ask(port, "SET,delay_ms,12.5") == "OK,SET,delay_ms,12.500"
        with serial.Serial(link, 115200, timeout=5) as port:
            if reset_on_open:
                # A fresh boot: the banner first, and the settings are the defaults again.
                assert lines_until(port, "#LCD,")[0].startswith("#BLURMETER,")
                assert ask(port, "GET,delay_ms") == "OK,GET,delay_ms,0.000"
            else:
                assert ask(port, "GET,delay_ms") == "OK,GET,delay_ms,12.500"
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
