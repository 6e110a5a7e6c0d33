"""Speed of every estimator against the maq pipeline, on the same images, in one run.

Target (issue 9): blur-length costs at most 2x the maq pipeline per image.

Run ``python bench/estimators.py`` (``--quick`` for fewer rounds). Each
estimator reads whole simulated frames (crop and grey conversion included, as
in a batch) at six speeds. The machine is shared, so the time is measured in
rounds spread over the run; within a round every frame goes through every
estimator back to back (a burst of load hits all alike), and the ratio is
judged on the quietest round, the one with the least total time (every round's
figures are printed).
Numeric libraries and OpenCV are limited to one thread. Exit code 0 either way.

Two ratios are judged. The estimators' own ``measure`` is what each adds; but since `maq`'s
marker facts are computed only when read (docs/performance.md), ``maq``'s own call no longer
includes them, while every entry point (batch, the window, ``estimate``, sessions) measures
through :func:`blurmeter.measurement.measure`, which reads them for every estimator: the
``measure()`` rows are that call, what a user's image costs with each estimator.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402

cv2.setNumThreads(1)

from blurmeter.estimators import estimator_names, get_estimator  # noqa: E402
from blurmeter.measurement import measure  # noqa: E402
from blurmeter.pipeline import backend  # noqa: E402
from blurmeter.sim import DEFAULT_SCENE, render_frame  # noqa: E402

TARGET_RATIO = 2.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--repeat", type=int, default=5, help="passes over the images per round")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--strong-flicker", action="store_true",
                    help="frames under 85 %% flicker exposed for 1/55 s with a 20 ms rolling shutter, where "
                         "blur-length reads the flicker's periods off the smear (its costliest case)")
    args = ap.parse_args(argv)
    if args.quick:
        args.rounds, args.repeat = 3, 2
    scene = (DEFAULT_SCENE.replace(flicker_depth=0.85, exposure_s=1 / 55, rolling_shutter_line_s=20e-3 / 1600)
             if args.strong_flicker else DEFAULT_SCENE)
    frames = [render_frame(v, seed=i, scene=scene).image for i, v in enumerate((0.0, 0.2, 0.4, 0.6, 0.8, 1.0))]
    ests = {n: get_estimator(n) for n in estimator_names()}
    # The one call every entry point makes (value, verdict and the marker facts), for the pair
    # the target is about.
    calls = {n: e.measure for n, e in ests.items()}
    for n in ("maq", "blur-length"):
        calls[f"{n} (measure())"] = (lambda f, _e=ests[n]: measure(f, estimator=_e))
    for f in frames:
        for c in calls.values():
            c(f)
    rounds = {n: [] for n in calls}
    for r in range(args.rounds):
        spent = {n: 0.0 for n in calls}
        # Every frame goes through every estimator back to back, so a burst of load from the
        # other tenants hits all of them alike and the ratios stay fair.
        for _ in range(args.repeat):
            for f in frames:
                for n, c in calls.items():
                    t0 = time.perf_counter()
                    c(f)
                    spent[n] += time.perf_counter() - t0
        for n in calls:
            rounds[n].append(spent[n] / (args.repeat * len(frames)) * 1e3)
        time.sleep(0.2)
    print(f"pipeline backend: {backend()}; {len(frames)} frames x {args.repeat} per round, {args.rounds} rounds")
    print(f"{'estimator':24s} {'median ms':>10s} {'best ms':>8s} {'x maq (quietest)':>17s}   rounds (ms)")
    quiet = min(range(args.rounds), key=lambda i: sum(rounds[n][i] for n in rounds))
    for n, times in rounds.items():
        ratio = times[quiet] / rounds["maq"][quiet]
        print(f"{n:24s} {statistics.median(times):10.2f} {min(times):8.2f} {ratio:17.2f}   "
              + " ".join(f"{t:.2f}" for t in times))
    # The ratio within each round cancels most of the machine's drift; judge on the quietest one.
    print()
    for what, bl, mq in (("the estimators' own measure", "blur-length", "maq"),
                         ("through measure() (what an image costs)", "blur-length (measure())",
                          "maq (measure())")):
        ratios = [rounds[bl][i] / rounds[mq][i] for i in range(args.rounds)]
        best = ratios[quiet]
        verdict = "PASS" if best <= TARGET_RATIO else "FAIL"
        print(f"blur-length / maq per image, {what}: {best:.2f} in the quietest round (median over "
              f"rounds {statistics.median(ratios):.2f}); target <= {TARGET_RATIO}: {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
