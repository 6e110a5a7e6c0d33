#!/usr/bin/env python3
"""Benchmark: `blurmeter batch` over 110 simulated 900x1600 JPEGs.

Target (issue 2): >= 60 images/s with 2 workers, JPEG decode included, for the
command as users run it (measurability verdicts and calibration.png included).
Prints the throughput with 1 and 2 workers, and with 2 workers and --no-figure
or --crop-center auto (the ratios are measured in the same run, so they are meaningful on a shared
machine) and a PASS/FAIL line.

    .venv/bin/python bench/batch.py [--keep DIR] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_IMAGES_PER_S = 60.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--keep", type=Path, default=None, help="write the dataset here and keep it")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per worker count (median reported)")
    args = ap.parse_args()

    from blurmeter.sim import write_dataset

    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp) / "dataset"
        if not (root / "manifest.csv").exists():
            t0 = time.perf_counter()
            write_dataset(root, [round(0.1 * i, 1) for i in range(11)], 10, seed=7, workers=2)
            print(f"simulated 110 frames in {time.perf_counter() - t0:.1f} s -> {root}")
        n = sum(1 for _ in root.rglob("*.jpg"))
        results = {}
        # Interleaved rounds: the machine's load drifts, and each round sees all three alike.
        times = {1: [], 2: [], "2 --no-figure": [], "2 --crop-center auto": []}
        for _ in range(args.repeat):
            for key in times:
                workers, *extra = str(key).split()
                out = Path(tmp) / f"out{workers}"
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "blurmeter.cli", "batch", str(root), "--workers",
                                workers, "--out", str(out), "--quiet", "--json", *extra],
                               check=True, stdout=subprocess.DEVNULL)
                times[key].append(time.perf_counter() - t0)
        for key, ts in times.items():
            results[key] = n / statistics.median(ts)
            print(f"workers={key}: {results[key]:6.1f} images/s "
                  f"(median of {args.repeat} runs of {n} images, process start-up included)")
    print(f"speed-up 2 vs 1 worker: {results[2] / results[1]:.2f}x; the figure costs "
          f"{statistics.median(times[2]) - statistics.median(times['2 --no-figure']):.2f} s per run; "
          f"--crop-center auto runs at {results['2 --crop-center auto'] / results[2]:.2f}x the fixed crop's rate")
    ok = results[2] >= TARGET_IMAGES_PER_S
    print(f"{'PASS' if ok else 'FAIL'}: batch with 2 workers {results[2]:.1f} images/s "
          f"(target >= {TARGET_IMAGES_PER_S:.0f})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
