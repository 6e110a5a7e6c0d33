"""``blurmeter calibrate RESULTS.csv --out model.json``: fit and save the MAQ -> velocity model."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from . import CliError
from ._common import (add_fit_arguments, add_velocity_argument, check_fit_arguments,
                      exactly_determined_warning, fit_table, fmt, plural, range_name, velocity_line)
from ._output import to_json
from ._pipeline_args import add_pipeline_arguments, overrides_from_args

DESCRIPTION = """\
Fit the MAQ -> velocity calibration v = c0 + c1*MAQ + c2*MAQ^2 ... on the
per-level mean MAQs of a 'blurmeter batch' results.csv and save it as a model
file for 'blurmeter estimate'.

RESULTS.csv has the columns path,velocity,maq,valid_mape,valid_rope,valid_maq,
error (and reason,marker_contrast,measurable,marker_offset_px). The model
records the marker offsets of the fitted images (training.marker_offset_px),
against which 'estimate' checks where each image's marker sits. Rows with an error are skipped; rows without a valid MAQ are counted per
level but do not enter the fit. The pipeline settings are read from the
pipeline.json that 'blurmeter batch' writes beside results.csv; without it,
give --preset (and any --option) the batch was run with.

The estimator is the one of the estimator column; its revision and the
parameters its values were measured with are read from the summary.json beside
RESULTS.csv (results-<name>.csv: the entry of <name> under 'estimators'), and
the model records them. --estimator NAME[:key=value,...] may only restate
them: a parameter that differs is refused (the values were measured with the
recorded ones), and so are values of another estimator revision than the
installed one (re-run batch). Without a summary.json, give the estimator's
parameters the batch was run with (--estimator NAME for its defaults).

The fit is on the measured reference speed of each image (the
reference_velocity column, with its reference_uncertainty in the model's ±)
when every row has one, else on the nominal velocity with a note; --velocity
nominal fits on the nominal as the paper does (docs/reference.md). The model
says which (model.velocity_source).

The model is fitted on levels v <= --max-velocity (default 0.7 m/s, the
paper's restricted range) unless --full-range is given. Both fits are printed.
Units: velocity m/s, MAQ px. See docs/calibration.md.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("calibrate", help="fit the MAQ -> velocity calibration model",
                              description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", type=Path, metavar="RESULTS.csv", help="results.csv from 'blurmeter batch'")
    p.add_argument("--out", type=Path, required=True, metavar="MODEL.json",
                   help="where to write the calibration model")
    add_fit_arguments(p)
    p.add_argument("--full-range", action="store_true",
                   help="fit the model on all levels instead of v <= --max-velocity")
    p.add_argument("--estimator", default=None, metavar="NAME[:KEY=VALUE,...]",
                   help="check that RESULTS.csv holds this estimator's values, measured with these "
                        "parameters (default: whatever its estimator column and summary.json say; "
                        "maq for older files); the model records the estimator, its revision and "
                        "the parameters its values were measured with")
    add_velocity_argument(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    add_pipeline_arguments(p)
    p.set_defaults(func=run)


def _pipeline_from(args, results: Path) -> tuple[dict, str]:
    """The pipeline the MAQs came from: pipeline.json, else --preset/--option."""
    pj = results.parent / "pipeline.json"
    given = args.preset is not None or bool(overrides_from_args(args))
    recorded = None
    if pj.is_file():
        try:
            recorded = json.loads(pj.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise CliError(f"cannot read {pj}: {exc}") from None
        if not isinstance(recorded, dict) or not isinstance(recorded.get("options"), dict):
            raise CliError(f"{pj} is not a blurmeter pipeline.json (expected {{\"preset\": ..., "
                           "\"options\": {...}})")
        recorded.setdefault("preset", recorded["options"].get("preset"))
    if recorded is None and not given:
        raise CliError(f"no pipeline.json beside {results}: give --preset (and any --option) the "
                       "batch was run with, so the model records its pipeline settings")
    if not given:
        return recorded, str(pj)
    from ._pipeline_args import options_from_args

    options = options_from_args(args)
    stated = {"preset": options.preset, "options": options.to_dict()}
    if recorded is not None:
        from ..calibration import CalibrationModel

        probe = CalibrationModel([0.0, 1.0], (0, 1), (0, 1), recorded)
        diffs = probe.differences(stated)
        if diffs:
            parts = "; ".join(f"{k}: pipeline.json {json.dumps(a) if a is not None else 'null'}, "
                              f"given {json.dumps(b) if b is not None else 'null'}"
                              for k, a, b in _printable(diffs))
            raise CliError(f"the pipeline settings given differ from {pj} ({parts}); "
                           "drop --preset/--option to use the recorded ones")
        return recorded, str(pj)
    return stated, "command line"


def _recorded_estimator(results: Path, name: str) -> tuple[dict | None, str]:
    """The estimator record (``{"name", "unit", "revision", "params"}``) that 'blurmeter batch'
    (or 'session export') wrote for ``results`` into the summary.json beside it: that of
    ``results-<name>.csv`` under ``estimators`` (--estimator all), else the summary's own.
    ``(None, "")`` when there is none for ``name`` (an older batch, or no summary.json)."""
    sj = results.parent / "summary.json"
    if not sj.is_file():
        return None, ""
    try:
        doc = json.loads(sj.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CliError(f"cannot read {sj}: {exc}") from None
    if not isinstance(doc, dict):
        raise CliError(f"{sj} is not a blurmeter summary.json (the top level is not an object)")
    parts = [doc]
    if isinstance(doc.get("estimators"), dict):
        parts.insert(0, doc["estimators"].get(name))
    for part in parts:
        rec = part.get("estimator") if isinstance(part, dict) else None
        if isinstance(rec, dict) and rec.get("name") == name and isinstance(rec.get("params"), dict):
            return rec, str(sj)
    return None, ""


def _estimator_of(args, records, pipeline: dict) -> dict:
    """The estimator whose values RESULTS.csv holds (its estimator column; maq for older files),
    with the revision and parameters the batch recorded for them in summary.json; a
    ``--estimator`` spec may only restate them."""
    from ..estimators import (ESTIMATORS, EstimatorError, get_estimator, param_differences,
                              parse_estimator_spec, stated_params)

    names = sorted({r.estimator for r in records})
    if len(names) > 1:
        raise CliError(f"{args.results} mixes the values of several estimators ({', '.join(names)}); "
                       "calibrate one estimator's results-<name>.csv at a time")
    name = names[0] if names else "maq"
    given = None
    if args.estimator is not None:
        try:
            given_name, given = parse_estimator_spec(args.estimator)
        except EstimatorError as exc:
            raise CliError(f"--estimator {args.estimator}: {exc}") from None
        if given_name != name:
            raise CliError(f"{args.results} holds {name} values, not {given_name} values: run "
                           f"'blurmeter batch --estimator {args.estimator}' first (or drop --estimator)")
    if name not in ESTIMATORS:
        raise CliError(f"{args.results}: unknown estimator {name!r} in the estimator column")
    installed = ESTIMATORS[name]
    try:
        given = stated_params(name, given) if given else {}
    except EstimatorError as exc:
        raise CliError(f"--estimator {args.estimator}: {exc}") from None
    recorded, source = _recorded_estimator(args.results, name)
    if recorded is not None:
        revision = recorded.get("revision", 1)
        if revision != installed.revision:
            note = f" ({installed.revision_note})" if installed.revision_note else ""
            raise CliError(f"{args.results}: its {name} values were measured with {name} revision "
                           f"{revision} (recorded in {source}); this blurmeter's {name} is revision "
                           f"{installed.revision}{note}: re-run 'blurmeter batch' on the images, then "
                           "calibrate its results")
        diffs = param_differences(recorded["params"], given, keys=list(given))
        if diffs:
            parts = "; ".join(f"{k}: recorded {json.dumps(a)}, given {json.dumps(b)}" for k, a, b in diffs)
            raise CliError(f"the {name} parameters given differ from those its values were measured "
                           f"with, recorded in {source} ({parts}); drop them (--estimator {name}) to "
                           "calibrate on the recorded ones, or re-run 'blurmeter batch --estimator "
                           f"{args.estimator}' to measure with the new ones")
        params = dict(recorded["params"])
    elif name == "maq" or args.estimator is not None:
        # No record (an older batch, or results.csv alone): maq's only setting is the pipeline;
        # another estimator's parameters are as the spec states them.
        params = given
    else:
        raise CliError(f"no summary.json beside {args.results} records the parameters its {name} "
                       f"values were measured with: give them as the batch was run, --estimator "
                       f"{name}:key=value,... (or --estimator {name} for its defaults)")
    try:
        est = get_estimator(name, None, **({} if name == "maq" else params))
    except EstimatorError as exc:
        raise CliError(f"{args.results}: the recorded {name} parameters cannot be used: {exc}") from None
    record = est.record()
    if name == "maq":
        record["params"] = {"preset": pipeline["preset"]}
    return record


def figure_path(model: Path) -> Path:
    """``model.json`` -> ``model.png``, never the model file itself."""
    model = Path(model)
    png = model.with_suffix(".png")
    return png if png != model else model.with_name(model.stem + ".calibration.png")


def _printable(diffs):
    from ..calibration import _MISSING

    for key, a, b in diffs:
        yield key, (None if a is _MISSING else a), (None if b is _MISSING else b)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..batch import fit_velocities, judge_records, model_from_records, read_results, write_figure
    from ..calibration import CalibrationError, calibrate

    check_fit_arguments(args)
    if not args.results.is_file():
        raise CliError(f"results file not found: {args.results}")
    try:
        records = read_results(args.results)
    except (ValueError, UnicodeDecodeError) as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot read {args.results}: {exc.strerror or exc}") from None
    pipeline, pipeline_source = _pipeline_from(args, args.results)
    estimator = _estimator_of(args, records, pipeline)

    if any(not r.error and r.measurable is None for r in records):
        # A results.csv without verdicts (older, or from another tool): judge it as batch does.
        judge_records(records)
    ok = [r for r in records if not r.error and math.isfinite(r.velocity)]
    # Another estimator's NaN is its not-measurable verdict; the pipeline's NaN MAQ has its own count.
    from ..measurement import estimator_class

    excluded = [r for r in ok if r.measurable is False
                and (math.isfinite(r.reading) or not estimator_class(r.estimator).pipeline_value)]
    skipped = {
        "error": sum(1 for r in records if r.error),
        "no_velocity": sum(1 for r in records if not r.error and not math.isfinite(r.velocity)),
        "no_maq": sum(1 for r in ok if not math.isfinite(r.reading) and r not in excluded),
        "not_measurable": len(excluded),
    }
    if not ok:
        raise CliError(f"{args.results}: no usable rows ({len(records)} rows, {skipped['error']} with "
                       f"errors, {skipped['no_velocity']} without a velocity)")
    try:
        fv = fit_velocities(ok, args.velocity, what=str(args.results))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    # Not-measurable images count in their level but stay out of its mean and the fit.
    q = np.array([r.reading if r.usable else math.nan for r in ok])
    w = np.array([r.valid_maq for r in ok])

    try:
        report = calibrate(fv.velocity, q, degree=args.degree, max_velocity=args.max_velocity, valid=w,
                           partial=True, **fv.fit_kwargs())
    except CalibrationError as exc:
        # The full range failed: --full-range cannot help, a lower degree may.
        hint = " (try a lower --degree)" if args.degree > 1 else ""
        raise CliError(f"cannot calibrate: {exc}{hint}") from None
    if report.restricted is None and not args.full_range:
        raise CliError(f"cannot calibrate the restricted range: {report.errors['restricted']}; "
                       "the full range can be fitted: add --full-range (or raise --max-velocity)")
    fit = report.full if args.full_range else report.restricted
    is_maq = estimator["name"] == "maq"
    model = model_from_records(fit, pipeline, ok, source=str(args.results), estimator=estimator,
                               velocity_source=fv.source,
                               reference=(f"results.csv column reference_velocity ({args.results})"
                                          if fv.source == "reference" else None))
    if is_maq and model.offset_span() is None:
        print(f"blurmeter: note: {args.results} has no marker offsets for the fitted images (a "
              "results.csv from before the marker_offset_px column, or no marker found): the "
              "model records none, and 'estimate' will not check where the marker sits; re-run "
              "'blurmeter batch' to record them", file=sys.stderr)
    figure = figure_path(args.out)
    subset = "full range" if args.full_range else f"v <= {args.max_velocity:g} m/s"
    try:
        model.save(args.out)
    except OSError as exc:
        raise CliError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    try:
        write_figure(report, ok, figure, title=f"model {Path(args.out).name}: {subset}",
                     velocity_source=fv.source)
    except OSError as exc:
        raise CliError(f"cannot write {figure}: {exc.strerror or exc}") from None
    except (ImportError, ValueError, RuntimeError, TypeError) as exc:
        print(f"blurmeter: warning: {figure} not drawn: {exc}", file=sys.stderr)

    if args.json:
        payload = {
            "results": str(args.results),
            "pipeline_source": pipeline_source,
            "model_path": str(args.out),
            "figure": str(figure),
            "fit_subset": "full" if args.full_range else "restricted",
            "rows": len(records),
            "velocity_source": fv.source,
            "velocity_note": fv.note or None,
            "skipped": skipped,
            "calibration": report.to_dict(),
            "model": model.to_dict(),
            "units": {"velocity": "m/s", "maq": "px", "valid": "fraction of rows (0-1)",
                      "errors": "m/s", "coefficients": "v [m/s] = sum(c[k] * maq[px]**k)"},
        }
        print(to_json(payload, kind="calibration"))
    else:
        _print_report(args, records, skipped, report, model, pipeline_source)
        print(velocity_line(fv.source, fv.note, model.metrics.get("reference_u_mps")))
    dof = model.residual_dof
    if dof is not None and dof <= 0:
        print(exactly_determined_warning(fit.n_levels, fit.degree), file=sys.stderr)
    for r in excluded[:20]:
        print(f"blurmeter: warning: {r.path}: left out of the fit: {r.reason}", file=sys.stderr)
    if len(excluded) > 20:
        print(f"blurmeter: warning: ... and {len(excluded) - 20} more not measurable (see the "
              "reason column)", file=sys.stderr)
    if not model.metrics.get("monotonic", True):
        print(f"blurmeter: warning: the fitted polynomial is not monotonic over the calibrated "
              f"{_value_label(model)[0]} span; some velocities are ambiguous (try --degree 1 or the "
              "restricted range)", file=sys.stderr)
    return 0


def _value_label(model) -> tuple[str, str]:
    """What the model's values are called in tables: ``("MAQ", "px")`` or the estimator's name and unit."""
    est = model.estimator
    from ..measurement import value_name

    return value_name(est["name"]), est["unit"]


def _print_report(args, records, skipped, report, model, pipeline_source) -> None:
    used = len(records) - skipped["error"] - skipped["no_velocity"]
    # "used" rows count in their level's total; only the fitted ones carry the calibration.
    fitted = used - skipped["no_maq"] - skipped["not_measurable"]
    from ..measurement import estimator_class

    pipeline_value = estimator_class(model.estimator["name"]).pipeline_value
    no_value = "a valid MAQ" if pipeline_value else f"a {model.estimator['name']} value"
    print(f"Results  {args.results}: {plural(len(records), 'row')}, {used} used, {fitted} in the fit "
          f"({skipped['error']} with errors skipped, {skipped['no_velocity']} without velocity, "
          f"{skipped['no_maq']} without {no_value}, {skipped['not_measurable']} not measurable)")
    print(f"Pipeline preset {model.pipeline['preset']!r} (from {pipeline_source})")
    name, unit = _value_label(model)
    if not pipeline_value:
        print(f"Estimator {name} ({unit})")
    print()
    mean_h, sd_h = f"{name} mean [{unit}]", f"{name} sd [{unit}]"
    w_mean, w_sd = max(15, len(mean_h)), max(13, len(sd_h))
    print(f" v [m/s]    n  total {mean_h:>{w_mean}s} {sd_h:>{w_sd}s}   valid MAQ")
    for lv in report.levels:
        print(f"{fmt(lv.velocity, '.3f', 8)} {lv.n:4d} {lv.n_total:6d} {fmt(lv.maq_mean, '.2f', w_mean)}"
              f" {fmt(lv.maq_sd, '.2f', w_sd)} {fmt(lv.valid, '.3f', 11)}")
    print()
    print(f"Inverse fit  v [m/s] = c0 + c1*{name} + c2*{name}^2 ...  (on level means; errors in m/s,")
    print("             CV = leave-one-image-out on image-level predictions)")
    for line in fit_table([(range_name(f.to_dict()), f.to_dict())
                           for f in (report.restricted, report.full) if f is not None]):
        print(line)
    for key, why in report.errors.items():
        print(f" {key} range not fitted: {why}")
    lo, hi = model.maq_range_px
    subset = "full range" if args.full_range else f"v <= {args.max_velocity:g} m/s"
    print()
    sd = model.calibration_sd_mps
    sigma = f"1-sigma {sd:.4f} m/s inside the span, wider outside" if math.isfinite(sd) else \
        "no 1-sigma (no residual degrees of freedom)"
    print(f"Model ({subset}) -> {args.out}: calibrated {name} span {lo:.2f}-{hi:.2f} {unit}, {sigma}")
    print(f"Figure -> {figure_path(args.out)}")
