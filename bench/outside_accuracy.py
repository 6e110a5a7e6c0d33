"""An outside yardstick: every estimator's accuracy on an independent renderer's rig photographs.

The project's own simulator (``blurmeter.sim``) shares its authors' idea of the
rig; ``render_lab.py`` (``../shared/testkit`` by default, ``--testkit``) was
written from the paper alone. This script renders its profiles (or reuses
rendered sets, ``--reuse PROFILE=DIR``), measures every image with every
estimator, calibrates velocity with the project's own functions
(``calibration.fit_inverse``, ``CalibrationModel``) and prints, per estimator
and profile, side by side with the project's own simulator (the paper scene
and the varied rig, written once as files at the same seed, ``--sim-dir``). Every image is judged by
``blurmeter.measurement.measure``, the project's one verdict:

* LOIO RMSE: leave-one-image-out, degree 2, on 0-1.0 and 0-0.7 m/s, against the
  reference (the manifest's true speed, as the project calibrates since issue 14:
  ``fit_inverse(..., level=nominal)``; ``--velocity nominal``: against the labels);
* LOLO RMSE: leave-one-level-out: each level predicted by a fit on the others
  (the end levels are extrapolations);
* blur RMS: value - true blur length (px), for estimators that measure a length;
* refused: share of images not measurable as ``batch`` judges the folder (their values
  are left out of every fit): each image by ``blurmeter.measurement.measure``, then, for
  ``maq``, against the set's own MAQ validity and marker offsets at each speed
  (``batch.judge_records``); ``refused_image``: by the image's own checks alone;
* PI coverage: share of held-out images (LOLO) whose true speed lies inside the
  model's 95 % prediction interval (1.96 sigma of ``CalibrationModel.estimate_many``);
* bias per level: mean LOIO error (m/s) at each level.

Besides the estimators, two **oracle floors** are calibrated the same way: the manifest's
true blur length (``truth:blur-length``, px; how low any blur estimator can go when
every image has its own exposure: render_lab draws 1/62-1/58 s in ``lab``, 1/66-1/55 s
in ``harsh``) and that length over the image's exposure (``truth:blur/exposure``, px/s;
what is left once the exposure is known). ``maq@auto`` is ``maq`` with
``--crop-center auto`` (its default registration); any spec takes ``@auto``.

Profiles: ``lab`` (the renderer's lab profile, a 62-85 mm card whose edges fall
inside the paper's crop), ``labbig`` (lab with a 110-140 mm card), ``harsh``.
Keep seeds >= 100 for reported figures (docs/evaluation.md §9). Minutes of
work (110 images a profile): never a unit test.

    nice python bench/outside_accuracy.py --reuse lab=DIR --reuse harsh=DIR --json out.json
    nice python bench/outside_accuracy.py --reuse lab=DIR --velocity nominal   # the labels
    nice python bench/outside_accuracy.py --out-root /tmp/outside --seed 100   # renders
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from blurmeter._jsonsafe import clean
from blurmeter.batch import ImageRecord, judge_records
from blurmeter.calibration import CalibrationError, CalibrationModel, fit_inverse
from blurmeter.estimators import estimator_from_spec, estimator_names
from blurmeter.evaluation import SETTINGS
from blurmeter.imageio import read_image
from blurmeter.measurement import measure
from blurmeter.pipeline import PipelineOptions, resolve_options

REPO = Path(__file__).resolve().parent.parent
PROFILES = {
    "lab": ["--profile", "lab"],
    "labbig": ["--profile", "lab", "--card-w-mm", "110:140", "--card-h-mm", "110:140"],
    "harsh": ["--profile", "harsh"],
}
SIM_SCENES = {"sim-paper": "default", "sim-varied": "varied"}
Z95 = 1.959964
PI_SIGMA_NOTE = "95 % = 1.96 x the model's 1-sigma prediction uncertainty"
#: What no estimator measures: the renderer's truth, calibrated like an estimator's values.
ORACLES = {
    "truth:blur-length": ("px", "the manifest's true blur length"),
    "truth:blur/exposure": ("px/s", "the true blur length over the image's own exposure"),
}
AUTO = "@auto"
DEFAULT_ESTIMATORS = [*estimator_names(), "maq" + AUTO]


def parse_spec(spec: str):
    """``(estimator, options)`` of a bench spec: an estimator spec, ``@auto`` for --crop-center auto."""
    base, auto = (spec[:-len(AUTO)], True) if spec.endswith(AUTO) else (spec, False)
    options = resolve_options("reference", crop_center="auto") if auto else PipelineOptions()
    return estimator_from_spec(base, options), options


def _exposure_s(row: dict, default: float) -> float:
    """The image's exposure (render_lab writes ``exposure_s=`` into ``effects``)."""
    m = re.search(r"(?:^|;)exposure_s=([0-9.eE+-]+)", row.get("effects") or "")
    return float(m.group(1)) if m else default


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# -- data sets --------------------------------------------------------------------------------------

def render_outside(testkit: Path, out: Path, profile: str, seed: int, levels: str, per_level: int,
                   jobs: int) -> Path:
    script = testkit / "render_lab.py"
    if not script.is_file():
        raise SystemExit(f"error: {script} not found (give the testkit folder with --testkit, or --reuse sets)")
    if (out / "manifest.csv").is_file():
        log(f"[{profile}] reusing {out} (manifest present)")
        return out
    cmd = [sys.executable, str(script), str(out), "--levels", levels, "--per-level", str(per_level),
           "--seed", str(seed), "--jobs", str(jobs)] + PROFILES[profile]
    log(f"[{profile}] rendering: {' '.join(cmd)}")
    t0 = time.monotonic()
    subprocess.run(cmd, check=True)
    log(f"[{profile}] rendered in {time.monotonic() - t0:.0f} s")
    return out


def measure_folder(folder: Path, name: str, estimators: list[str], columns=("actual_velocity", "blur_length_px"),
                   source: str | None = None, exposure_s: float = math.nan) -> dict:
    """Measure every image of a set with a manifest (render_lab's, or blurmeter's with ``columns``).

    ``exposure_s``: the exposure of images whose manifest does not give their own (the
    simulator's fixed one)."""
    manifest = folder / "manifest.csv"
    try:
        rows = list(csv.DictReader(manifest.open(encoding="utf-8")))
    except OSError as exc:
        raise SystemExit(f"error: cannot read {manifest}: {exc.strerror or exc}") from None
    missing = {"path", "velocity", *columns} - set(rows[0] if rows else ())
    if missing:
        raise SystemExit(f"error: {manifest} lacks the columns {', '.join(sorted(missing))}")
    ests = {spec: parse_spec(spec) for spec in estimators}
    data = _empty(name, source or str(folder), [*ests, *ORACLES])
    data["image_measurable"] = {spec: [] for spec in ests}
    records = {spec: [] for spec in ests}
    t0 = time.monotonic()
    for i, row in enumerate(rows, 1):
        img = read_image(folder / row["path"])
        data["velocity"].append(float(row["velocity"]))
        data["velocity_actual"].append(float(row[columns[0]]))
        data["blur_px"].append(float(row[columns[1]]))
        exposure = _exposure_s(row, exposure_s)
        for spec, value in (("truth:blur-length", data["blur_px"][-1]),
                            ("truth:blur/exposure", data["blur_px"][-1] / exposure)):
            data["values"][spec].append(value)
            data["measurable"][spec].append(math.isfinite(value))
            data["reasons"][spec].append("" if math.isfinite(value) else "no exposure in the manifest")
        for spec, (est, options) in ests.items():
            # The value and the project's one verdict (every guard), with the spec's crop.
            r = measure(img, options, estimator=est)
            data["values"][spec].append(r.value)
            data["image_measurable"][spec].append(bool(r.measurable))
            records[spec].append(ImageRecord.of_measurement(r, row["path"], float(row["velocity"])))
        if i % 22 == 0 or i == len(rows):
            log(f"[{name}] measured {i}/{len(rows)} images, {time.monotonic() - t0:.0f} s")
    for spec, recs in records.items():
        # As batch judges a folder: each image alone, then (maq) against the set's own MAQ
        # validity and its marker offsets at each speed.
        judge_records(recs)
        data["measurable"][spec] = [r.usable for r in recs]
        data["reasons"][spec] = ["" if r.usable else (r.reason or r.error or "not measurable").removeprefix("not measurable: ")
                                  for r in recs]
    return data


def sim_folder(root: Path, name: str, seed: int, levels: list[float], per_level: int) -> Path:
    """Write (once) the project simulator's set as files: the same frames as the in-memory sweep."""
    from blurmeter.sim import write_dataset

    setting = SETTINGS[SIM_SCENES[name]]
    folder = root / f"{name}_s{seed}"
    if not (folder / "manifest.csv").is_file():
        total = len(levels) * per_level
        done = [0]
        t0 = time.monotonic()

        def tick():
            done[0] += 1
            if done[0] % 22 == 0 or done[0] == total:
                log(f"[{name}] rendered {done[0]}/{total} frames, {time.monotonic() - t0:.0f} s")

        quality = None if name == "sim-varied" else setting.jpeg_quality
        write_dataset(folder, levels, per_level, seed=seed, scene=setting.scene, quality=quality, progress=tick)
    return folder


def _empty(name: str, source: str, ests) -> dict:
    return {"name": name, "source": source, "velocity": [], "velocity_actual": [], "blur_px": [],
            "values": {s: [] for s in ests}, "measurable": {s: [] for s in ests}, "reasons": {s: [] for s in ests}}


# -- figures ----------------------------------------------------------------------------------------

def _loio(v, x, max_v, nominal):
    try:
        return fit_inverse(v, x, degree=2, max_velocity=max_v, level=nominal)
    except CalibrationError:
        return None


def _lolo(v, v_act, x, max_v, pipeline, nominal):
    """Leave-one-level-out: predictions (scored against ``v``, the fit's own velocity) and
    95 % intervals (against the true speed) of every held-out image."""
    keys = np.round(nominal, 9)
    inside = keys <= (max_v + 1e-9 if max_v is not None else np.inf)
    err, covered = [], []
    for level in np.unique(keys[inside]):
        train = inside & (keys != level)
        test = inside & (keys == level) & np.isfinite(x)
        if not test.any():
            continue
        try:
            fit = fit_inverse(v[train], x[train], degree=2, level=nominal[train])
        except CalibrationError:
            continue
        model = CalibrationModel.from_fit(fit, pipeline)
        est = model.estimate_many(x[test])
        err.extend(est.velocity_mps - v[test])
        half = Z95 * est.uncertainty_mps
        covered.extend(np.abs(est.velocity_mps - v_act[test]) <= half)
    err = np.asarray(err, dtype=float)
    ok = np.isfinite(err)
    rmse = float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else math.nan
    cov = float(np.mean(covered)) if covered else math.nan
    return rmse, cov


def _is_length(spec: str) -> bool:
    """Whether the values are a blur length comparable with the manifest's (px, not the MAQ)."""
    if spec in ORACLES:
        return False
    est = parse_spec(spec)[0]
    return est.unit == "px" and not est.pipeline_value


def figures(data: dict, spec: str, velocity: str = "reference") -> dict:
    """Every figure of one estimator (or oracle) on one set; ``velocity``: ``"reference"``
    calibrates on and scores against each image's true speed, grouped by its nominal level
    (the project's default since issue 14), ``"nominal"`` on the labels."""
    pipeline = PipelineOptions()
    nominal = np.asarray(data["velocity"], dtype=float)
    v_act = np.asarray(data["velocity_actual"], dtype=float)
    v = v_act if velocity == "reference" else nominal
    blur = np.asarray(data["blur_px"], dtype=float)
    raw = np.asarray(data["values"][spec], dtype=float)
    ok = np.asarray(data["measurable"][spec], dtype=bool)
    x = np.where(ok, raw, math.nan)
    out = {"n_images": int(v.size), "n_refused": int((~ok).sum()), "refused": float(np.mean(~ok))}
    if spec in data.get("image_measurable", {}):
        # Refused by the image's own checks alone (measure()), before the set-level ones of batch.
        out["refused_image"] = float(np.mean(~np.asarray(data["image_measurable"][spec], dtype=bool)))
    reasons = {}
    for r in data["reasons"][spec]:
        if r:
            key = re.sub(r"-?\d+(?:[.,–-]\d+)*", "#", r.split(":")[0])[:100]
            reasons[key] = reasons.get(key, 0) + 1
    out["refusal_reasons"] = dict(sorted(reasons.items(), key=lambda kv: -kv[1])[:3])
    for tag, max_v in (("full", None), ("07", 0.7)):
        fit = _loio(v, x, max_v, nominal)
        out[f"loio_rmse_{tag}_mps"] = fit.cv_rmse if fit else math.nan
        if tag == "full":
            out["r2_full"] = fit.r2 if fit else math.nan
            bias = {}
            if fit is not None:
                keys = np.round(nominal[np.isfinite(v) & np.isfinite(x)], 9)   # fit_inverse's CV order
                for level in np.unique(keys):
                    e = (fit.cv_predicted - fit.cv_true)[keys == level]
                    e = e[np.isfinite(e)]
                    bias[f"{level:.1f}"] = float(e.mean()) if e.size else math.nan
            out["bias_per_level_mps"] = bias
        rmse, cov = _lolo(v, v_act, x, max_v, pipeline, nominal)
        out[f"lolo_rmse_{tag}_mps"] = rmse
        if tag == "full":
            out["pi95_coverage"] = cov
    if _is_length(spec):
        good = np.isfinite(x)
        out["blur_rms_px"] = float(np.sqrt(np.mean((x[good] - blur[good]) ** 2))) if good.any() else math.nan
        out["blur_max_px"] = float(np.max(np.abs(x[good] - blur[good]))) if good.any() else math.nan
    return out


# -- printing ---------------------------------------------------------------------------------------

METRICS = [
    ("refused", "refused (share of images, measurable=no, as batch judges the set)", "{:7.0%}"),
    ("refused_image", "refused by each image's own checks alone (measure(), before the set-level ones)", "{:7.0%}"),
    ("loio_rmse_full_mps", "LOIO RMSE 0-1.0 m/s (m/s)", "{:7.4f}"),
    ("loio_rmse_07_mps", "LOIO RMSE 0-0.7 m/s (m/s)", "{:7.4f}"),
    ("lolo_rmse_full_mps", "LOLO RMSE 0-1.0 m/s (m/s)", "{:7.4f}"),
    ("lolo_rmse_07_mps", "LOLO RMSE 0-0.7 m/s (m/s)", "{:7.4f}"),
    ("blur_rms_px", "blur length - truth, RMS (px)", "{:7.2f}"),
    ("pi95_coverage", f"LOLO prediction-interval coverage ({PI_SIGMA_NOTE})", "{:7.0%}"),
]


def _cell(value, fmt):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return f"{'-':>7s}"
    return fmt.format(value)


def print_tables(results: dict, sets: list[str], estimators: list[str], markdown: bool) -> None:
    width = max(12, *(len(e) for e in estimators))
    for key, title, fmt in METRICS:
        print(f"\n{title}")
        if markdown:
            print("| estimator | " + " | ".join(sets) + " |")
            print("|---|" + "---:|" * len(sets))
        else:
            print(f"{'estimator':{width}s} " + " ".join(f"{s:>10s}" for s in sets))
        for e in estimators:
            cells = [_cell(results[s][e].get(key), fmt).strip() for s in sets]
            if markdown:
                print(f"| {e} | " + " | ".join(cells) + " |")
            else:
                print(f"{e:{width}s} " + " ".join(f"{c:>10s}" for c in cells))
    print("\nbias per level (mean LOIO error, mm/s), 0.0 ... 1.0 m/s")
    for s in sets:
        for e in estimators:
            b = results[s][e].get("bias_per_level_mps") or {}
            cells = [f"{1000 * b[k]:+5.0f}" if math.isfinite(b[k]) else "    -" for k in sorted(b, key=float)]
            print(f"{s:11s} {e:{width}s} " + (" ".join(cells) or "(no fit)"))
    print("\nmost common refusal reasons")
    for s in sets:
        for e in estimators:
            for reason, n in results[s][e]["refusal_reasons"].items():
                print(f"{s:11s} {e:{width}s} {n:4d}  {reason}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--testkit", type=Path, default=REPO.parent / "shared" / "testkit",
                    help="folder holding render_lab.py (default ../shared/testkit next to the repository)")
    ap.add_argument("--reuse", action="append", default=[], metavar="PROFILE=DIR",
                    help="measure an already rendered set instead of rendering PROFILE (repeatable)")
    ap.add_argument("--profiles", nargs="+", default=list(PROFILES), choices=list(PROFILES))
    ap.add_argument("--out-root", type=Path, default=REPO / "runs" / "outside",
                    help="where rendered sets go (as <profile>_s<seed>; default runs/outside)")
    ap.add_argument("--seed", type=int, default=100, help="render seed of the outside sets and the simulator (>= 100 for reported figures)")
    ap.add_argument("--levels", default="0.0:1.0:0.1")
    ap.add_argument("--per-level", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=1, help="render_lab worker processes")
    ap.add_argument("--sim", nargs="*", default=list(SIM_SCENES), choices=list(SIM_SCENES),
                    help="the project's own simulator scenes to add (default both; none: --sim)")
    ap.add_argument("--sim-dir", type=Path, default=None,
                    help="write the simulator's sets here once (as files, <scene>_s<seed>) and measure them from "
                         "there, so later runs skip the rendering (default: --out-root)")
    ap.add_argument("--estimators", nargs="+", default=DEFAULT_ESTIMATORS, metavar="NAME[:KEY=VALUE,...][@auto]",
                    help="estimator specs; @auto measures with --crop-center auto (default: every estimator "
                         "and maq@auto)")
    ap.add_argument("--velocity", choices=("reference", "nominal"), default="reference",
                    help="calibrate on and score against each image's true speed (reference, the project's "
                         "default) or the level labels (nominal, the tables before issue 15)")
    ap.add_argument("--json", type=Path, default=None, help="write every figure to this JSON file")
    ap.add_argument("--markdown", action="store_true", help="print the tables as Markdown")
    args = ap.parse_args(argv)
    for spec in args.estimators:
        try:
            parse_spec(spec)
        except ValueError as exc:
            ap.error(f"--estimators {spec!r}: {exc}")
    reuse = {}
    for item in args.reuse:
        name, sep, folder = item.partition("=")
        if not sep or name not in PROFILES:
            ap.error(f"--reuse {item!r}: use PROFILE=DIR with PROFILE one of {', '.join(PROFILES)}")
        reuse[name] = Path(folder)
    if args.seed < 100:
        log(f"note: seed {args.seed} < 100 is a development seed; report figures from seeds >= 100")
    from blurmeter.sim import parse_levels

    levels = parse_levels(args.levels)
    datasets = []
    for profile in args.profiles:
        folder = reuse.get(profile)
        if folder is None:
            folder = render_outside(args.testkit, args.out_root / f"{profile}_s{args.seed}", profile, args.seed,
                                    args.levels, args.per_level, args.jobs)
        datasets.append(measure_folder(folder, profile, args.estimators))
    for name in args.sim:
        # Written as files once and read back like the outside sets: one reading path, one verdict.
        folder = sim_folder(args.sim_dir or args.out_root, name, args.seed, levels, args.per_level)
        scene = SETTINGS[SIM_SCENES[name]].scene
        datasets.append(measure_folder(folder, name, args.estimators, ("velocity_actual", "blur_px"),
                                       f"blurmeter.sim {SETTINGS[SIM_SCENES[name]].name} scene, seed {args.seed} "
                                       f"({folder})", exposure_s=scene.exposure_s))
    log("fitting (LOIO, LOLO, intervals) ...")
    rows = [*args.estimators, *ORACLES]
    results = {d["name"]: {e: figures(d, e, args.velocity) for e in rows} for d in datasets}
    sets = [d["name"] for d in datasets]
    labels = ("reference speed (the manifest's true speed, grouped by level)" if args.velocity == "reference"
              else "nominal labels")
    print(f"outside yardstick, seed {args.seed}, {args.per_level} images/level, degree 2, {labels}; "
          f"sets: " + "; ".join(f"{d['name']} = {d['source']}" for d in datasets))
    print_tables(results, sets, rows, args.markdown)
    if args.json is not None:
        doc = {"seed": args.seed, "per_level": args.per_level, "levels_mps": levels, "velocity": args.velocity,
               "oracles": {k: {"unit": u, "what": w} for k, (u, w) in ORACLES.items()},
               "sources": {d["name"]: d["source"] for d in datasets}, "results": results,
               "machine": os.uname().nodename, "date": time.strftime("%Y-%m-%d %H:%M %Z")}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(clean(doc), indent=1) + "\n",
                             encoding="utf-8")
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
