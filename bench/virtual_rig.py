#!/usr/bin/env python3
"""Benchmark: does the virtual rig (``make virtual-rig``) keep to real time?

Starts the real firmware in simavr with ``--pty --realtime``, asks for telemetry every 100 ms and
compares the rig's own clock (the TEL uptime) with the wall clock over the same span. Prints the
ratio simulated/wall: ~1.00 when the throttle holds; above 1 means the simulator runs ahead of
real time (the throttle is broken), below 1 that this machine cannot keep up. This used to be a
unit test; on a shared machine the wall clock is too noisy for a pass/fail there.

    .venv/bin/python bench/virtual_rig.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BMSIM = ROOT / "build" / "sim" / "bmsim"
ELF = ROOT / "build" / "firmware" / "blurmeter.elf"
AHEAD_LIMIT = 1.02  # the throttle may let the simulator run at most 2 % ahead


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="wall time measured (default 10)")
    args = ap.parse_args()

    import serial

    subprocess.run(["make", "-s", "-C", str(ROOT), "sim", "build/firmware/blurmeter.hex"], check=True)
    link = Path(tempfile.mkdtemp()) / "rig"
    proc = subprocess.Popen([str(BMSIM), "--elf", str(ELF), "--pty", "--realtime", "--link", str(link)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        while not proc.stdout.readline().startswith("PTY "):
            pass
        with serial.Serial(str(link), 115200, timeout=3) as s:
            deadline = time.monotonic() + 10
            while not s.readline().startswith(b"#LCD"):  # the boot lines end with the LCD probe
                if time.monotonic() > deadline:
                    raise SystemExit("bmsim: no boot lines from the firmware within 10 s")
            s.write(b"SET,tel_ms,100\n")
            first = last = None
            while True:
                raw = s.readline()
                if not raw:
                    raise SystemExit("bmsim: no telemetry within 3 s")
                line = raw.decode("ascii", "replace").strip()
                if not line.startswith("TEL,"):
                    continue
                stamp = (int(line.split(",")[1]) / 1000.0, time.monotonic())
                if first is None:
                    first = stamp
                last = stamp
                if last[1] - first[1] >= args.seconds:
                    break
            s.write(b"SET,tel_ms,0\n")
    finally:
        proc.terminate()
        proc.wait(timeout=5)
    sim_s, wall_s = last[0] - first[0], last[1] - first[1]
    ratio = sim_s / wall_s
    print(f"simulated {sim_s:.2f} s in {wall_s:.2f} s of wall time: ratio {ratio:.3f}")
    ok = ratio <= AHEAD_LIMIT
    print(f"{'PASS' if ok else 'FAIL'}: the virtual rig does not run ahead of real time "
          f"(ratio <= {AHEAD_LIMIT})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
