"""Pipeline-selection arguments shared by every command that analyses images."""

from __future__ import annotations

import argparse

from . import CliError


def add_pipeline_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--preset``, ``--option KEY=VALUE``, ``--crop-center`` and ``--crop-size``."""
    group = parser.add_argument_group("pipeline")
    group.add_argument("--preset", default=None,
                       help="pipeline preset: 'reference' (default; reproduces the paper's numbers) "
                            "or 'paper-text' (the paper's literal text)")
    group.add_argument("--option", "-o", action="append", default=[], metavar="KEY=VALUE",
                       help="override one pipeline option (repeatable); see docs/method.md for names")
    group.add_argument("--crop-center", default=None, metavar="auto|X,Y",
                       help="crop centre: 'auto' finds the marker, or X,Y in pixels "
                            "(default: the paper's (W/2, 720))")
    group.add_argument("--crop-size", type=int, default=None, metavar="N",
                       help="side of the square crop in px (default 401)")


def parse_value(text: str):
    """Turn ``KEY=VALUE`` text into a Python value: bool, int, float, tuple or str."""
    low = text.strip().lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    if "," in text:
        return tuple(parse_value(part) for part in text.split(","))
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text.strip()


def overrides_from_args(args: argparse.Namespace) -> dict:
    """The option overrides the user gave, as a dict (empty when none)."""
    overrides: dict = {}
    for item in getattr(args, "option", None) or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise CliError(f"--option expects KEY=VALUE, got {item!r}")
        overrides[key.strip().replace("-", "_")] = parse_value(value)
    center = getattr(args, "crop_center", None)
    if center is not None:
        overrides["crop_center"] = "auto" if center.strip().lower() == "auto" else _xy(center)
    if getattr(args, "crop_size", None) is not None:
        overrides["crop_size"] = args.crop_size
    return overrides


def _xy(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise CliError(f"--crop-center expects 'auto' or X,Y in pixels, got {text!r}") from None
    return (x, y)


def options_from_args(args: argparse.Namespace):
    """Resolve ``--preset``/``--option``/crop flags into a ``PipelineOptions``."""
    from ..pipeline import resolve_options

    try:
        return resolve_options(args.preset or "reference", **overrides_from_args(args))
    except (ValueError, TypeError) as exc:
        raise CliError(str(exc)) from None
