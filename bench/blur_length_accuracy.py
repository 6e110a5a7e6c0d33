"""Accuracy of blur-length (and the rival estimators) on simulated sweeps, seeds x settings.

Target (issue 9): blur-length's leave-one-image-out calibration RMSE, degree 2 on
0.0-1.0 m/s sweeps of 10 images per level labelled with the nominal level,
is at most 0.008 m/s, across several seeds and harsher simulator settings.
The rig's +-0.01 m/s speed jitter alone costs 0.0058 m/s.

Run ``python bench/blur_length_accuracy.py`` (all settings, seeds 1 2 3;
``--quick`` for 5 images per level, two settings, one seed). It prints a table
and writes ``--out`` (default runs/accuracy/accuracy.json), which
``blurmeter report`` turns into a page. Minutes of work: never a unit test.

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
    args = ap.parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
