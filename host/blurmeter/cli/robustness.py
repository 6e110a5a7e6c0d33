"""``blurmeter robustness DATASET``: noise, JPEG, lens, offset and flicker ladders for every estimator."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import CliError
from ._output import to_json
from ._pipeline_args import add_pipeline_arguments, options_from_args
from ._progress import Progress
from ._study_args import default_out, estimator_list, load_images

DESCRIPTION = """\
Perturb images of DATASET step by step and measure every step with each
estimator (docs/evaluation.md):

  noise    the paper's additive-noise ladder, sigma 0 ... 0.4 on the 0-1 scale
           of the inverted grey crop (method spec 4.4), R seeded repeats
  jpeg     re-encoding at JPEG quality 100 ... 10
  lens     Gaussian lens blur, sigma 0 ... 4 px
  offset   the marker moved -40 ... +40 px along the motion in the crop
  flicker  rolling-shutter light bands of depth 0 ... 0.3 (R repeats)

Reports per step the mean value, the mean absolute drift from the clean value
(in the estimator's unit and in m/s through a calibration on the clean images),
the failure rate and, for maq, the per-stage valid ratios; for the noise
ladder also the measured noise sigma, MSE, PSNR and SNR. The clean images' stage
statistics (spec 4.1) and CNR quality loss (spec 4.3) are included.

Writes DIR/robustness.json ('blurmeter report DIR' draws it).
"""


def register(subparsers) -> None:
    from ..evaluation import LADDERS

    p = subparsers.add_parser("robustness", help="noise/JPEG/lens/offset/flicker ladders for every estimator",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataset", type=Path, metavar="DATASET")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default: ./runs/robustness/<dataset name>)")
    p.add_argument("--estimators", default="all", metavar="NAMES",
                   help="comma list of estimators or 'all' (default all)")
    p.add_argument("--ladders", default=",".join(LADDERS), metavar="NAMES",
                   help=f"comma list of ladders (default {','.join(LADDERS)}), or none for only the "
                        "stage statistics and CNR of the chosen images")
    p.add_argument("--repeats", type=int, default=10, help="seeded repeats of the random ladders (default 10)")
    p.add_argument("--per-level", type=int, default=1, metavar="N",
                   help="images per velocity level (default 1, the paper's K = 11)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random ladders (default 0)")
    p.add_argument("--cnr", default="rgb:inverted", metavar="BEFORE:AFTER",
                   help="CNR stages for the quality loss: rgb, grey, inverted, zscore (default rgb:inverted)")
    p.add_argument("--json", action="store_true", help="print the study document on stdout")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    add_pipeline_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..evaluation import CNR_STAGES, LADDERS, quality_loss, robustness_study, stage_table, study_size
    from ..evaluation.report_data import write_study
    from ..pipeline import analyze

    options = options_from_args(args)
    estimators = estimator_list(args.estimators)
    ladders = [] if args.ladders.strip() == "none" else [t.strip() for t in args.ladders.split(",") if t.strip()]
    bad = [t for t in ladders if t not in LADDERS]
    if bad or (not ladders and args.ladders.strip() != "none"):
        raise CliError(f"unknown ladder(s) {', '.join(bad) or repr(args.ladders)}; choose from {', '.join(LADDERS)}")
    if args.repeats < 1 or args.per_level < 1:
        raise CliError("--repeats and --per-level must be at least 1")
    before, _, after = args.cnr.partition(":")
    if before not in CNR_STAGES or after not in CNR_STAGES:
        raise CliError(f"--cnr expects BEFORE:AFTER with stages from {', '.join(CNR_STAGES)}, got {args.cnr!r}")
    out = args.out if args.out is not None else default_out("robustness", args.dataset)
    images, problems = load_images(args.dataset, args.per_level, args.quiet)

    results = [analyze(im.image, options=options) for im in images]
    stages = stage_table([im.velocity for im in images], [r.stats for r in results])
    cnr_rows = [dict(quality_loss(im.image, before, after, options=options), path=im.path, velocity=im.velocity)
                for im in images]
    total = study_size(len(images), ladders, args.repeats)
    with Progress(total, "robustness", enabled=not args.quiet) as bar:
        study = robustness_study(images, estimators, ladders, repeats=args.repeats, seed=args.seed,
                                 options=options, progress=bar.advance)
    doc = {"dataset": str(args.dataset), "estimators": estimators, "seed": args.seed,
           "per_level": args.per_level, "problems": problems,
           "pipeline": {"preset": options.preset, "options": options.to_dict()},
           "stage_statistics": {"levels": [{"velocity_mps": v, "stages": [r.to_dict() for r in rows]}
                                           for v, rows in stages["levels"]],
                                "pooled": [r.to_dict() for r in stages["pooled"]]},
           "cnr": cnr_rows, **study,
           "units": {"drift": "estimator unit", "drift_mps": "m/s", "psnr_db": "dB", "snr_db": "dB",
                     "velocity": "m/s", "failure_rate": "fraction", "no_value_rate": "fraction",
                     "valid": "fraction of rows"}}
    path = write_study(Path(out) / "robustness.json", "robustness", doc)
    if args.json:
        print(to_json(doc, kind="robustness"))
    else:
        _print(study, estimators, path)
    return 1 if problems else 0


def _f(x, fmt="8.3f"):
    return "       -" if x is None or not math.isfinite(x) else format(x, fmt)


def _print(study: dict, estimators: list[str], path: Path) -> None:
    for ladder, block in study["ladders"].items():
        print(f"\n{ladder} ladder ({block['unit']}; {block['repeats']} repeat(s)): "
              f"mean drift in m/s / refused share (>=: saturated, a lower bound)")
        print(f"{'step':>8s} " + " ".join(f"{n:>20s}" for n in estimators))
        saturated = False
        for row in block["steps"]:
            cells = []
            for n in estimators:
                e = row["estimators"][n]
                mark = ">=" if e.get("clipped_rate") else "  "
                saturated |= mark != "  "
                cells.append(f"{mark}{_f(e['drift_mps'], '9.4f')} / {e['failure_rate']:5.0%}".rjust(20))
            print(f"{row['step']!s:>8s} " + " ".join(cells))
        if saturated:
            print("  >= saturated: some values left the clean images' span, their velocity is the "
                  "calibration's end, so the drift is at least this")
    print(f"\nwrote {path}", file=sys.stderr)
