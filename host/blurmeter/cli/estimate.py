"""``blurmeter estimate IMAGE... --model model.json``: velocity from motion blur."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import CliError
from ._common import add_measurability_arguments, fmt, measurability_from_args
from ._output import to_json
from ._pipeline_args import add_pipeline_arguments, overrides_from_args
from ._progress import Progress

DESCRIPTION = """\
Estimate the marker velocity of each image with a calibration model from
'blurmeter calibrate'. Every image is analysed with the pipeline settings
stored in the model; --preset/--option/--crop-* may only restate them (a
different setting is refused, because the calibration would not apply).

Prints, per image: velocity (m/s), 1-sigma uncertainty (m/s), whether the MAQ
lies inside the calibrated span, and the MAQ (px). An unreadable image is
reported and the others go on; the exit code is then 1.

An image without a marker to measure (too little contrast in the crop, a
MAQ validity unlike the training images', or a marker more than
--max-marker-offset px from where the training images had it in the crop)
gets no velocity: "not measurable" and the reason. A model written before the
offset check records no offsets: that check is then skipped, with a note.

The images are measured with the model's estimator and the parameters its
values were measured with (model "estimator": {name, unit, revision,
params}); --estimator NAME[:key=value,...] may only restate them (another
estimator or a differing parameter is refused, naming it). A model made with
another revision of its estimator than the installed one (a model without a
revision: revision 1) is refused: re-run batch and calibrate.

--json prints {"schema", "kind": "velocity-estimates", "model", "estimates":
[{path, maq_px, velocity_mps, uncertainty_mps, in_range, error, reason,
measurable, marker_contrast, valid_maq, marker_offset_px[, warning]}],
"marker_offset_reference_px": [min, max] or null, "estimator": the model's
estimator record, as measured with}. A "warning" says when
the image's format (JPEG, PNG, ...) differs from the one the model was trained
on: compression changes the MAQ.
See docs/calibration.md.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("estimate", help="estimate velocity from images with a calibration model",
                              description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("images", type=Path, nargs="+", metavar="IMAGE")
    p.add_argument("--model", type=Path, required=True, metavar="MODEL.json",
                   help="calibration model written by 'blurmeter calibrate'")
    p.add_argument("--estimator", default=None, metavar="NAME[:KEY=VALUE,...]",
                   help="blur estimator to measure with (default: the model's, with the parameters "
                        "it records); another estimator, or a parameter that differs from the "
                        "model's, is refused, since the model maps only values measured as its "
                        "own were to velocity")
    p.add_argument("--json", action="store_true", help="print the estimates as JSON on stdout")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    add_pipeline_arguments(p)
    add_measurability_arguments(p)
    p.set_defaults(func=run)


def _options_for(model, args):
    """The model's pipeline options, after checking any user overrides against them."""
    from ..calibration import ModelMismatchError
    from ..pipeline import PipelineOptions, resolve_options

    try:
        options = PipelineOptions.from_dict(model.pipeline["options"], strict=True)
    except (ValueError, TypeError) as exc:
        raise CliError(f"{args.model}: the model's pipeline options cannot be used: {exc}; "
                       "re-run 'blurmeter calibrate' to write a complete model") from None
    overrides = overrides_from_args(args)
    if args.preset is None and not overrides:
        return options
    try:
        if args.preset is not None:
            wanted = resolve_options(args.preset, **overrides)
        else:
            wanted = options.replace(**overrides)
    except (ValueError, TypeError) as exc:
        raise CliError(str(exc)) from None
    try:
        model.check_compatible(wanted)
    except ModelMismatchError as exc:
        raise CliError(str(exc)) from None
    return wanted


def _check_spec(model, args) -> None:
    """A ``--estimator`` spec may only restate the model's estimator and its parameters."""
    from ..calibration import EstimatorMismatchError
    from ..estimators import EstimatorError, parse_estimator_spec, stated_params

    try:
        name, params = parse_estimator_spec(args.estimator)
        model.check_estimator(name)
        model.check_estimator_params(stated_params(name, params) if params else {})
    except EstimatorMismatchError as exc:
        raise CliError(f"{args.model}: {exc}") from None
    except EstimatorError as exc:  # a malformed spec or a parameter the estimator does not take
        raise CliError(f"--estimator {args.estimator}: {exc}") from None


def run(args: argparse.Namespace) -> int:
    from ..calibration import CalibrationModel, ModelError
    from ..imageio import ImageReadError, read_image

    try:
        model = CalibrationModel.load(args.model)
    except ModelError as exc:
        raise CliError(str(exc)) from None
    options = _options_for(model, args)
    est_name = model.estimator["name"]
    if args.estimator is not None:
        _check_spec(model, args)
    from ..estimators import EstimatorError, get_estimator
    from ..measurement import estimate_with_model, estimator_class, measure

    try:
        estimator = get_estimator(est_name, options, **({} if estimator_class(est_name).pipeline_value
                                                        else model.estimator["params"]))
    except (EstimatorError, ValueError) as exc:
        raise CliError(f"{args.model}: the model's estimator cannot be used: {exc}") from None
    measurability = measurability_from_args(args)
    offsets = model.offset_span()
    if (estimator.position_sensitive and model.offset_trend() is None
            and math.isfinite(measurability.max_marker_offset_px)):
        what = ("records no marker offsets (written before the offset check): where the marker "
                "sits in the crop is not checked, only that the marker finder finds one"
                if offsets is None else
                "records the marker offsets of all speeds pooled, not per speed (written before "
                "the per-speed check): a marker shifted by the smear's length may pass")
        print(f"blurmeter: note: {args.model} {what}; re-run 'blurmeter batch' and "
              "'blurmeter calibrate' to record them", file=sys.stderr)
    from ..imageio import image_format

    trained_on = model.training.get("image_format")
    rows = []
    with Progress(len(args.images), "estimate", enabled=not args.quiet and len(args.images) > 1) as bar:
        for path in args.images:
            row = {"path": str(path), "maq_px": math.nan, "velocity_mps": math.nan,
                   "uncertainty_mps": math.nan, "in_range": False, "error": None, "reason": None,
                   "measurable": False, "marker_contrast": math.nan, "valid_maq": math.nan,
                   "marker_offset_px": math.nan, "marker_clutter": math.nan,
                   "marker_offset_reference_px": None,
                   "estimator": est_name, "value": math.nan, "unit": model.estimator["unit"]}
            try:
                image = read_image(path)
            except ImageReadError as exc:
                row["error"] = exc.reason
            else:
                m = measure(image, options, estimator, measurability=measurability, model=model)
                if m.error:
                    row["error"] = m.error
                else:
                    facts = m.facts
                    row.update(value=m.value, valid_maq=m.valid["maq"],
                               maq_px=m.maq if estimator.pipeline_value else math.nan,
                               marker_offset_px=facts.marker_offset_px,
                               marker_clutter=facts.marker_clutter,
                               marker_contrast=facts.marker.ratio if facts.marker else math.nan)
                    judged = estimate_with_model(m, model, measurability)
                    row.update(measurable=judged.measurable, reason=judged.reason,
                               marker_offset_reference_px=(list(judged.offset_reference_px)
                                                           if judged.offset_reference_px else None))
                    if judged.estimate is not None:
                        est = judged.estimate
                        row.update(velocity_mps=est.velocity_mps, uncertainty_mps=est.uncertainty_mps,
                                   in_range=est.in_range)
            fmt_here = image_format(path)
            if trained_on not in (None, "mixed") and fmt_here not in (None, trained_on):
                # Compression changes the MAQ: PNG gave ~1.45 px more than JPEG (~0.045 m/s).
                row["warning"] = (f"the model was trained on {trained_on} images, this is {fmt_here}: "
                                  "compression changes the MAQ (PNG vs JPEG ~1.45 px, ~0.045 m/s)")
            rows.append(row)
            bar.advance(failed=row["error"] is not None)

    failed = [r for r in rows if r["error"]]
    if args.json:
        print(to_json({"model": str(args.model),
                       "units": {"maq_px": "px", "velocity_mps": "m/s", "uncertainty_mps": "m/s (1 sigma)",
                                 "marker_offset_px": "px from the crop centre (+: right)",
                                 "value": model.estimator["unit"]},
                       "marker_offset_reference_px": list(offsets) if offsets else None,
                       "estimator": model.estimator,
                       "estimates": rows}, kind="velocity-estimates"))
    else:
        _print_table(rows, model)
    for r in failed:
        print(f"blurmeter: warning: {r['path']}: {r['error']}", file=sys.stderr)
    for r in rows:
        if r.get("warning"):
            print(f"blurmeter: warning: {r['path']}: {r['warning']}", file=sys.stderr)
    return 1 if failed else 0


def _print_table(rows, model) -> None:
    lo, hi = model.maq_range_px
    width = max([len(r["path"]) for r in rows] + [5])
    from ..measurement import estimator_class

    name = "MAQ" if estimator_class(model.estimator["name"]).pipeline_value else model.estimator["name"]
    unit = model.estimator["unit"]
    print(f"{'image':<{width}}  v [m/s]   +-1s [m/s]  in range  {name + ' [' + unit + ']':>8}   "
          f"(calibrated {name} span {lo:.2f}-{hi:.2f} {unit})")
    for r in rows:
        if r["error"]:
            print(f"{r['path']:<{width}}  error: {r['error']}")
            continue
        if not math.isfinite(r["velocity_mps"]):
            print(f"{r['path']:<{width}}        -            -        no  {fmt(r['value'], '.2f', 8)}"
                  f"   {r['reason']}")
            continue
        flag = "yes" if r["in_range"] else "NO"
        note = "" if r["in_range"] else f"   extrapolated: {name} outside the calibrated span"
        if not math.isfinite(r["uncertainty_mps"]):
            note += f"   {r['reason']}"
        print(f"{r['path']:<{width}}  {r['velocity_mps']:7.4f}   {fmt(r['uncertainty_mps'], '.4f', 10)}  "
              f"{flag:>8}  {r['value']:8.2f}{note}")
