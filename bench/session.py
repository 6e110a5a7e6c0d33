#!/usr/bin/env python3
"""Benchmark: what a calibration session costs the host, beyond the rig's physics.

1. ``sim://?speedup=max``: the simulated rig only advances while the host waits for it, so the
   host's own work per capture shows up undiluted. Prints the host time per capture, split into
   driver requests, camera render, marker location, analysis and commit (image fsync +
   SQLite transaction + manifest), and its ratio to the pipeline alone (``analyze`` on the
   same images).
2. ``sim://?speedup=1``: the rig runs in real time. The rig's physical minimum is the time it
   is busy: from each SPEED to the stable report, and from each ARM/FIRE to the trigger's return
   to IDLE (edge wait, delay, pulse, release). Whatever wall time remains is what the session
   adds (polling, rendering, analysis, commits, the calibration at the end). Target: <= 0.5 s
   per level.

    .venv/bin/python bench/session.py [--levels 0.4,0.7,1.0] [--per-level 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

TARGET_OVERHEAD_S_PER_LEVEL = 0.5


def _plan(levels: str, per_level: int):
    from blurmeter.session import parse_plan

    return parse_plan(f"name = \"bench\"\nlevels = [{levels}]\nper_level = {per_level}\n"
                      "[rig]\nfocus_ms = 100\nrelease_ms = 50\n")


def _timed(obj, name, bucket, key):
    fn = getattr(obj, name)

    def wrapper(*a, **kw):
        t = time.perf_counter()
        try:
            return fn(*a, **kw)
        finally:
            bucket[key] += time.perf_counter() - t

    setattr(obj, name, wrapper)


def host_cost(levels: str, per_level: int, tmp: Path) -> int:
    import blurmeter.pipeline as pipeline
    import blurmeter.session.runner as runner
    from blurmeter.camera import open_camera
    from blurmeter.imageio import read_image
    from blurmeter.rig import open_rig
    from blurmeter.session import Session

    plan = _plan(levels, per_level)
    spent = defaultdict(float)
    drv = open_rig("sim://?speedup=max&seed=1")
    cam = open_camera("sim", rig=drv)
    _timed(drv, "request", spent, "driver requests")
    _timed(cam, "capture", spent, "camera render")
    _timed(runner, "marker_offset_px", spent, "marker location")
    real_analyze = pipeline.analyze
    _timed(pipeline, "analyze", spent, "analysis")
    session = Session.create(plan, drv, cam, out=tmp / "max")
    _timed(session.store, "commit_capture", spent, "commit")
    t0 = time.perf_counter()
    try:
        session.run()
    finally:
        pipeline.analyze = real_analyze
        wall = time.perf_counter() - t0
        captures = session.store.captures()
        probes = len(session.store.table("delay_trials"))
        session.store.close()
        cam.close()
        drv.close()
    n = len(captures)
    shots = n + probes
    # The pipeline alone on the same images (decoded once, outside the timing).
    images = [read_image(session.folder / c["file"]) for c in captures]
    options = plan.pipeline_options()
    alone = []
    for img in images:
        t = time.perf_counter()
        real_analyze(img, options=options)
        alone.append(time.perf_counter() - t)
    pipe = statistics.median(alone)
    host = sum(spent.values())
    print(f"speedup=max: {n} captures + {probes} delay probes in {wall:.2f} s wall "
          f"(simulated rig physics included)")
    for key, value in spent.items():
        print(f"  {key:<16} {1000 * value / n:8.1f} ms per capture")
    print(f"  {'host total':<16} {1000 * host / n:8.1f} ms per capture ({1000 * host / shots:.1f} ms per shot)")
    print(f"  pipeline alone   {1000 * pipe:8.1f} ms per image (median)")
    print(f"  ratio host/pipeline: {host / n / pipe:.1f}x per capture")
    return 0


def realtime_overhead(levels: str, per_level: int, tmp: Path) -> int:
    from blurmeter.camera import open_camera
    from blurmeter.rig import StableEvent, TriggerEvent, open_rig
    from blurmeter.session import Session

    plan = _plan(levels, per_level)
    drv = open_rig("sim://?speedup=1&seed=1")
    cam = open_camera("sim", rig=drv)
    busy: list[list[float]] = []   # [start, end] wall intervals when the rig works physically
    state = {"speed_at": None, "shot_at": None}

    def on_msg(msg):
        now = time.monotonic()
        if isinstance(msg, StableEvent) and msg.stable and state["speed_at"] is not None:
            busy.append([state["speed_at"], now])
            state["speed_at"] = None
        if isinstance(msg, TriggerEvent) and msg.state == "IDLE" and state["shot_at"] is not None:
            busy.append([state["shot_at"], now])
            state["shot_at"] = None

    def stamp(name, key):
        fn = getattr(drv, name)

        def wrapper(*a, **kw):
            state[key] = time.monotonic()
            return fn(*a, **kw)

        setattr(drv, name, wrapper)

    stamp("set_speed", "speed_at")
    stamp("arm", "shot_at")
    stamp("fire", "shot_at")
    drv.subscribe(on_msg)
    session = Session.create(plan, drv, cam, out=tmp / "realtime")
    t0 = time.monotonic()
    try:
        session.run()
    finally:
        wall = time.monotonic() - t0
        n_levels = len(session.store.levels())
        session.store.close()
        cam.close()
        drv.close()
    physical = sum(b - a for a, b in busy)
    extra = wall - physical
    per_level = extra / n_levels
    print(f"speedup=1: {n_levels} levels in {wall:.1f} s wall; the rig was physically busy "
          f"{physical:.1f} s (spin-up/settle/hold and {len(busy) - n_levels} shots)")
    print(f"  session overhead {extra:.2f} s = {per_level:.3f} s per level "
          f"(target <= {TARGET_OVERHEAD_S_PER_LEVEL} s): "
          f"{'PASS' if per_level <= TARGET_OVERHEAD_S_PER_LEVEL else 'FAIL'}")
    return 0 if per_level <= TARGET_OVERHEAD_S_PER_LEVEL else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--levels", default="0.4, 0.7, 1.0", help="m/s, comma separated")
    ap.add_argument("--per-level", type=int, default=3)
    ap.add_argument("--skip-realtime", action="store_true", help="only the speedup=max part")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rc = host_cost(args.levels, args.per_level, Path(tmp))
        if not args.skip_realtime:
            print()
            rc |= realtime_overhead(args.levels, args.per_level, Path(tmp))
    return rc


if __name__ == "__main__":
    sys.exit(main())
