"""Command-line interface: ``blurmeter <command> ...``.

Each sub-command lives in its own module in this package and exposes
``register(subparsers)``, which adds an ``argparse`` parser and binds
``func=run`` through ``set_defaults``; ``run(args)`` returns the exit code.
Adding a command means adding a module and listing it in ``_COMMANDS``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .. import __version__

# Order is the order shown by ``blurmeter --help``.
_COMMANDS = ("analyze", "batch", "calibrate", "estimate", "gui", "session", "rig", "simulate",
             "robustness", "sensitivity", "report")


class CliError(Exception):
    """A user-facing error: printed as ``blurmeter: error: ...``, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="blurmeter",
        description=(
            "Measure motion blur with the MAPE-ROPE-MAQ scanline pipeline, "
            "calibrate blur against velocity, and simulate the rig."
        ),
    )
    from ..pipeline._compiled import describe

    parser.add_argument("--version", action="version", version=f"blurmeter {__version__} ({describe()})")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in _COMMANDS:
        module = importlib.import_module(f"{__name__}.{name}")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"blurmeter: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("blurmeter: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader (e.g. `| head`) went away: not an error worth a traceback.
        # Point stdout at devnull so the interpreter's final flush cannot raise again.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
