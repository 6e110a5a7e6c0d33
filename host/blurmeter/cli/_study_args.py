"""Arguments shared by the study commands (robustness, sensitivity): dataset images and estimators."""

from __future__ import annotations

import sys
from pathlib import Path

from . import CliError


def estimator_list(text: str) -> list[str]:
    """``all`` or a comma list of registered estimator names."""
    from ..estimators import estimator_names

    names = estimator_names()
    if text.strip() == "all":
        return names
    chosen = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [n for n in chosen if n not in names]
    if unknown or not chosen:
        raise CliError(f"unknown estimator(s) {', '.join(unknown) or repr(text)}; choose from {', '.join(names)} or all")
    return chosen


def float_list(text: str, flag: str) -> list[float]:
    try:
        values = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise CliError(f"{flag} expects comma-separated numbers, got {text!r}") from None
    if not values:
        raise CliError(f"{flag} is empty")
    return values


def load_images(dataset: Path, per_level, quiet: bool):
    """Read the chosen images of DATASET with a progress bar; unreadable ones are warned about."""
    from ..datasets import DatasetError, load_dataset
    from ..evaluation._images import pick_images
    from ._progress import Progress

    try:
        ds = load_dataset(dataset)
    except (DatasetError, FileNotFoundError, ValueError) as exc:
        raise CliError(str(exc)) from None
    n = len(ds.items) if per_level is None else min(len(ds.items), per_level * max(len(set(ds.velocities)), 1))
    with Progress(n, "reading", enabled=not quiet) as bar:
        images, problems = pick_images(dataset, per_level, progress=bar.advance)
    for problem in problems:
        print(f"blurmeter: warning: {problem}", file=sys.stderr)
    if not images:
        raise CliError(f"no readable image in {dataset}")
    return images, problems


def default_out(kind: str, dataset: Path) -> Path:
    dataset = Path(dataset)
    name = (dataset.parent.name if dataset.suffix.lower() == ".csv" else dataset.name) or "dataset"
    return Path("runs") / kind / name


#: ``--estimator`` help, shared by analyze, batch, calibrate and estimate.
SPEC_HELP = ("NAME[:key=value,...]: maq (the pipeline), blur-length, cepstrum, laplacian or blur-effect, "
             "with its own parameters, e.g. blur-length:exposure_s=0.01,flicker_hz=120 "
             "(a/b is a list: flicker_hz=100/120; docs/estimators.md)")


def add_estimator_argument(parser, *, allow_all: bool = True) -> None:
    """``--estimator NAME[:key=value,...]`` (default maq) or ``all``: which blur estimator
    measures the images, with which of its own parameters."""
    parser.add_argument("--estimator", default="maq",
                        metavar="NAME[:KEY=VALUE,...]" + ("|all" if allow_all else ""),
                        help="blur estimator " + SPEC_HELP
                             + ("; all: every estimator, each with its defaults" if allow_all else "")
                             + " (default maq)")


def estimator_spec(text: str, options=None, flag: str = "--estimator") -> tuple[str, dict]:
    """``(name, params)`` of one spec, checked by building the estimator (on ``options``'
    crop); a bad spec is a CliError naming the flag."""
    from ..estimators import EstimatorError, get_estimator, parse_estimator_spec

    try:
        name, params = parse_estimator_spec(text)
        get_estimator(name, options, **params)
    except EstimatorError as exc:
        raise CliError(f"{flag} {text}: {exc}") from None
    return name, params


def estimators_from_args(args, *, allow_all: bool = True, options=None) -> list[tuple[str, dict]]:
    """The ``--estimator`` value as ``[(name, params)]``: one spec, or every registered
    estimator with its defaults for ``all``."""
    from ..estimators import estimator_names

    text = args.estimator.strip()
    if text == "all":
        if not allow_all:
            raise CliError("--estimator all is not possible here: give one estimator")
        return [(name, {}) for name in estimator_names()]
    if "," in text and ":" not in text:
        raise CliError(f"--estimator {text}: give one estimator, NAME[:key=value,...], or all")
    return [estimator_spec(text, options)]
