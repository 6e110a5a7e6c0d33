#!/usr/bin/env python3
"""Benchmark: simulated rig frames (blurmeter.sim).

Targets: one 900x1600 frame, JPEG included, in <= 50 ms on one core; the demo's
110-frame dataset in a few seconds. Prints the per-frame time split into
rendering and JPEG encoding (medians of one run, so the split is meaningful on
a shared machine), the dataset time with 1 and 2 workers, and a PASS/FAIL line.

    .venv/bin/python bench/sim.py [--frames 40]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

TARGET_MS_PER_FRAME = 50.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=40, help="frames timed one by one (default 40)")
    args = ap.parse_args()

    import cv2

    from blurmeter.sim import encode_jpeg, parse_levels, render_frame, write_dataset

    cv2.setNumThreads(1)  # the target is for one core
    render_frame(0.5)     # builds the cached bare-paper frame
    render, jpeg = [], []
    for i in range(args.frames):
        v = (i % 11) / 10
        t0 = time.perf_counter()
        frame = render_frame(v, seed=i)
        t1 = time.perf_counter()
        encode_jpeg(frame.image, 92)
        t2 = time.perf_counter()
        render.append(t1 - t0)
        jpeg.append(t2 - t1)
    r_ms = statistics.median(render) * 1e3
    j_ms = statistics.median(jpeg) * 1e3
    total_ms = r_ms + j_ms
    print(f"render_frame: median {r_ms:6.1f} ms   encode_jpeg (q=92): median {j_ms:5.1f} ms   "
          f"frame total {total_ms:6.1f} ms  ({args.frames} frames, 0..1 m/s, one OpenCV thread)")

    levels = parse_levels("0:1:0.1")
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            t0 = time.perf_counter()
            write_dataset(Path(tmp) / f"w{workers}", levels, 10, seed=1, workers=workers)
            dt = time.perf_counter() - t0
            print(f"write_dataset 110 frames, workers={workers}: {dt:5.2f} s ({110 / dt:5.1f} frames/s, "
                  "JPEG and file writes included)")
    ok = total_ms <= TARGET_MS_PER_FRAME
    print(f"{'PASS' if ok else 'FAIL'}: {total_ms:.1f} ms per frame, JPEG included "
          f"(target <= {TARGET_MS_PER_FRAME:.0f} ms on one core)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
