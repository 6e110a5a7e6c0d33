"""``blurmeter simulate {dataset,frame,trajectory}``: simulated rig frames and the trajectory model."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from . import CliError
from ._common import add_workers_argument, workers_from_args
from ._output import to_json
from ._progress import Progress

HELP = "render simulated rig frames / datasets and the paper's trajectory figure"

DESCRIPTION = """\
Simulate the paper's rig (a 30 mm black dot on a 0.5 m rod, camera at 1.0 m,
1/60 s exposure, 4200 px/m at the marker: the dot is 126 px across and the blur
is 70 px at 1.0 m/s). See docs/simulation.md.

  dataset OUT     speed sweep in the paper's layout OUT/<v>/<n>.jpg + OUT/manifest.csv
  frame OUT       one frame (.jpg, or .png for a lossless copy)
  trajectory      the illustrative helical-trajectory figure of the paper's section 2.1
"""

DATASET_UNITS = {
    "levels_mps": "m/s (nominal speed of each folder)",
    "px_per_m": "px per metre at the marker plane",
    "exposure_s": "s",
    "dot_diameter_px": "px",
    "blur_px_per_mps": "px of blur per m/s of speed",
    "elapsed_s": "s",
}

FRAME_UNITS = {
    "velocity_requested_mps": "m/s",
    "velocity_mps": "m/s (actual speed during the exposure, after the stability-gate jitter)",
    "blur_px": "px (true blur length along the motion)",
    "marker_xy_px": "px (dot centre at mid-exposure, 0-based, pixel centres on integers)",
}

TRAJECTORY_UNITS = {
    "amplitude": "px (rendering scale 1 px per unit)",
    "omega": "rad per unit of t",
    "velocity": "px per unit of t",
    "duration": "units of t",
    "sigma_px": "px",
    "image_shape": "px (height, width)",
}


def _scene_from_args(args):
    from ..sim import DEFAULT_SCENE, HARSH_SCENE, VARIED_SCENE

    if getattr(args, "scene", "paper") == "varied":
        given = [flag for flag, on in (("--rod", getattr(args, "rod", False)),
                                       ("--no-lcd", getattr(args, "no_lcd", False)),
                                       ("--effects", getattr(args, "effects", "default") != "default")) if on]
        if given:
            raise CliError(f"{', '.join(given)} cannot be combined with --scene varied: the varied rig draws "
                           f"its rod, LCD and camera effects per image (docs/simulation.md §9)")
        if args.quality is not None:
            return VARIED_SCENE.replace(jpeg_quality=(args.quality, args.quality))
        return VARIED_SCENE
    base = {"default": DEFAULT_SCENE, "off": DEFAULT_SCENE.without_effects(),
            "harsh": HARSH_SCENE}[getattr(args, "effects", "default")]
    return base.replace(rod=bool(getattr(args, "rod", False)), lcd=not getattr(args, "no_lcd", False))


def _add_scene_args(p) -> None:
    p.add_argument("--scene", choices=("paper", "varied"), default="paper",
                   help="paper: the paper's rig, the same in every image (default); varied: every image "
                        "draws its own print, card, rod, LCD, lens, light, sensor and JPEG quality within "
                        "documented ranges (docs/simulation.md section 9)")
    p.add_argument("--rod", action="store_true",
                   help="draw the rod below the dot (it reaches the lowest rows of the analysis crop)")
    p.add_argument("--no-lcd", action="store_true", help="leave out the speed-readout LCD")
    p.add_argument("--effects", choices=("default", "off", "harsh"), default="default",
                   help="camera and light effects (flicker, rolling shutter, exposure and focus jitter): "
                        "default strengths, off (the frames of blurmeter 0.1) or harsh (docs/simulation.md)")


def register(subparsers) -> None:
    p = subparsers.add_parser("simulate", help=HELP, description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="simulate_command", metavar="WHAT")
    sub.required = True

    d = sub.add_parser("dataset", help="render a speed sweep in the paper's folder layout",
                       description="Render OUT/<v>/<n>.jpg for every speed level v and n = 1..PER_LEVEL, "
                                   "and OUT/manifest.csv (path,velocity,blur_px,velocity_actual,seed). "
                                   "OUT must be new, empty or an earlier blurmeter dataset. The output "
                                   "does not depend on --workers.")
    d.add_argument("out", metavar="OUT", help="output folder")
    d.add_argument("--levels", default="0:1:0.1",
                   help="speed levels in m/s: start:stop:step (stop included) or a comma list "
                        "(default 0:1:0.1, the paper's 11 levels)")
    d.add_argument("--per-level", type=int, default=10, help="images per level (default 10)")
    d.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    d.add_argument("--quality", type=int, default=None,
                   help="JPEG quality 1..100 (default 92; --scene varied draws it per image unless given)")
    add_workers_argument(d)
    d.add_argument("--json", action="store_true", help="print a machine-readable summary")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_scene_args(d)
    d.set_defaults(func=run_dataset)

    f = sub.add_parser("frame", help="render one frame",
                       description="Render one simulated frame at --velocity (m/s) to OUT "
                                   "(.jpg/.jpeg at --quality, or lossless .png).")
    f.add_argument("out", metavar="OUT", help="output image (.jpg or .png)")
    f.add_argument("--velocity", type=float, required=True, help="marker speed in m/s (>= 0)")
    f.add_argument("--seed", type=int, default=0, help="frame seed (default 0)")
    f.add_argument("--quality", type=int, default=None,
                   help="JPEG quality 1..100 (default 92; --scene varied draws it unless given)")
    f.add_argument("--json", action="store_true", help="print the frame's ground truth as JSON")
    _add_scene_args(f)
    f.set_defaults(func=run_frame)

    t = sub.add_parser("trajectory", help="the paper's illustrative trajectory figure",
                       description="Sample X(t) = (A cos wt - v t, A sin wt, t) (or a superposition of "
                                   "components), render it by Gaussian-kernel accumulation and draw the "
                                   "3-D / 2-D projection figure.")
    t.add_argument("--out", required=True, metavar="FIG.png", help="figure to write (.png)")
    t.add_argument("--image", metavar="IMG.png", default=None,
                   help="also write the accumulated image (8-bit, inverted: dark where samples pile up)")
    t.add_argument("--amplitude", type=float, default=40.0, help="A, px (default 40)")
    t.add_argument("--omega", type=float, default=1.0, help="angular frequency, rad per unit t (default 1)")
    t.add_argument("--velocity", type=float, default=3.0, help="drift v, px per unit t (default 3)")
    t.add_argument("--components", default=None,
                   help="N (N components laid out as in the paper's Appendix D, total radius "
                        "--amplitude, frequencies from --omega to 6x --omega) or a list "
                        "A:omega[:phase],A:omega[:phase],...")
    t.add_argument("--samples", type=int, default=2000, help="number of samples N (default 2000)")
    t.add_argument("--duration", type=float, default=None,
                   help="time span, units of t (default: 4 turns at --omega, 8*pi/omega)")
    t.add_argument("--sigma", type=float, default=1.5, help="kernel sigma, px (default 1.5)")
    t.add_argument("--seed", type=int, default=None, help="seed of the phase offsets with --components N")
    t.add_argument("--json", action="store_true", help="print a machine-readable summary")
    t.set_defaults(func=run_trajectory)


# -- dataset -------------------------------------------------------------------------------------------

def run_dataset(args) -> int:
    from ..sim import SimulationError, check_output_dir, parse_levels, write_dataset

    try:
        levels = parse_levels(args.levels)
        check_output_dir(args.out)
    except SimulationError as exc:
        raise CliError(str(exc)) from None
    args.workers = workers_from_args(args)
    for name, value, low in (("--per-level", args.per_level, 1), ("--seed", args.seed, 0)):
        if value < low:
            raise CliError(f"{name} must be >= {low}, got {value}")
    if args.quality is not None and not 1 <= args.quality <= 100:
        raise CliError(f"--quality must be 1..100, got {args.quality}")
    scene = _scene_from_args(args)
    total = len(levels) * max(args.per_level, 0)
    t0 = time.perf_counter()
    try:
        with Progress(total, "simulate", enabled=not args.quiet) as bar:
            manifest = write_dataset(args.out, levels, args.per_level, seed=args.seed, scene=scene,
                                     quality=args.quality, workers=args.workers, progress=bar.advance)
    except SimulationError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot write the dataset to {args.out}: {exc.strerror or exc}") from None
    elapsed = time.perf_counter() - t0
    out = Path(args.out)
    if args.json:
        print(to_json({
            "units": DATASET_UNITS,
            "out": str(out),
            "manifest": str(manifest),
            "images": total,
            "levels_mps": levels,
            "per_level": args.per_level,
            "seed": args.seed,
            "quality": args.quality if args.quality is not None else (None if args.scene == "varied" else 92),
            "scene": args.scene,
            "workers": args.workers,
            "px_per_m": scene.px_per_m,
            "exposure_s": scene.exposure_s,
            "dot_diameter_px": scene.dot_diameter_px,
            "blur_px_per_mps": scene.blur_px(1.0),
            "elapsed_s": elapsed,
        }, kind="simulate-dataset"))
    else:
        print(f"wrote {total} images ({len(levels)} levels x {args.per_level}) to {out} "
              f"in {elapsed:.1f} s")
        print(f"manifest: {manifest}")
    return 0


# -- frame ---------------------------------------------------------------------------------------------

def _write_image(path: Path, rgb, quality: int) -> None:
    import cv2

    from ..sim import encode_jpeg

    suffix = path.suffix.lower()
    if suffix in (".jpg", ".jpeg"):
        data = encode_jpeg(rgb, quality)
    elif suffix == ".png":
        img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR) if rgb.ndim == 3 else rgb
        ok, buf = cv2.imencode(".png", img)
        if not ok:  # pragma: no cover
            raise CliError(f"cannot encode {path} as PNG")
        data = buf.tobytes()
    else:
        raise CliError(f"{path}: unsupported image type {path.suffix or '(none)'}; use .jpg or .png")
    if path.parent and not path.parent.exists():
        raise CliError(f"cannot write {path}: folder {path.parent} does not exist")
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_bytes(data)
        tmp.replace(path)
    except OSError as exc:
        if tmp.exists():
            tmp.unlink()
        raise CliError(f"cannot write {path}: {exc.strerror or exc}") from None


def run_frame(args) -> int:
    from ..sim import render_frame

    out = Path(args.out)
    if out.suffix.lower() not in (".jpg", ".jpeg", ".png"):
        raise CliError(f"{out}: unsupported image type {out.suffix or '(none)'}; use .jpg or .png")
    if args.quality is not None and not 1 <= args.quality <= 100:
        raise CliError(f"--quality must be 1..100, got {args.quality}")
    if not math.isfinite(args.velocity) or args.velocity < 0:
        raise CliError(f"--velocity must be a speed >= 0 m/s, got {args.velocity}")
    frame = render_frame(args.velocity, seed=args.seed, scene=_scene_from_args(args))
    quality = frame.metadata.get("jpeg_quality", 92 if args.quality is None else args.quality)
    _write_image(out, frame.image, quality)
    if args.json:
        print(to_json({
            "units": FRAME_UNITS,
            "path": str(out),
            "velocity_requested_mps": args.velocity,
            "velocity_mps": frame.velocity_mps,
            "blur_px": frame.blur_px,
            "marker_xy_px": list(frame.marker_xy),
            "seed": args.seed,
            "quality": quality if out.suffix.lower() != ".png" else None,
            "scene": args.scene,
            "params": frame.metadata.get("params"),
        }, kind="simulate-frame"))
    else:
        print(f"wrote {out}: v = {frame.velocity_mps:.4f} m/s, blur = {frame.blur_px:.2f} px, "
              f"dot at ({frame.marker_xy[0]:.1f}, {frame.marker_xy[1]:.1f}) px")
    return 0


# -- trajectory -----------------------------------------------------------------------------------------

def run_trajectory(args) -> int:
    import numpy as np

    from ..sim import trajectory as tr

    for name in ("amplitude", "omega", "velocity", "sigma"):
        if not math.isfinite(getattr(args, name)):
            raise CliError(f"--{name} must be finite")
    if args.sigma <= 0:
        raise CliError(f"--sigma must be > 0 px, got {args.sigma}")
    if args.samples < 2 or args.samples > 2_000_000:
        raise CliError(f"--samples must be 2..2000000, got {args.samples}")
    if args.omega <= 0 and args.duration is None:
        raise CliError("--omega must be > 0 (or give --duration)")
    duration = args.duration if args.duration is not None else 8 * math.pi / args.omega
    if not (math.isfinite(duration) and duration > 0):
        raise CliError(f"--duration must be > 0, got {duration}")
    fig_path = Path(args.out)
    if fig_path.suffix.lower() != ".png":
        raise CliError(f"--out {fig_path}: the figure is written as PNG; use a .png name")
    if args.image is not None and Path(args.image).suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise CliError(f"--image {args.image}: use a .png (or .jpg) name")

    t = tr.sample_times(args.samples, duration / args.samples)
    spec = args.components
    try:
        if spec is None:
            comps = [tr.Component(args.amplitude, args.omega, 0.0)]
            label = f"helix A={args.amplitude:g}, omega={args.omega:g}, v={args.velocity:g}"
        elif spec.strip().isdigit():
            comps = tr.default_components(int(spec), args.amplitude, (args.omega, 6 * args.omega),
                                          seed=args.seed)
            label = f"{len(comps)} components, total A={args.amplitude:g}, v={args.velocity:g}"
        else:
            comps = tr.parse_components(spec)
            label = f"{len(comps)} components, v={args.velocity:g}"
        pts = tr.superpose(comps, t, args.velocity)
        shape, origin = tr.auto_canvas(pts)
        if shape[0] * shape[1] > 40_000_000:
            raise CliError(f"the trajectory spans {shape[1]} x {shape[0]} px; reduce --amplitude, "
                           "--velocity or --duration")
        image = tr.accumulate_image(pts, shape, args.sigma, origin=origin)
        fig = tr.projection_figure(pts, image=image, title=label)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    _write_image(fig_path, fig, 95)
    if args.image is not None:
        peak = image.max() if image.max() > 0 else 1.0
        inv = np.clip(255.0 * (1.0 - image / peak) + 0.5, 0, 255).astype(np.uint8)
        _write_image(Path(args.image), inv, 95)
    if args.json:
        print(to_json({
            "units": TRAJECTORY_UNITS,
            "figure": str(fig_path),
            "image": args.image,
            "components": [{"amplitude": c.amplitude, "omega": c.omega, "phase_rad": c.phase} for c in comps],
            "velocity": args.velocity,
            "samples": args.samples,
            "duration": duration,
            "sigma_px": args.sigma,
            "image_shape": list(shape),
        }, kind="simulate-trajectory"))
    else:
        print(f"wrote {fig_path} ({fig.shape[1]} x {fig.shape[0]} px)"
              + (f" and {args.image} ({shape[1]} x {shape[0]} px)" if args.image else ""))
    return 0


def run(args) -> int:  # pragma: no cover - argparse always dispatches to a sub-command
    return args.func(args)
