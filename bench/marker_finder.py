"""The marker finder on the outside renderer's frames: its error per profile, and the crop's clutter.

    nice .venv/bin/python bench/marker_finder.py /work/data/testkit/lab_s1 [more sets...]

Each set is a render_lab.py folder (manifest.csv with marker_x, marker_y, 0-based). Prints per
set: frames, frames found, the found centre's error against the truth (median, p95, max, px),
frames off by more than 3 px, the finder's time per frame and the part of it spent fitting
the smear's ramps in flickering light (with how many frames it moved), and the clutter (fraction of the fixed crop that is not the
marker's background: item 4's "marker alone") with how many frames it refuses.

    nice .venv/bin/python bench/marker_finder.py --auto-pair FIXED_SET JITTERED_SET

calibrates ``maq`` on FIXED_SET (unjittered) with the paper's fixed crop and on JITTERED_SET
(the same scenes shifted by up to ±20 px) with ``--crop-center auto``, as ``batch`` does
(measurability verdicts and all), and prints both calibrations' LOIO CV RMSE (0-1.0 and
0-0.7 m/s), refusals and the ratio auto / fixed (issue 15 item 5: within 10 %).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from blurmeter.imageio import read_image
    from blurmeter.pipeline import apply_crop, crop_box, resolve_options, to_grey
    from blurmeter.pipeline import marker
    from blurmeter.pipeline.marker import crop_clutter, locate_marker

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sets", nargs="*", type=Path)
    ap.add_argument("--auto-pair", nargs=2, type=Path, metavar=("FIXED_SET", "JITTERED_SET"))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--limit", type=int, default=0, help="at most this many frames per set")
    ap.add_argument("--max-clutter", type=float, default=0.02)
    ap.add_argument("--no-ramp-fit", action="store_true",
                    help="the finder without its flicker-aware centre (the half-contrast midpoint alone): "
                         "the figures and the cost of the finder before it")
    args = ap.parse_args(argv)
    # The share of the finder's time spent placing the centre along the motion in flickering
    # light (the ramp fit), timed in the same run as the whole finder.
    fit_time = [0.0, 0]
    flicker_centre = marker._flicker_centre

    def timed_flicker_centre(*a):
        t0 = time.perf_counter()
        out = flicker_centre(*a)
        fit_time[0] += time.perf_counter() - t0
        fit_time[1] += out is not a[1]
        return out

    marker._flicker_centre = timed_flicker_centre
    if args.no_ramp_fit:
        marker._flicker_centre = lambda image, found, white: found
    opts = resolve_options("reference")
    if args.auto_pair:
        return _auto_pair(*args.auto_pair, workers=args.workers)
    print(f"{'set':<28}{'frames':>7}{'found':>7}{'err med':>9}{'p95':>7}{'max':>7}{'>3px':>6}"
          f"{'clutter med':>12}{'refused':>9}{'ms/frame':>10}{'ramp fit ms':>12}{'fitted':>7}")
    for folder in args.sets:
        rows = list(csv.DictReader(open(folder / "manifest.csv")))
        if args.limit:
            rows = rows[:: max(1, len(rows) // args.limit)]
        errs, clutter, missing, t = [], [], 0, 0.0
        fit_ms = fitted = 0.0
        bad = []
        for r in rows:
            img = read_image(folder / r["path"])
            fit_time[:] = [0.0, 0]
            t0 = time.perf_counter()
            f = locate_marker(img)
            t += time.perf_counter() - t0
            fit_ms, fitted = fit_ms + 1000 * fit_time[0], fitted + fit_time[1]
            if f is None:
                missing += 1
                bad.append((r["path"], "none"))
                continue
            e = float(np.hypot(f.x - 1 - float(r["marker_x"]), f.y - 1 - float(r["marker_y"])))
            errs.append(e)
            if e > 3:
                bad.append((r["path"], f"{e:.1f}"))
            box = crop_box(img.shape[1], img.shape[0], opts)
            grey = to_grey(apply_crop(img, box))
            cf = locate_marker(grey)
            clutter.append(crop_clutter(grey, cf) if cf is not None else np.nan)
        e = np.array(errs) if errs else np.array([np.nan])
        c = np.array(clutter) if clutter else np.array([np.nan])
        refused = int(np.sum(~(c <= args.max_clutter)))
        print(f"{folder.name:<28}{len(rows):>7}{len(errs):>7}{np.median(e):>9.2f}{np.percentile(e, 95):>7.2f}"
              f"{e.max():>7.2f}{int(np.sum(e > 3)):>6}{np.nanmedian(c):>12.3f}{refused:>9}"
              f"{1000 * t / max(1, len(rows)):>10.1f}{fit_ms / max(1, len(rows)):>12.1f}{int(fitted):>7}")
        for p, why in bad[:8]:
            print(f"    off: {p} {why}", file=sys.stderr)
    return 0


def _calibration(folder: Path, options, workers: int):
    from blurmeter.batch import judge_records, run_batch
    from blurmeter.calibration import calibrate
    from blurmeter.datasets import load_dataset

    records = list(run_batch(load_dataset(folder).items, options, workers=workers))
    judge_records(records)
    v = [r.velocity for r in records]
    q = [r.reading if r.usable else float("nan") for r in records]
    report = calibrate(v, q, degree=2, max_velocity=0.7, valid=[r.valid_maq for r in records])
    refused = sum(1 for r in records if not r.usable)
    return report, refused, len(records)


def _auto_pair(fixed_set: Path, jittered_set: Path, workers: int) -> int:
    from blurmeter.pipeline import resolve_options

    rows = []
    for label, folder, opts in (("fixed crop, unjittered", fixed_set, resolve_options("reference")),
                                ("fixed crop, jittered", jittered_set, resolve_options("reference")),
                                ("auto crop (default), jittered", jittered_set,
                                 resolve_options("reference", crop_center="auto")),
                                ("auto crop_auto=trailing-end, jit.", jittered_set,
                                 resolve_options("reference", crop_center="auto", crop_auto="trailing-end"))):
        report, refused, n = _calibration(folder, opts, workers)
        rows.append((label, report.full.cv_rmse, report.restricted.cv_rmse, refused, n))
    print(f"{'maq calibration':<36}{'LOIO RMSE 0-1.0':>17}{'0-0.7':>9}{'refused':>10}")
    for label, full, restricted, refused, n in rows:
        print(f"{label:<36}{full:>15.4f}  {restricted:>9.4f}{refused:>6}/{n}")
    base = rows[0]
    for auto in rows[2:]:
        print(f"{auto[0]} / fixed (unjittered): {auto[1] / base[1]:.3f} (0-1.0), "
              f"{auto[2] / base[2]:.3f} (0-0.7); target <= 1.10")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
