"""``blurmeter batch DATASET``: analyse a dataset and print the calibration table."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from . import CliError
from ._common import (add_fit_arguments, add_measurability_arguments, add_velocity_argument,
                      add_workers_argument, check_fit_arguments, exactly_determined_warning, fit_table,
                      fmt, measurability_from_args, plural, range_name, velocity_line, workers_from_args)
from ._output import to_json
from ._pipeline_args import add_pipeline_arguments, options_from_args
from ._progress import Progress
from ._study_args import add_estimator_argument, estimators_from_args

DESCRIPTION = """\
Analyse every image of a dataset with the MAPE-ROPE-MAQ pipeline, then fit the
MAQ -> velocity calibration on the level means.

DATASET is a speed-folder tree (<root>/<v>/*.jpg), a folder of velocity-named
files (<set>/<v>.jpg) or a manifest.csv (columns path,velocity).

Writes DIR/results.csv (one row per image: path,velocity,maq,valid_mape,
valid_rope,valid_maq,error,reason,marker_contrast,measurable,marker_offset_px,
value,estimator),
DIR/summary.json (levels and calibration), DIR/pipeline.json (the preset and
options used, read by 'blurmeter calibrate') and DIR/calibration.png (the
calibration figure). Unreadable images are reported in the error column; the
batch goes on. Images without a MAQ or not measurable (no marker in the crop, a
MAQ validity unlike the batch's, or a marker more than --max-marker-offset px
from where the batch's images at its velocity have it in the crop) are left out
of the level means and the fits and listed with the reason. DIR must be new,
empty or an earlier batch output (--force
writes into another folder). Units: velocity m/s, maq px, valid ratios 0-1.

--estimator NAME[:key=value,...] measures with another estimator and its own
parameters, e.g. blur-length:exposure_s=0.01,flicker_hz=120 (docs/estimators.md):
the reading goes into the value column (for maq it equals maq), its verdict
into measurable/reason, and the calibration is fitted on it. summary.json
records the estimator as measured: 'estimator': {name, unit, revision, params},
which 'blurmeter calibrate' puts into the model. --estimator all measures
every image with every estimator, each with its defaults (each file read
once), and writes DIR/results-<name>.csv and calibration-<name>.png per
estimator and one summary.json: the maq summary plus 'estimators': {name:
summary}.

A manifest.csv column reference_velocity, actual_velocity or measured_velocity
(the first found; m/s) is each image's measured reference speed, with
reference_uncertainty (m/s, 1 sigma) if given: the calibration is fitted on it
(summary.json velocity_source "reference"). Without one, or with --velocity
nominal, it is fitted on the nominal velocity (docs/reference.md).
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("batch", help="analyse a dataset and fit the calibration",
                              description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataset", type=Path, metavar="DATASET")
    add_workers_argument(p)
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default: ./runs/batch/<dataset name>)")
    add_fit_arguments(p)
    add_velocity_argument(p)
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty --out folder that is not an earlier batch output")
    add_estimator_argument(p)
    p.add_argument("--no-figure", action="store_true", help="do not draw calibration.png")
    p.add_argument("--json", action="store_true", help="print summary.json on stdout")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    add_pipeline_arguments(p)
    add_measurability_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..batch import BatchTiming, run_batch, run_batch_multi, write_batch, write_batch_all
    from ..datasets import DatasetError, load_dataset
    from . import command_started

    timing = BatchTiming(started=command_started())

    options = options_from_args(args)
    specs = estimators_from_args(args, options=options)
    estimators = [name for name, _ in specs]
    params = dict(specs)
    check_fit_arguments(args)
    measurability = measurability_from_args(args)
    workers = workers_from_args(args)
    try:
        dataset = load_dataset(args.dataset)
    except (DatasetError, FileNotFoundError, ValueError) as exc:
        raise CliError(str(exc)) from None
    for path, reason in dataset.problems[:LISTED]:
        print(f"blurmeter: warning: {path}: {reason}", file=sys.stderr)
    if len(dataset.problems) > LISTED:
        print(f"blurmeter: warning: ... and {len(dataset.problems) - LISTED} more dataset entries "
              "skipped (listed under 'skipped' in summary.json)", file=sys.stderr)
    if args.velocity == "reference":
        from ..batch import item_reference

        missing = sum(1 for item in dataset.items if not math.isfinite(item_reference(item)[0]))
        if missing:
            raise CliError(f"--velocity reference: {missing} of {len(dataset.items)} images of "
                           f"{args.dataset} have no measured reference velocity (a manifest.csv column "
                           "reference_velocity, actual_velocity or measured_velocity); drop --velocity "
                           "or use --velocity nominal")
    out = args.out if args.out is not None else Path("runs") / "batch" / _name(args.dataset)
    _check_out(out, args.force)

    collected = []
    with Progress(len(dataset.items), "batch", enabled=not args.quiet) as bar:
        def on_record(record):
            bar.advance(failed=not record.ok)
            collected.append(record)

        def on_item(records):
            bar.advance(failed=not records[0].ok)
            collected.extend(records)

        try:
            if len(estimators) == 1:
                summary = write_batch(
                    run_batch(dataset.items, options, workers=workers, estimator=specs[0], timing=timing), out,
                    options=options, degree=args.degree, max_velocity=args.max_velocity, estimator_params=params,
                    on_record=on_record, skipped=dataset.problems, measurability=measurability,
                    figure=not args.no_figure, velocity=args.velocity, timing=timing)
            else:
                summary = write_batch_all(
                    run_batch_multi(dataset.items, options, workers=workers, estimators=specs, timing=timing),
                    out, options=options, degree=args.degree, max_velocity=args.max_velocity,
                    estimator_params=params, on_item=on_item, skipped=dataset.problems,
                    measurability=measurability, figure=not args.no_figure, velocity=args.velocity,
                    timing=timing)
        except OSError as exc:
            raise CliError(f"cannot write the batch output in {out}: {exc.strerror or exc}"
                           f"{' (' + exc.filename + ')' if getattr(exc, 'filename', None) else ''}; "
                           "the rows written so far are in results.csv") from None
    elapsed = time.monotonic() - timing.started
    summary_for_print = dict(summary)
    summary_for_print["elapsed_s"] = round(elapsed, 3)
    summary_for_print["timing"] = {k: round(v, 3) for k, v in timing.to_dict().items()}
    summary_for_print["out"] = str(out)
    summary_for_print["files"] = [str(out / name) for name in written_files(out)]

    if args.json:
        print(to_json(summary_for_print, kind="batch-summary"))
    else:
        for name, part in (summary.get("estimators") or {summary["estimator"]["name"]: summary}).items():
            _print_table(part, dataset, out, _rate_text(elapsed, timing))
            print()
        print(f"Wrote {', '.join(written_files(out))} in {out}")
    if summary.get("figure_error"):
        print(f"blurmeter: warning: {summary['figure_error']}", file=sys.stderr)
    for name, part in (summary.get("estimators") or {"": summary}).items():
        calibration = part.get("calibration") or {}
        for key in ("restricted", "full"):
            fit = calibration.get(key)
            what = f"the {range_name(fit)} fit" + (f" of {name}" if name else "") if fit else ""
            warning = fit and exactly_determined_warning(fit["n_levels"], fit["degree"], what)
            if warning:
                print(warning, file=sys.stderr)
    for r in collected:
        r.path = r.path if len(estimators) == 1 else f"{r.path} [{r.estimator}]"
    # The pipeline gives a NaN MAQ with its reason; another estimator's NaN is its not-measurable verdict.
    from ..measurement import estimator_class

    def verdict(r):
        return r.measurable is False and (math.isfinite(r.reading)
                                          or not estimator_class(r.estimator).pipeline_value)

    _print_listed([r for r in collected if r.ok and not math.isfinite(r.reading) and not verdict(r)],
                  "no MAQ" if estimators == ["maq"] else "no value")
    _print_listed([r for r in collected if r.ok and verdict(r)], "not measurable")
    _print_listed([r for r in collected if not r.ok and r.estimator == estimators[0]], "error")
    return 0 if summary["failed"] == 0 else 1


#: Files that mark a folder as an earlier ``blurmeter batch`` output (safe to overwrite).
BATCH_FILES = ("results.csv", "summary.json", "pipeline.json")


def written_files(out: Path) -> list[str]:
    """The batch output files present in ``out``, in a fixed order."""
    extra = sorted(p.name for p in out.glob("results-*.csv")) + sorted(p.name for p in out.glob("calibration-*.png"))
    return [name for name in BATCH_FILES + ("calibration.png",) if (out / name).is_file()] + extra


def _check_out(out: Path, force: bool) -> None:
    """Refuse an output path that cannot be a folder, or a foreign non-empty folder."""
    for parent in [out, *out.parents]:
        if parent.exists() and not parent.is_dir():
            what = "is a file" if parent == out else f"lies under {parent}, which is a file"
            raise CliError(f"--out {out} {what}; give a folder (new, empty or an earlier batch output)")
    if out.is_dir() and not force:
        try:
            entries = [p.name for p in out.iterdir()]
        except OSError as exc:
            raise CliError(f"--out {out}: cannot list the folder: {exc.strerror or exc}") from None
        if entries and not any(name in entries for name in BATCH_FILES):
            raise CliError(f"refusing to write into {out}: the folder is not empty and is not an "
                           f"earlier batch output (no {', '.join(BATCH_FILES)}); choose another "
                           "--out or add --force")


def _name(path: Path) -> str:
    path = Path(path)
    return (path.parent.name if path.suffix.lower() == ".csv" else path.name) or "dataset"


def _rate_text(elapsed: float, timing) -> str:
    """``in T s (R images/s of analysis; start-up X s, figure Y s)``: the rate is the analysis's
    own (reading and measuring), apart from the fixed costs a small batch is dominated by."""
    t = timing.to_dict()

    def s(x):
        return f"{x:.1f} s" if math.isfinite(x) else "-"

    figure = f", figure {s(t['figure_s'])}" if math.isfinite(t["figure_s"]) else ""
    rate = f"{t['images_per_s']:.1f} images/s of analysis" if math.isfinite(t["images_per_s"]) else "no analysis"
    return f"in {elapsed:.1f} s ({rate}; start-up {s(t['startup_s'])}{figure})"


def _print_table(summary: dict, dataset, out: Path, took: str) -> None:
    """The batch table; ``took`` says how long the analysis took (:func:`_rate_text`)."""
    n = summary["images"]
    est = summary.get("estimator") or {"name": "maq", "unit": "px"}
    from ..measurement import estimator_class

    own = estimator_class(est["name"]).pipeline_value
    label = "MAQ" if own else est["name"]
    unit = est["unit"]
    if not own:
        print(f"Estimator {est['name']} ({unit}){_non_defaults(est)}")
    print(f"Dataset  {dataset.root} ({dataset.layout}, {plural(n, 'image')})")
    print(f"Analysed {plural(n, 'image')}, {summary['failed']} failed, {summary['no_maq']} without {label}, "
          f"{summary['not_measurable']} not measurable, {took} -> {out}")
    if summary["failed"] or summary["no_maq"] or summary["not_measurable"]:
        print("(left out of the level means and the fits; listed on stderr and under 'excluded' "
              "in summary.json)")
    print()
    head = f"{label} mean [{unit}]"
    ref = summary.get("velocity_source") == "reference"
    # With a reference, v is the level's mean measured speed and "level" its nominal label.
    level = " level [m/s]" if ref else ""
    print(f"{level} v [m/s]    n {head:>15s} {label + ' sd [' + unit + ']':>13s}   valid MAQ")
    for lv in summary["levels"]:
        nominal = fmt(lv.get("nominal"), ".3f", 12) if ref else ""
        print(f"{nominal}{fmt(lv['velocity'], '.4f' if ref else '.3f', 8)} {lv['n']:4d} "
              f"{fmt(lv['maq_mean'], '.2f', 15)} {fmt(lv['maq_sd'], '.2f', 13)} {fmt(lv['valid'], '.3f', 11)}")
    print()
    if summary.get("velocity_source"):
        print(velocity_line(summary["velocity_source"], summary.get("velocity_note", "")))
        print()
    cal = summary.get("calibration")
    if not cal:
        print(f"Calibration: not fitted ({summary.get('calibration_error', 'no data')})")
        return
    print(f"Calibration  v [m/s] = c0 + c1*{label} + c2*{label}^2 ...  (fit on level means; errors in m/s)")
    fits = [(range_name(cal[key]), cal[key]) for key in ("restricted", "full") if cal.get(key)]
    for line in fit_table(fits):
        print(line)
    for key, why in (cal.get("errors") or {}).items():
        print(f" {key} range not fitted: {why}")


def _non_defaults(est: dict) -> str:
    """``", exposure_s=0.02"``: the parameters the values were measured with that are not the
    estimator's defaults (what a reader of the table must know about them)."""
    from ..estimators import EstimatorError, format_estimator_spec, get_estimator, param_differences

    try:
        defaults = get_estimator(est["name"]).params()
    except EstimatorError:
        return ""
    diffs = param_differences(defaults, est.get("params") or {}, keys=list(est.get("params") or {}))
    if not diffs:
        return ", default parameters"
    return ", measured with " + format_estimator_spec("", {k: b for k, _, b in diffs})[1:].replace(",", ", ")


#: Rows listed one by one on stderr before the rest are counted.
LISTED = 20


def _print_listed(records: list, what: str) -> None:
    """The first LISTED records with their reason ("error" or "no MAQ"), then how many more."""
    for r in records[:LISTED]:
        why = r.error or r.reason
        if why.startswith(what + ": "):
            why = why[len(what) + 2:]
        print(f"blurmeter: warning: {r.path}: {what}: {why}", file=sys.stderr)
    if len(records) > LISTED:
        print(f"blurmeter: warning: ... and {len(records) - LISTED} more with {what} (see the "
              "error and reason columns of results.csv)", file=sys.stderr)
