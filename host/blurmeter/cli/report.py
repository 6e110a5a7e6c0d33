"""``blurmeter report DIR``: one self-contained HTML page of a batch or study output."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import CliError
from ._output import to_json
from ._progress import Progress

DESCRIPTION = """\
Turn the output of 'blurmeter batch' (summary.json + results.csv), 'blurmeter
robustness' (robustness.json), 'blurmeter sensitivity' (sensitivity.json) or
bench/blur_length_accuracy.py (accuracy.json) into one HTML page with every
figure embedded (matplotlib PNGs in base64): it opens offline in any browser.
DIR may hold several of them; a single study file is accepted too.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("report", help="self-contained HTML report of a batch or study folder",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", type=Path, metavar="DIR")
    p.add_argument("--out", type=Path, default=None, metavar="FILE.html", help="default: DIR/report.html")
    p.add_argument("--title", default=None)
    p.add_argument("--json", action="store_true", help="print what was reported on stdout")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..evaluation.report import ReportError, build_report, find_inputs, report_steps

    try:
        inputs = find_inputs(args.source)
        with Progress(report_steps(inputs), "report", enabled=not args.quiet) as bar:
            path = build_report(args.source, args.out, title=args.title, progress=bar.advance)
    except ReportError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot write the report: {exc.strerror or exc}") from None
    if args.json:
        print(to_json({"report": str(path), "inputs": {k: str(v) for k, v in inputs.items()},
                       "size_bytes": path.stat().st_size}, kind="report"))
    else:
        print(f"wrote {path} ({', '.join(inputs)})", file=sys.stderr)
        print(path)
    return 0
