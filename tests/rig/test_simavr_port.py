"""``simavr://`` as a pyserial port: options, clear errors, the process is stopped on close."""

from __future__ import annotations

import pytest
import serial

import blurmeter.rig  # noqa: F401  (registers the URL handlers)
import blurmeter.rig.simavr as simavr

from .conftest import simavr_available


def test_missing_toolchain_says_what_to_install(monkeypatch, tmp_path):
    monkeypatch.setattr(simavr, "toolchain_missing", lambda: "avr-gcc is not installed")
    monkeypatch.setattr(simavr, "_paths", lambda: simavr._Paths(
        tmp_path, tmp_path / "bmsim", tmp_path / "blurmeter.elf", tmp_path / "blurmeter.hex"))
    with pytest.raises(serial.SerialException, match="avr-gcc is not installed.*apt-get install gcc-avr"):
        serial.serial_for_url("simavr://")


@pytest.mark.parametrize("url, message", [
    ("simavr://?warp=9", "unknown simavr:// option 'warp'"),
    ("simavr://?vmax=fast", "not a number"),
    ("simavr://?stall=5", "only 'stall'"),
    ("simavr://?elf=/nonexistent.elf", "no firmware image"),
])
def test_bad_options(url, message):
    with pytest.raises(serial.SerialException, match=message):
        serial.serial_for_url(url)


def test_options_become_harness_parameters():
    args, elf = simavr._options("simavr://?stall&jitter_us=20&lcd=0")
    assert args == ["--set", "jam=1", "--set", "jitter_us=20", "--set", "lcd=0"]
    assert elf == simavr.ELF


def test_open_boots_the_firmware_and_close_stops_the_process():
    simavr_available()
    port = serial.serial_for_url("simavr://?lcd=0", timeout=3)
    proc = port._proc
    try:
        assert port.readline().startswith(b"#BLURMETER,")
        assert port.readline().startswith(b"#RESET,")
        assert port.readline() == b"#LCD,ABSENT\r\n"  # lcd=0 reached the harness
        assert port.readline() == b"#TUNE,NONE\r\n"  # the harness's EEPROM starts erased
        port.write(b"PING\n")
        assert port.readline() == b"OK,PING\r\n"
    finally:
        port.close()
    assert proc.poll() is not None


def test_driver_reconnects_when_the_virtual_rig_dies():
    simavr_available()
    from blurmeter.rig import LinkEvent, open_rig

    with open_rig("simavr://?lcd=0", settings={"tol": 0.02}, retry_s=0.3) as drv:
        seen = []
        drv.subscribe(seen.append)
        drv._ser._proc.kill()  # the pty vanishes, as a board's port does when unplugged
        assert drv.wait_until(lambda: any(isinstance(m, LinkEvent) and m.kind == "restored"
                                          for m in seen), 20)
        kinds = [m.kind for m in seen if isinstance(m, LinkEvent)]
        assert kinds.index("lost") < kinds.index("restored")
        assert drv.get("tol") == "0.020"  # pushed again to the freshly booted firmware
