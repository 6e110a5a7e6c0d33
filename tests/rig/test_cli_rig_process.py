"""``blurmeter rig`` as a process, as a shell script uses it: pipes, signals, a lost port.

Exit codes asserted here are the documented ones (docs/cli.md): 141 when the reader of stdout
goes away, 128 + the signal for SIGHUP/SIGINT/SIGTERM (after HALT went out, read from the wire
trace, and with no simavr child left behind), 1 when the port is lost and does not come back.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import BACKENDS, backend_url

BLURMETER = [sys.executable, "-m", "blurmeter"]


def _env() -> dict:
    return {**os.environ, "PYTHONUNBUFFERED": "1"}


@pytest.mark.parametrize("url", ["sim://?speedup=max&seed=1", "sim://?speedup=1&seed=1"],
                         ids=["speedup-max", "real-time"])
def test_monitor_into_head_ends_with_141_and_no_traceback(url):
    cmd = " ".join(BLURMETER) + f" rig --port '{url}' monitor --tel-ms 20 | head -2; " \
          "echo \"rc=${PIPESTATUS[0]}\""
    done = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=60,
                          env=_env())
    lines = done.stdout.splitlines()
    # two monitor lines (TEL, or simavr's #RESET/#LCD that follow its banner), then the status
    assert len(lines) == 3 and all(" s  board " in line for line in lines[:2])
    assert lines[2] == "rc=141"
    assert "Traceback" not in done.stderr and len(done.stderr) < 200, done.stderr[:500]


def _bmsim_with(marker: str) -> list[str]:
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmdline = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if "bmsim" in cmdline and marker in cmdline:
                found.append(d.name)
    return found


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("signame,code", [("SIGTERM", 143), ("SIGHUP", 129), ("SIGINT", 130)])
def test_a_signal_halts_the_motor_reaps_the_child_and_exits_128_plus_n(tmp_path, backend, signame,
                                                                        code):
    marker = str(4000 + os.getpid() % 1000 + code)  # a seed only this run's bmsim has
    url = backend_url(backend, seed=marker) if backend == "simavr" else \
        f"sim://?speedup=1&seed={marker}"
    trace = tmp_path / "wire.txt"
    proc = subprocess.Popen(BLURMETER + ["rig", "--port", url, "--set", "speed=0.3", "--trace",
                                         str(trace), "monitor"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env())
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60)
        assert ready and proc.stdout.readline(), "no telemetry from the monitor"
        if backend == "simavr":
            assert _bmsim_with(f"seed={marker}")
        proc.send_signal(getattr(signal, signame))
        rc = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    err = proc.stderr.read().decode()
    assert rc == code and "Traceback" not in err, err
    assert ("interrupted" if signame == "SIGINT" else f"terminated by {signame}") in err
    wire = trace.read_text().splitlines()
    assert "> HALT" in wire and wire[wire.index("> HALT") + 1:].count("< OK,HALT") == 1
    if backend == "simavr":
        deadline = time.monotonic() + 5
        while _bmsim_with(f"seed={marker}") and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _bmsim_with(f"seed={marker}")


def test_a_lost_port_is_loud_and_fails():
    base = BLURMETER + ["rig", "--port"]
    # back after 3 s: the monitor goes on, says so on stderr, exits 0
    done = subprocess.run(base + ["sim://?speedup=max&unplug_after=1&replug_after=3", "monitor",
                                  "--duration", "6"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "port lost at host" in done.stderr
    assert "port back at host" in done.stderr
    # never back: exit 1 at the end of --duration, and without --duration after --lost-timeout
    for extra in (["--duration", "5"], ["--lost-timeout", "2"]):
        done = subprocess.run(base + ["sim://?speedup=max&unplug_after=1&replug_after=1000",
                                      "monitor", *extra], capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 1 and "port lost at host" in done.stderr
        assert "has not come back" in done.stderr and "Traceback" not in done.stderr
