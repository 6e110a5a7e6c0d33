"""Arguments that mean the same in every command: ``--workers`` and the fit flags."""

from __future__ import annotations

import argparse
import math
import os

from . import CliError

#: Highest calibration polynomial degree ``batch`` and ``calibrate`` accept: above 5 the
#: 11 levels of a sweep leave too few residual degrees of freedom for any uncertainty.
MAX_DEGREE = 5

WORKERS_HELP = "parallel workers, one per CPU core used (default: every core, {cores} here)"


def add_workers_argument(parser: argparse.ArgumentParser) -> None:
    """``--workers/-j N``: how many CPU cores the command keeps busy (default: all)."""
    parser.add_argument("--workers", "-j", type=int, default=None, metavar="N",
                        help=WORKERS_HELP.format(cores=os.cpu_count() or 1))


def workers_from_args(args: argparse.Namespace) -> int:
    """The ``--workers`` value, defaulted to the CPU count; refused below 1."""
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise CliError(f"--workers must be at least 1, got {workers}")
    return workers


def add_fit_arguments(parser: argparse.ArgumentParser) -> None:
    """``--degree`` and ``--max-velocity``, shared by ``batch`` and ``calibrate``."""
    parser.add_argument("--degree", type=int, default=2,
                        help=f"calibration polynomial degree, 1..{MAX_DEGREE} (default 2)")
    parser.add_argument("--max-velocity", type=float, default=0.7, metavar="V",
                        help="upper velocity of the restricted calibration range in m/s "
                             "(default 0.7, the paper's '07max')")


def add_velocity_argument(parser: argparse.ArgumentParser) -> None:
    """``--velocity reference|nominal``: what the calibration is fitted on (docs/reference.md)."""
    parser.add_argument("--velocity", choices=("reference", "nominal"), default=None,
                        help="fit on each image's measured reference speed (default when the data has "
                             "one; its uncertainty goes into the model's ±) or on the nominal level "
                             "(the paper's fit)")


def velocity_line(source: str, note: str = "", reference_u_mps=None) -> str:
    """One line naming the velocity a calibration is fitted on, and the reference's ±."""
    if source == "nominal":
        return "Velocity: fitted on the nominal level velocities" + (f" ({note})" if note else "")
    extra = (f"; reference uncertainty {reference_u_mps * 1000:.2f} mm/s RMS (1 sigma, in the model's ±)"
             if reference_u_mps is not None else "")
    return f"Velocity: fitted on the measured reference speed (velocity_source reference){extra}"


def check_fit_arguments(args: argparse.Namespace) -> None:
    if not 1 <= args.degree <= MAX_DEGREE:
        raise CliError(f"--degree must be between 1 and {MAX_DEGREE}, got {args.degree}")
    if not (math.isfinite(args.max_velocity) and args.max_velocity > 0):
        raise CliError(f"--max-velocity must be a positive number of m/s, got {args.max_velocity}")


def plural(n: int, word: str) -> str:
    """``1 image``, ``2 images``."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def fmt(value, spec: str, width: int) -> str:
    """A number right-aligned in ``width``; ``-`` for a missing or non-finite one."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-".rjust(width)
    return format(value, spec).rjust(width)


def fit_table(fits: list[tuple[str, dict]]) -> list[str]:
    """The inverse-fit table of ``batch`` and ``calibrate``: one line per ``(range name, fit dict)``.

    The coefficient column is as wide as its longest entry, so every degree lines up.
    """
    coefs = [", ".join(f"{c:.6g}" for c in fit["coefficients"]) for _, fit in fits]
    width = max([len("coefficients (ascending)")] + [len(c) for c in coefs]) + 2
    lines = [f" {'range':<14}{'deg':>3}  {'coefficients (ascending)':<{width}}"
             f"{'R2':>7}{'RMSE':>9}{'MAE':>9}{'CV-MAE':>9}{'max err':>9}{'p95 err':>9}"]
    for (name, fit), c in zip(fits, coefs):
        lines.append(f" {name:<14}{fit['degree']:>3}  {c:<{width}}{fmt(fit['r2'], '.4f', 7)}"
                     f"{fmt(fit['rmse'], '.4f', 9)}{fmt(fit['mae'], '.4f', 9)}"
                     f"{fmt(fit['cv_mae'], '.4f', 9)}{fmt(fit['max_error'], '.4f', 9)}"
                     f"{fmt(fit['p95_error'], '.4f', 9)}")
    return lines


def range_name(fit: dict) -> str:
    return f"v <= {fit['max_velocity']:.2f}" if fit.get("max_velocity") is not None else "full range"


def exactly_determined_warning(n_levels: int, degree: int, what: str = "the fit") -> str | None:
    """The stderr warning for a fit with no residual degrees of freedom, or None.

    Its R² 1 and RMSE 0 say nothing about the error, which a table would otherwise show as
    a perfect calibration.
    """
    if n_levels > degree + 1:
        return None
    return (f"blurmeter: warning: {what} is exactly determined ({n_levels} levels for degree "
            f"{degree}): it passes through every level mean, so its residuals say nothing about "
            "the error and the model gives no uncertainty (±); add velocity levels or lower "
            "--degree")


def add_measurability_arguments(parser: argparse.ArgumentParser) -> None:
    """``--min-marker-contrast``, ``--valid-band`` and ``--max-marker-offset``: the thresholds
    of the measurability check."""
    from ..pipeline.measurability import MeasurabilityOptions

    d = MeasurabilityOptions()
    group = parser.add_argument_group(
        "measurability", "when an image counts as holding a marker to measure (docs/method.md)")
    group.add_argument("--min-marker-contrast", type=float, default=d.min_marker_contrast,
                       metavar="R", help="least (background - darkest) / noise of the crop "
                                         f"(default {d.min_marker_contrast:g}; 0 turns the check off)")
    group.add_argument("--valid-band", default=f"{d.valid_low:g},{d.valid_high:g}", metavar="LOW,HIGH",
                       help="the MAQ validity must lie within LOW..HIGH times the reference "
                            f"(calibration) validity (default {d.valid_low:g},{d.valid_high:g}; "
                            "0,inf turns the check off)")
    group.add_argument("--max-marker-offset", type=float, default=d.max_marker_offset_px, metavar="PX",
                       help="how far (px, along the motion) the marker may sit from where the "
                            "reference images had it: the calibration's range (estimate) or the "
                            "batch's robust trend of offset over velocity and its scatter (batch) "
                            f"(default {d.max_marker_offset_px:g}; "
                            "inf turns the check off, and with it the check that the "
                            "marker finder finds a marker in the crop at all)")


def measurability_from_args(args: argparse.Namespace):
    from ..pipeline.measurability import MeasurabilityOptions

    try:
        low, high = (float(x) for x in str(args.valid_band).split(","))
    except ValueError:
        raise CliError(f"--valid-band expects LOW,HIGH (two numbers), got {args.valid_band!r}") from None
    try:
        return MeasurabilityOptions(min_marker_contrast=args.min_marker_contrast,
                                    valid_low=low, valid_high=high,
                                    max_marker_offset_px=getattr(args, "max_marker_offset",
                                                                 MeasurabilityOptions.max_marker_offset_px))
    except ValueError as exc:
        raise CliError(str(exc)) from None
