"""``blurmeter sensitivity DATASET``: the pipeline's parameters perturbed one at a time and in pairs."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import CliError
from ._output import to_json
from ._pipeline_args import add_pipeline_arguments, options_from_args
from ._progress import Progress
from ._study_args import default_out, float_list, load_images

DESCRIPTION = """\
Re-analyse DATASET with each pipeline parameter scaled by each factor (one at
a time) and with selected pairs scaled together (paper 5.4):

  rho = prominence_alpha, alpha = ema_alpha, tau = rope_tau, theta = theta,
  w_s = slow_window, w_f = fast_window

and report for every variant the per-stage valid ratios, the MAQ dispersion
(mean per-level sd and CV of the image MAQs) and the restricted-range
calibration (v <= 0.7 m/s, degree 2): RMSE on the level means and LOIO CV-MAE.
A value outside a parameter's range (e.g. tau above 1) is listed as skipped.

Writes DIR/sensitivity.json ('blurmeter report DIR' draws it).
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("sensitivity", help="perturb the pipeline's parameters, report validity and errors",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataset", type=Path, metavar="DATASET")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default: ./runs/sensitivity/<dataset name>)")
    p.add_argument("--factors", default="0.5,0.75,0.9,1.1,1.25,1.5", metavar="F,F,...",
                   help="scale factors of the one-at-a-time changes (default 0.5,0.75,0.9,1.1,1.25,1.5)")
    p.add_argument("--pairs", default="alpha:tau,w_s:w_f,rho:theta", metavar="A:B,...",
                   help="parameter pairs scaled together by 0.75 and 1.25 ('none' for no pairs)")
    p.add_argument("--per-level", type=int, default=None, metavar="N",
                   help="images per velocity level (default: all)")
    p.add_argument("--json", action="store_true", help="print the study document on stdout")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    add_pipeline_arguments(p)
    p.set_defaults(func=run)


def _pairs(text: str, names) -> list[tuple[str, str]]:
    if text.strip() in ("", "none"):
        return []
    pairs = []
    for token in text.split(","):
        a, _, b = token.strip().partition(":")
        if a not in names or b not in names or a == b:
            raise CliError(f"--pairs expects A:B with two different names from {', '.join(names)}, got {token!r}")
        pairs.append((a, b))
    return pairs


def run(args: argparse.Namespace) -> int:
    from ..evaluation import PARAMETERS, sensitivity_study, variants
    from ..evaluation.report_data import write_study

    options = options_from_args(args)
    factors = float_list(args.factors, "--factors")
    if any(f <= 0 or not math.isfinite(f) for f in factors):
        raise CliError("--factors must be positive numbers")
    pairs = _pairs(args.pairs, list(PARAMETERS))
    if args.per_level is not None and args.per_level < 1:
        raise CliError("--per-level must be at least 1")
    out = args.out if args.out is not None else default_out("sensitivity", args.dataset)
    images, problems = load_images(args.dataset, args.per_level, args.quiet)
    total = len(variants(options, factors, pairs)) * len(images)
    with Progress(total, "sensitivity", enabled=not args.quiet) as bar:
        study = sensitivity_study(images, options=options, factors=factors, pairs=pairs, progress=bar.advance)
    doc = {"dataset": str(args.dataset), "problems": problems,
           "pipeline": {"preset": options.preset, "options": options.to_dict()}, **study,
           "units": {"maq_sd_px": "px", "calibration_rmse_mps": "m/s", "calibration_cv_mae_mps": "m/s",
                     "valid": "fraction of rows"}}
    path = write_study(Path(out) / "sensitivity.json", "sensitivity", doc)
    if args.json:
        print(to_json(doc, kind="sensitivity"))
    else:
        _print(study, path)
    return 1 if problems else 0


def _f(x, fmt):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _print(study: dict, path: Path) -> None:
    print(f"{'variant':28s} {'valid MAPE':>10s} {'ROPE':>6s} {'MAQ':>6s} {'MAQ sd px':>10s} "
          f"{'RMSE m/s':>9s} {'CV-MAE':>8s}")
    for row in study["variants"]:
        if "skipped" in row:
            print(f"{row['label']:28s} skipped: {row['skipped']}")
            continue
        v = row["valid"]
        print(f"{row['label']:28s} {v['mape']:10.3f} {v['rope']:6.3f} {v['maq']:6.3f} "
              f"{_f(row['maq_sd_px'], '10.2f'):>10s} {_f(row['calibration_rmse_mps'], '9.4f'):>9s} "
              f"{_f(row['calibration_cv_mae_mps'], '8.4f'):>8s}")
    print(f"\nwrote {path}", file=sys.stderr)
