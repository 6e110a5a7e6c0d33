"""The CNR quality loss (method spec §4.3) of every stage pair on image folders, against the paper's range.

The paper reports a 0.25–4.25 % loss from "before" to "after" preprocessing without saying which
images those are; docs/evaluation.md §3 names the stages. This prints, per folder (any dataset
layout ``blurmeter batch`` reads: a simulated sweep, the independent renderer's sets with their
manifest.csv), the loss of each pair: mean, min, max and how many images fall inside the
paper's range, plus how far the crop's colour is from grey (the channel spread, the only thing
``rgb`` adds over ``grey``)::

    python bench/cnr_loss.py /work/data/testkit/lab_s1 runs/sim/dataset [--per-level 2]

It is a check of a documented claim on images the project did not make, never a tuning run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from blurmeter.evaluation import quality_loss
from blurmeter.evaluation.cnr import stage_image
from blurmeter.evaluation._images import pick_images
from blurmeter.evaluation.report import PAPER_CNR_LOSS_PCT

PAIRS = (("rgb", "inverted"), ("rgb", "grey"), ("grey", "zscore"), ("rgb", "zscore"))


def _colour_spread(image) -> float:
    """Mean over the crop of the pixels' channel std (0 for a neutral grey crop), in grey levels."""
    crop = stage_image(image, "rgb")
    return float(np.mean(crop.std(axis=2))) if crop.shape[2] > 1 else 0.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--per-level", type=int, default=None, help="images per level (default all)")
    args = ap.parse_args(argv)
    lo, hi = PAPER_CNR_LOSS_PCT
    print(f"paper: {lo}-{hi} % loss\n")
    print(f"{'folder':<34s} {'pair':<16s} {'n':>4s} {'mean %':>8s} {'min %':>8s} {'max %':>8s} "
          f"{'in paper range':>15s} {'colour spread':>14s}")
    for folder in args.folders:
        try:
            images, _ = pick_images(folder, args.per_level)
        except (OSError, ValueError) as exc:
            print(f"{folder}: {exc}", file=sys.stderr)
            return 2
        spread = np.mean([_colour_spread(im.image) for im in images])
        for before, after in PAIRS:
            loss = np.array([quality_loss(im.image, before, after)["loss_pct"] for im in images])
            loss = loss[np.isfinite(loss)]
            inside = int(np.sum((loss >= lo) & (loss <= hi)))
            print(f"{str(folder)[-34:]:<34s} {before + ':' + after:<16s} {loss.size:4d} {loss.mean():8.3f} "
                  f"{loss.min():8.3f} {loss.max():8.3f} {f'{inside}/{loss.size}':>15s} {spread:14.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
