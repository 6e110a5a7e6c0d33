"""``blurmeter analyze IMAGE...``: run the MAPE-ROPE-MAQ pipeline on image files."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import CliError
from ._common import add_measurability_arguments, measurability_from_args
from ._output import to_json
from ._pipeline_args import add_pipeline_arguments, options_from_args
from ._progress import Progress
from ._study_args import add_estimator_argument, estimators_from_args

#: Units of the numbers in ``--json`` output (documented in docs/method.md).
UNITS = {
    "maq_px": "px (image MAQ: mean |q| over kept rows, reference preset)",
    "maq_std_px": "px (sample std of the values averaged into maq_px)",
    "valid": "fraction of crop rows (0-1) with a finite MAPE p / ROPE j / MAQ q",
    "stats.*.bias_px": "px (plain mean of the stage's raw row outputs, no ground truth)",
    "stats.*.variance_px2": "px^2 (sample variance of the same outputs)",
    "stats.*.n": "rows",
    "crop": "px (left/top: 0-based offsets in the frame; width/height: size)",
    "marker_offset_px": "px (marker column in the crop minus its centre, + right; null: none found)",
    "rows.*": "px per crop row, top to bottom (p, p_bar: lags; j_hat: 1-based column; q: MAQ)",
}

HELP = "measure the motion blur (MAQ, px) of one or more images"

#: What the numbers are, for --help and under the table.
EXPLAIN = """\
MAPE: the lag of the second autocorrelation peak of each crop row (how far
  the row repeats itself, px). ROPE: the column of the steepest intensity step
  of each row (where the smear starts, px). MAQ: per row, the distance between
  the two (px); the image MAQ is their mean over the rows that pass the filters.
MAQ is a blur *measure*, not the blur length: on the simulated rig it is
  ~2.7 px at rest and ~26 px at 0.6 m/s, where the true smear is ~41 px; a
  calibration ('blurmeter calibrate') turns it into a velocity.
valid MAPE / ROPE / MAQ: the fraction of crop rows (0-1) where that stage gave
  a value; the reference preset keeps ~0.3 of the rows for MAQ on rig frames.
"""

DESCRIPTION = """\
Analyse images with the MAPE-ROPE-MAQ scanline pipeline and print the image
MAQ (px) and the per-stage validities (fractions of crop rows).

""" + EXPLAIN + """
A file that cannot be read is reported and the other images are still
analysed; the exit code is then 1. An image that is read but yields no MAQ
(e.g. too small for the crop, no row survives) is not an error: its MAQ is
NaN (null in JSON) and the reason is printed.

--json prints {"schema", "kind": "analyze", "units", "images": [...]}; every
image entry is {"path", "maq_px", "maq_std_px", "valid", "stats", "crop",
"reason", "preset", "options"} (plus "rows" with --rows), or {"path",
"error"} for an unreadable file. Units: see "units" and docs/method.md.

--estimator NAME[:key=value,...]|all adds another blur estimator, with its own
parameters (e.g. blur-length:exposure_s=0.01; all: every estimator with its
defaults; docs/estimators.md): each image entry gains "estimates": {name:
{"estimator", "value", "unit", "measurable", "reason", "details"}}, the
document "estimators": {name: {"name", "unit", "revision", "params"}} (the
parameters measured with) and the table a second part with their values. The
MAQ pipeline always runs (its columns above are unchanged).

--overlay OUT: a name with an image suffix is a file: with one image, OUT
ending in .png is the file to write (.jpg and the like are refused: overlays
are PNG). Any other OUT is a directory (created if needed) that receives
<image stem>_overlay.png per image (a repeated stem gets -2, -3, ...).

An image whose crop holds no marker with enough contrast is marked "not
measurable" (see --min-marker-contrast), though the pipeline returns a MAQ.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("analyze", help=HELP, description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (JPEG, PNG, ...)")
    add_pipeline_arguments(p)
    add_measurability_arguments(p)
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    p.add_argument("--rows", action="store_true", help="with --json: include the per-row arrays")
    add_estimator_argument(p)
    p.add_argument("--overlay", metavar="OUT", default=None,
                   help="write diagnostic overlays: a .png file (one image) or a directory")
    p.set_defaults(func=run)


def _read(path: str):
    """Read an image as RGB uint8; raises ``ImageReadError`` with a specific reason."""
    from ..imageio import read_image

    return read_image(path)


def _overlay_targets(images: list[str], out: str | None) -> list[Path | None]:
    from ..imageio import is_image_path

    if out is None:
        return [None] * len(images)
    target = Path(out)
    if is_image_path(target):
        # A name with an image suffix is a file, never a folder to create.
        if target.suffix.lower() != ".png":
            raise CliError(f"--overlay {out}: overlays are written as PNG (lossless); "
                           f"name the file {target.with_suffix('.png').name}")
        if len(images) != 1:
            raise CliError(f"--overlay {out} names one PNG file but {len(images)} images were given; "
                           "pass a directory instead")
        if not target.parent.exists():
            raise CliError(f"--overlay: folder {target.parent} does not exist")
        if not target.parent.is_dir():
            raise CliError(f"--overlay {out} lies under {target.parent}, which is a file; "
                           "give a path in a folder")
        return [target]
    if target.exists() and not target.is_dir():
        raise CliError(f"--overlay {out} exists and is not a directory")
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"--overlay: cannot create {out}: {exc.strerror or exc}") from None
    seen: dict[str, int] = {}
    paths = []
    for image in images:
        stem = Path(image).stem
        seen[stem] = seen.get(stem, 0) + 1
        suffix = "" if seen[stem] == 1 else f"-{seen[stem]}"
        paths.append(target / f"{stem}{suffix}_overlay.png")
    return paths


def _fmt(x: float, spec: str = ".2f") -> str:
    return format(x, spec) if isinstance(x, float) and math.isfinite(x) else "nan"


def _table(entries: list[dict]) -> str:
    width = max([5] + [len(e["path"]) for e in entries])
    lines = [f"{'':<{width}}  {'':>8}  {'':>8}  {'valid (fraction of rows)':^19}",
             f"{'IMAGE':<{width}}  {'MAQ px':>8}  {'std px':>8}  {'MAPE':>5}  {'ROPE':>5}  {'MAQ':>5}  note"]
    for e in entries:
        if "error" in e:
            lines.append(f"{e['path']:<{width}}  {'-':>8}  {'-':>8}  {'-':>5}  {'-':>5}  {'-':>5}  "
                         f"error: {e['error']}")
            continue
        v = e["valid"]
        note = e["reason"] or (f"not measurable: {e['measurability']}" if e.get("measurability") else "")
        lines.append(f"{e['path']:<{width}}  {_fmt(e['maq_px']):>8}  {_fmt(e['maq_std_px']):>8}  "
                     f"{_fmt(v['mape']):>5}  {_fmt(v['rope']):>5}  {_fmt(v['maq']):>5}  {note}")
    lines.append("")
    lines.append(EXPLAIN)
    return "\n".join(lines)


def _estimates_table(entries: list[dict], names: list[str]) -> str:
    width = max([5] + [len(e["path"]) for e in entries])
    lines = [f"{'IMAGE':<{width}}  {'estimator':<12} {'value':>10}  unit   note"]
    for e in entries:
        for name in names:
            r = (e.get("estimates") or {}).get(name)
            if r is None:
                continue
            note = "" if r["measurable"] else f"not measurable: {r['reason']}"
            lines.append(f"{e['path']:<{width}}  {name:<12} {_fmt(r['value'], '.4g'):>10}  {r['unit']:<5}  {note}")
    return "\n".join(lines)


def _estimate_entry(m) -> dict:
    """One estimator's entry under ``estimates``: its value, unit and the verdict of
    :func:`blurmeter.measure` (the same checks as ``batch`` and ``estimate``)."""
    details = dict(m.reading.details) if m.reading is not None else {}
    return {"estimator": m.estimator, "value": m.value, "unit": m.unit, "measurable": m.measurable,
            "reason": m.reason or None, "details": details}


def run(args: argparse.Namespace) -> int:
    from ..imageio import ImageReadError
    from ..overlay import render_overlay, save_png
    from ..estimators import get_estimator
    from ..measurement import estimator_class, measure

    if args.rows and not args.json:
        raise CliError("--rows adds the per-row arrays to the JSON output: use it with --json")
    options = options_from_args(args)
    measurability = measurability_from_args(args)
    specs = estimators_from_args(args, options=options)
    names = [name for name, _ in specs]
    extra = {n: get_estimator(n, options, **p) for n, p in specs if not estimator_class(n).pipeline_value}
    targets = _overlay_targets(args.images, args.overlay)
    entries: list[dict] = []
    failed = 0
    with Progress(len(args.images), "analyze", enabled=len(args.images) > 1) as bar:
        for path, target in zip(args.images, targets):
            entry: dict = {"path": path}
            try:
                image = _read(path)
            except ImageReadError as exc:
                entry["error"] = getattr(exc, "reason", None) or str(exc)
            else:
                # Without a calibration there is no reference validity: the image's own checks.
                m = measure(image, options, "maq", measurability=measurability)
                if m.error:
                    entry["error"] = m.error
            if "error" not in entry:
                result = m.analysis
                entry.update(result.to_dict(rows=args.rows))
                entry["measurable"] = m.measurable
                entry["measurability"] = m.reason or None
                if extra or names != ["maq"]:
                    entry["estimates"] = {}
                    for name in names:
                        other = m if name not in extra else measure(image, options, extra[name],
                                                                measurability=measurability, facts=m.facts)
                        entry["estimates"][name] = _estimate_entry(other)
                if target is not None:
                    try:
                        save_png(target, render_overlay(result))
                        entry["overlay"] = str(target)
                    except OSError as exc:
                        entry["error"] = f"overlay not written: {exc}"
            if "error" in entry:
                failed += 1
                print(f"blurmeter: {path}: {entry['error']}", file=sys.stderr)
            entries.append(entry)
            bar.advance(failed="error" in entry)
    if args.json:
        doc = {"units": UNITS, "images": entries}
        if names != ["maq"]:
            doc["estimators"] = {n: (extra[n] if n in extra else get_estimator(n, options)).record()
                                 for n in names}
        print(to_json(doc, kind="analyze"))
    else:
        print(_table(entries))
        if names != ["maq"]:
            print()
            print(_estimates_table(entries, names))
        for entry in entries:
            if "overlay" in entry:
                print(f"overlay of {entry['path']} -> {entry['overlay']}")
    return 1 if failed else 0
