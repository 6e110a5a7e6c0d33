"""Whether a change left an estimator's values alone: every value, detail and verdict of
``measurement.measure()`` on the same frames, from another source tree and from this one.

A speed-up that should not change a number (docs/estimators.md, blur-length's cost) is judged
here, not by eye. Run ``python bench/estimator_identity.py --before /tmp/old/host`` where
``/tmp/old`` is e.g. ``git archive BASE host | tar -x -C /tmp/old`` (copy the compiled kernels,
``host/blurmeter/pipeline/_ckernels*.so``, into it, or its grey conversion is numpy's). Frames:
the project's simulator (default scene, the harsh scene, both under 85 % flicker at 1/55 s with a
20 ms rolling shutter; speeds 0-1 m/s) and, with ``--testkit DIR``, every ``--every``-th image of
an outside renderer's set (its ``manifest.csv``). Prints the largest differences; exit code 1
where a verdict, a reason or a detail's kind differs or a value moves by more than ``--tol`` px.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _frames(per_scene: int, testkits, every: int):
    """(label, image) of every frame measured."""
    from blurmeter.imageio import read_image
    from blurmeter.sim import DEFAULT_SCENE, HARSH_SCENE, render_frame

    def strong(scene):
        return scene.replace(flicker_depth=0.85, exposure_s=1 / 55, rolling_shutter_line_s=20e-3 / 1600)

    scenes = {"default": DEFAULT_SCENE, "harsh": HARSH_SCENE, "default-strong": strong(DEFAULT_SCENE),
              "harsh-strong": strong(HARSH_SCENE)}
    out = []
    for j, (name, scene) in enumerate(scenes.items()):
        for i in range(per_scene):
            out.append((f"{name}/{i}", render_frame((i % 11) / 10, seed=1000 * (j + 1) + i, scene=scene).image))
    for folder in testkits:
        folder = Path(folder)
        with open(folder / "manifest.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        for row in rows[::every]:
            out.append((f"{folder.name}/{row['path']}", read_image(folder / row["path"])))
    return out


def _dump(estimator: str, frames_file: str, out_file: str) -> None:
    from blurmeter.measurement import measure

    with open(frames_file, "rb") as fh:
        frames = pickle.load(fh)
    rows = []
    for label, image in frames:
        m = measure(image, estimator=estimator)
        reading = m.reading
        details = dict(reading.details) if reading is not None else {}
        rows.append((label, m.value, m.measurable, m.reason, details))
    with open(out_file, "wb") as fh:
        pickle.dump(rows, fh)


def _numbers(value):
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return None
    if isinstance(value, (int, float)):
        return [float(value)]
    if isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    return None


def _compare(before, after, tol: float) -> int:
    worst_value = worst_detail = 0.0
    problems = []
    for (label, v0, ok0, why0, d0), (label1, v1, ok1, why1, d1) in zip(before, after):
        assert label == label1
        if (ok0, why0) != (ok1, why1):
            problems.append(f"{label}: verdict {ok0} {why0!r} -> {ok1} {why1!r}")
        if math.isfinite(v0) or math.isfinite(v1):
            worst_value = max(worst_value, abs(v0 - v1) if math.isfinite(v0) and math.isfinite(v1) else math.inf)
        if set(d0) != set(d1):
            problems.append(f"{label}: details {sorted(set(d0) ^ set(d1))}")
        for key in set(d0) & set(d1):
            a, b = _numbers(d0[key]), _numbers(d1[key])
            if a is None or b is None or len(a) != len(b):
                if d0[key] != d1[key]:
                    problems.append(f"{label}: {key} {d0[key]!r} -> {d1[key]!r}")
                continue
            for x, y in zip(a, b):
                if not (math.isnan(x) and math.isnan(y)):
                    worst_detail = max(worst_detail, abs(x - y))
    measurable = sum(1 for row in before if row[2])
    print(f"{len(before)} frames ({measurable} measurable): max |delta value| {worst_value:.3g}, "
          f"max |delta detail| {worst_detail:.3g}, {len(problems)} other differences")
    for p in problems[:20]:
        print("  " + p)
    return 0 if not problems and worst_value <= tol else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", required=True, help="the other tree's package folder (holds blurmeter/)")
    ap.add_argument("--estimator", default="blur-length")
    ap.add_argument("--per-scene", type=int, default=40, help="simulated frames per scene (four scenes)")
    ap.add_argument("--testkit", action="append", default=[], help="an outside renderer's set (repeatable)")
    ap.add_argument("--every", type=int, default=5, help="every n-th image of each --testkit set")
    ap.add_argument("--tol", type=float, default=1e-6, help="largest value change accepted (px)")
    ap.add_argument("--_dump", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._dump:
        _dump(args.estimator, *args._dump)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        frames_file = os.path.join(tmp, "frames.pkl")
        with open(frames_file, "wb") as fh:
            pickle.dump(_frames(args.per_scene, args.testkit, args.every), fh)
        results = []
        for name, path in (("before", args.before), ("after", str(HERE.parent / "host"))):
            out = os.path.join(tmp, f"{name}.pkl")
            env = dict(os.environ, PYTHONPATH=path)
            subprocess.run([sys.executable, __file__, "--before", path, "--estimator", args.estimator,
                            "--_dump", frames_file, out], check=True, env=env)
            with open(out, "rb") as fh:
                results.append(pickle.load(fh))
    return _compare(*results, args.tol)


if __name__ == "__main__":
    raise SystemExit(main())
