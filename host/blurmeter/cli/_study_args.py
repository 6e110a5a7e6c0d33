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


def add_estimator_argument(parser, *, allow_all: bool = True) -> None:
    """``--estimator NAME`` (default maq) or ``all``: which blur estimator measures the images."""
    parser.add_argument("--estimator", default="maq", metavar="NAME" + ("|all" if allow_all else ""),
                        help="blur estimator: maq (the pipeline, default), blur-length, cepstrum, laplacian, "
                             "blur-effect" + (", or all" if allow_all else "") + " (docs/estimators.md)")


def estimators_from_args(args, *, allow_all: bool = True) -> list[str]:
    """The ``--estimator`` value as a list of registered names."""
    text = args.estimator
    if text == "all" and not allow_all:
        raise CliError("--estimator all is not possible here: give one estimator")
    if "," in text:
        raise CliError("--estimator takes one name or all")
    return estimator_list(text)
