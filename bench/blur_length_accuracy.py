"""Accuracy of blur-length (and the rival estimators) on simulated sweeps, seeds x settings.

Target (issue 9): blur-length's leave-one-image-out calibration RMSE, degree 2 on
0.0-1.0 m/s sweeps of 10 images per level labelled with the nominal level,
is at most 0.008 m/s, across several seeds and harsher simulator settings.
The rig's +-0.01 m/s speed jitter alone costs 0.0058 m/s.

Run ``python bench/blur_length_accuracy.py`` (all settings, seeds 1 2 3;
``--quick`` for 5 images per level, two settings, one seed). It prints a table
and writes ``--out`` (default runs/accuracy/accuracy.json), which
``blurmeter report`` turns into a page. Minutes of work: never a unit test.

``--outside DIR [DIR ...]`` reads sets of the independent renderer
(``/work/shared/testkit/render_lab.py``: ``manifest.csv`` with the true
``blur_length_px``) instead of simulating, and prints per set blur-length's
RMS error against ``blur_length_px``, its refusals with their reasons, its
bias per level and the LOIO calibration RMSE (nominal level labels, degree 2,
0.0-1.0 m/s). Use seeds 1-99 while designing, seeds >= 100 for figures.

``--estimators`` takes registry names or specs with constructor parameters:
by default every estimator plus ``blur-length:flicker_hz=0`` (blur-length's
pure box kernel, without the flicker model), on the same images. The verdict
is blur-length's with its default settings, printed with the table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from blurmeter.estimators import EstimatorError, estimator_names
from blurmeter.evaluation import JITTER_FLOOR_MPS, SETTINGS, accuracy_study, estimator_from_spec
from blurmeter.evaluation.report_data import write_accuracy

TARGET_MPS = 0.008


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--estimators", nargs="+", default=estimator_names() + ["blur-length:flicker_hz=0"],
                    metavar="NAME[:KEY=VALUE,...]",
                    help=f"estimators ({', '.join(estimator_names())}), optionally with parameters")
    ap.add_argument("--per-level", type=int, default=10)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("runs/accuracy/accuracy.json"))
    ap.add_argument("--outside", type=Path, nargs="+", metavar="DIR",
                    help="testkit sets (manifest.csv + <v>/<n>.jpg) to measure instead of simulating")
    ap.add_argument("--per-image", action="store_true", help="with --outside: print every image's error")
    args = ap.parse_args(argv)
    if args.outside:
        return outside(args.outside, [s for s in args.estimators if s != "blur-length:flicker_hz=0"]
                       if args.estimators == ap.get_default("estimators") else args.estimators, args.per_image)
    for spec in args.estimators:
        try:
            estimator_from_spec(spec)
        except (EstimatorError, ValueError) as exc:
            ap.error(f"--estimators {spec}: {exc}")
    if args.quick:
        args.settings, args.seeds, args.per_level = ["default", "harsh"], [1], 5
    total = len(args.settings) * len(args.seeds) * 11 * args.per_level
    done = [0]
    t0 = time.monotonic()

    def tick():
        done[0] += 1
        if done[0] % 55 == 0 or done[0] == total:
            print(f"  {done[0]}/{total} frames, {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)

    rows = accuracy_study(args.settings, args.seeds, args.estimators, per_level=args.per_level, progress=tick)
    write_accuracy(args.out, rows, target_mps=TARGET_MPS, per_level=args.per_level)
    print(f"\nLOIO calibration RMSE (m/s), degree 2, 0.0-1.0 m/s, {args.per_level} images/level; "
          f"jitter floor {JITTER_FLOOR_MPS:.4f}, target {TARGET_MPS}")
    names = args.estimators
    width = max(12, *(len(n) for n in names))
    print(f"{'setting':14s} {'seed':>4s} " + " ".join(f"{n:>{width}s}" for n in names))
    worst = 0.0
    for s in args.settings:
        for seed in args.seeds:
            cells = {r["estimator"]: r for r in rows if r["setting"] == s and r["seed"] == seed}
            print(f"{s:14s} {seed:4d} " + " ".join(f"{cells[n]['cv_rmse_mps']:{width}.4f}" for n in names))
            if "blur-length" in cells:
                worst = max(worst, cells["blur-length"]["cv_rmse_mps"])
    if "blur-length" in names:
        verdict = "PASS" if worst <= TARGET_MPS else "FAIL"
        params = next(r["params"] for r in rows if r["estimator"] == "blur-length")
        print(f"\nblur-length ({', '.join(f'{k}={v:g}' if isinstance(v, float) else f'{k}={v}' for k, v in params.items())})")
        print(f"worst RMSE {worst:.4f} m/s vs target {TARGET_MPS}: {verdict}")
    print(f"wrote {args.out}")
    return 0


def outside(dirs, specs, per_image=False) -> int:
    """Measure testkit sets (the independent renderer's manifests) and print the figures."""
    import collections
    import csv

    import numpy as np

    from blurmeter.calibration import CalibrationError, fit_inverse
    from blurmeter.imageio import read_image

    if specs == estimator_names():
        specs = ["blur-length", "maq"]
    ests = {s: estimator_from_spec(s) for s in specs}
    for d in dirs:
        manifest = d / "manifest.csv"
        if not manifest.is_file():
            print(f"{d}: no manifest.csv", file=sys.stderr)
            return 2
        rows = list(csv.DictReader(manifest.open()))
        v = np.array([float(r["velocity"]) for r in rows])
        truth = np.array([float(r["blur_length_px"]) for r in rows])
        values = {s: np.full(len(rows), np.nan) for s in specs}
        reasons = {s: collections.Counter() for s in specs}
        seconds = {s: 0.0 for s in specs}
        for i, r in enumerate(rows):
            img = read_image(d / r["path"])
            for s, est in ests.items():
                t = time.perf_counter()
                res = est.measure(img)
                seconds[s] += time.perf_counter() - t
                values[s][i] = res.value
                if not res.measurable:
                    reasons[s][res.reason.split(" (")[0][:90]] += 1
                if per_image and est.unit == "px" and est.name != "maq":
                    print(f"  {r['path']:12s} truth {truth[i]:6.2f} value {res.value:7.2f} "
                          f"err {res.value - truth[i]:+6.2f}  {res.reason or ''}")
        print(f"\n{d} ({len(rows)} images)")
        # The renderer draws each image's exposure time (lab 1/62-1/58 s, harsh 1/66-1/55 s): the
        # true length itself, calibrated on the nominal levels, has this LOIO RMSE, a floor that
        # no estimator of the length can go below.
        try:
            print(f"  {'(true blur_length_px)':24s} LOIO RMSE {fit_inverse(v, truth, degree=2).cv_rmse:.4f} m/s "
                  f"(the exposure's and the speed's own scatter)")
        except CalibrationError:
            pass
        for s in specs:
            x = values[s]
            ok = np.isfinite(x)
            line = f"  {s:24s} refused {np.count_nonzero(~ok):3d}/{x.size}"
            try:
                fit = fit_inverse(v, x, degree=2, max_velocity=None)
                line += f"  LOIO RMSE {fit.cv_rmse:.4f} m/s"
                if per_image:
                    err_v = np.asarray(fit.cv_predicted) - np.asarray(fit.cv_true)
                    per = " ".join(f"{lv:.1f}:{np.sqrt(np.mean(err_v[np.asarray(fit.cv_true) == lv] ** 2)):.4f}"
                                   for lv in np.unique(fit.cv_true))
                    line += f"\n    LOIO RMSE per level (m/s) {per}"
            except CalibrationError as exc:
                line += f"  LOIO: {exc}"
            if ests[s].unit == "px" and ests[s].name != "maq" and ok.any():
                err = x[ok] - truth[ok]
                moving = truth[ok] > 0
                line += (f"  length err RMS {np.sqrt(np.mean(err ** 2)):.3f} px (moving {np.sqrt(np.mean(err[moving] ** 2)):.3f}, "
                         f"max {np.abs(err).max():.2f})")
            line += f"  {1e3 * seconds[s] / len(rows):.1f} ms/image"
            print(line)
            if ests[s].unit == "px" and ests[s].name != "maq" and ok.any():
                bias = " ".join(f"{lv:.1f}:{np.mean(x[ok & (v == lv)] - truth[ok & (v == lv)]):+.2f}"
                                for lv in np.unique(v) if (ok & (v == lv)).any())
                print(f"    bias per level (px) {bias}")
            for why, n in reasons[s].most_common(4):
                print(f"    {n:3d} x {why}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
