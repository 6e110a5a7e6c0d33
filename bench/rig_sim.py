#!/usr/bin/env python3
"""Benchmark: how fast does ``sim://?speedup=max`` run, and what does a request cost?

Spins the simulated rig (the firmware's own bm_core under the plant model) up to each speed,
waits for stable, takes shots, and prints simulated seconds per wall second, plus the wall time
of one STATUS round trip through the driver. One run, figures measured in that run; the machine
is shared, so read ratios, not absolute numbers.

    .venv/bin/python bench/rig_sim.py [--shots 10] [--speeds 0.25,0.5,1.0]
"""

from __future__ import annotations

import argparse
import time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shots", type=int, default=10)
    ap.add_argument("--speeds", default="0.25,0.5,1.0")
    ap.add_argument("--tel-ms", type=int, default=100, help="telemetry period during the run")
    args = ap.parse_args()

    from blurmeter.rig import ShotEvent, open_rig

    t_build = time.perf_counter()
    drv = open_rig("sim://?speedup=max&seed=1", settings={"tel_ms": args.tel_ms})
    print(f"open (incl. loading or building the firmware library): {time.perf_counter() - t_build:.3f} s")
    shots: list = []
    drv.subscribe(lambda m: shots.append(m) if isinstance(m, ShotEvent) else None)
    try:
        for v in (float(x) for x in args.speeds.split(",")):
            w0, s0 = time.perf_counter(), drv.clock()
            drv.set_speed(v)
            drv.wait_stable(120)
            w1, s1 = time.perf_counter(), drv.clock()
            n0 = len(shots)
            drv.set_delay(15.0 / v)
            drv.arm(args.shots)
            drv.wait_until(lambda: len(shots) >= n0 + args.shots, 60 * args.shots)
            w2, s2 = time.perf_counter(), drv.clock()
            print(f"{v:.2f} m/s: settle {s1 - s0:6.2f} s rig in {w1 - w0:.3f} s wall "
                  f"({(s1 - s0) / (w1 - w0):6.0f}x); {args.shots} shots {s2 - s1:6.2f} s rig in "
                  f"{w2 - w1:.3f} s wall ({(s2 - s1) / max(w2 - w1, 1e-9):6.0f}x)")
        n = 200
        w0 = time.perf_counter()
        for _ in range(n):
            drv.status()
        print(f"STATUS round trip: {(time.perf_counter() - w0) / n * 1e3:.3f} ms wall")
    finally:
        drv.close()
    return _paced(20.0)


def _paced(speedup: float) -> int:
    """``sim://?speedup=N`` must never run ahead of N x the wall clock (it may lag when loaded)."""
    import serial

    import blurmeter.rig  # noqa: F401  (registers the sim:// URL handler)

    port = serial.serial_for_url(f"sim://?speedup={speedup:g}", timeout=0.5)
    try:
        clock = port.rig_clock
        t0, w0 = clock.now(), time.monotonic()
        while clock.now() - t0 < 2.0:
            port.read(4096)
        sim_s, wall_s = clock.now() - t0, time.monotonic() - w0
    finally:
        port.close()
    ratio = sim_s / wall_s
    ok = ratio <= speedup * 1.02
    print(f"speedup={speedup:g}: {sim_s:.2f} s rig in {wall_s:.2f} s wall = {ratio:.1f}x "
          f"-> {'PASS' if ok else 'FAIL'} (never ahead of {speedup:g}x)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
