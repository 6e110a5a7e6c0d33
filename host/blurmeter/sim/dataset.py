"""Simulated datasets in the paper's layout: ``OUT/<v>/<n>.jpg`` plus ``OUT/manifest.csv``.

The paper stores its 110 JPEGs in one folder per speed level (``0.0`` …
``1.0``), ten per folder. :func:`write_dataset` renders the same layout with
:func:`blurmeter.sim.render_frame` and adds a manifest with the ground truth of
every image. Each image's seed is derived from (dataset seed, level index,
image number) alone, so the output is byte-identical whatever the number of
worker processes.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from concurrent.futures import ThreadPoolExecutor, as_completed
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .render import encode_jpeg, render_frame
from .scene import SceneConfig
from .varied import VariedScene

MANIFEST_NAME = "manifest.csv"
MANIFEST_COLUMNS = ("path", "velocity", "blur_px", "velocity_actual", "seed")
#: A varied-rig dataset adds the marker's true centre, the drawn JPEG quality and every drawn value (JSON).
VARIED_MANIFEST_COLUMNS = MANIFEST_COLUMNS + ("marker_x", "marker_y", "jpeg_quality", "params")
#: Written first, so an interrupted run is still recognised as a blurmeter dataset.
MARKER_NAME = ".blurmeter-dataset"
_MAX_LEVELS = 10_000
_MAX_DECIMALS = 6


class SimulationError(ValueError):
    """Bad dataset request (levels, counts, or an output folder that must not be touched)."""


# -- levels -------------------------------------------------------------------------------------------

def _decimal(token: str, spec: str) -> Decimal:
    try:
        value = Decimal(token.strip())
    except InvalidOperation:
        raise SimulationError(f"bad level {token.strip()!r} in {spec!r}: not a number") from None
    if not value.is_finite():
        raise SimulationError(f"bad level {token.strip()!r} in {spec!r}: must be finite")
    return value


def parse_levels(spec: str) -> list[float]:
    """Parse a speed-level specification (m/s).

    Parameters
    ----------
    spec : str
        ``"start:stop:step"`` (stop included when it lies on the grid; decimal
        arithmetic, so ``"0:1:0.1"`` gives exactly 0.0, 0.1, …, 1.0), a comma
        list ``"0,0.5,1"``, or a single value ``"0.3"``.

    Returns
    -------
    list of float
        The levels, in m/s.

    Raises
    ------
    SimulationError
        On malformed specs, negative or duplicate levels, a step <= 0, a stop
        below the start, or more than 10 000 levels.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise SimulationError("empty level specification; use e.g. 0:1:0.1 or 0,0.5,1")
    text = spec.strip()
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise SimulationError(f"bad level range {spec!r}: use start:stop:step, e.g. 0:1:0.1")
        start, stop, step = (_decimal(p, spec) for p in parts)
        if step <= 0:
            raise SimulationError(f"bad level range {spec!r}: step must be > 0")
        if stop < start:
            raise SimulationError(f"bad level range {spec!r}: stop is below start")
        count = int((stop - start) / step) + 1
        if count > _MAX_LEVELS:
            raise SimulationError(f"level range {spec!r} gives {count} levels (at most {_MAX_LEVELS})")
        values = [start + i * step for i in range(count)]
    else:
        values = [_decimal(p, spec) for p in text.split(",")]
    levels = [float(v) for v in values]
    _check_levels(levels, spec)
    return levels


def _check_levels(levels: list[float], what) -> None:
    if not levels:
        raise SimulationError(f"no speed levels in {what!r}")
    if len(levels) > _MAX_LEVELS:
        raise SimulationError(f"{len(levels)} levels given (at most {_MAX_LEVELS})")
    for v in levels:
        if not math.isfinite(v) or v < 0:
            raise SimulationError(f"speed level {v!r} in {what!r} must be a finite speed >= 0 m/s")
    names = level_folder_names(levels)
    seen = {}
    for v, name in zip(levels, names):
        if name in seen:
            raise SimulationError(f"duplicate speed level {v!r} in {what!r}")
        seen[name] = v


def _decimals_needed(levels: Iterable[float]) -> int:
    for d in range(1, _MAX_DECIMALS + 1):
        if all(abs(round(v, d) - v) < 1e-9 for v in levels):
            return d
    return _MAX_DECIMALS


def level_folder_names(levels: Iterable[float]) -> list[str]:
    """Folder name of each level: fixed decimals, as few as the levels need (at least 1).

    >>> level_folder_names([0, 0.1, 1])
    ['0.0', '0.1', '1.0']
    >>> level_folder_names([0, 0.25])
    ['0.00', '0.25']
    """
    levels = [float(v) for v in levels]
    d = _decimals_needed(levels)
    return [f"{v:.{d}f}" for v in levels]


def image_seed(seed: int, level_index: int, n: int) -> int:
    """Seed of image ``n`` (1-based) of level ``level_index`` (0-based) in a dataset seeded ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(level_index), int(n)]).generate_state(1)[0])


# -- output folder ----------------------------------------------------------------------------------

def read_manifest(path) -> list[dict]:
    """Rows of a dataset manifest as dicts (values as strings), checking its header.

    Raises
    ------
    SimulationError
        If the file is missing or its header is neither ``path,velocity,blur_px,velocity_actual,seed``
        nor that plus ``marker_x,marker_y,jpeg_quality,params`` (a varied-rig dataset).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SimulationError(f"cannot read manifest {path}: {exc.strerror or exc}") from None
    reader = csv.DictReader(io.StringIO(text))
    if tuple(reader.fieldnames or ()) not in (MANIFEST_COLUMNS, VARIED_MANIFEST_COLUMNS):
        raise SimulationError(f"{path} is not a blurmeter manifest: header must be "
                           f"{','.join(MANIFEST_COLUMNS)}")
    return list(reader)


def _previous_paths(out: Path) -> list[str] | None:
    """Relative image paths of an earlier blurmeter dataset in ``out``; None if ``out`` is foreign."""
    manifest = out / MANIFEST_NAME
    if manifest.is_file():
        try:
            return [row["path"] for row in read_manifest(manifest)]
        except SimulationError:
            return None
    if (out / MARKER_NAME).is_file():
        return []
    return None


def check_output_dir(out_dir) -> list[str]:
    """Check that a dataset may be written to ``out_dir``, changing nothing.

    Returns
    -------
    list of str
        Image paths of the earlier blurmeter dataset found there (empty for a
        new or empty folder).

    Raises
    ------
    SimulationError
        If ``out_dir`` is a file, or a non-empty folder that is not a blurmeter dataset.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SimulationError(f"output {out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        previous = _previous_paths(out)
        if previous is None:
            raise SimulationError(f"refusing to write into {out}: the directory is not empty and is not a "
                               f"blurmeter dataset (no {MANIFEST_NAME} with columns "
                               f"{','.join(MANIFEST_COLUMNS)}); choose an empty or new directory")
        return previous
    return []


def _prepare_out(out: Path) -> list[str]:
    previous = check_output_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    return previous


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# -- writing ------------------------------------------------------------------------------------------

def _render_one(job: tuple) -> dict:
    out, rel, level, seed, scene, quality = job
    frame = render_frame(level, seed=seed, scene=scene)
    quality = frame.metadata.get("jpeg_quality", quality)
    target = Path(out) / rel
    _atomic_write(target, encode_jpeg(frame.image, quality))
    row = {"path": rel, "blur_px": frame.blur_px, "velocity_actual": frame.velocity_mps, "seed": seed}
    if isinstance(scene, VariedScene):
        row.update(marker_x=frame.marker_xy[0], marker_y=frame.marker_xy[1], jpeg_quality=quality,
                   params=json.dumps(frame.metadata["params"], sort_keys=True, separators=(",", ":")))
    return row


def write_dataset(out_dir, levels, per_level: int, *, seed: int, scene: SceneConfig | VariedScene | None = None,
                  quality: int | None = None, workers: int = 1, progress: Callable[[], object] | None = None) -> Path:
    """Render a simulated dataset in the paper's folder layout.

    Parameters
    ----------
    out_dir : path-like
        Output folder. Created if missing; must be empty or an earlier
        blurmeter dataset (whose images listed in its manifest are replaced
        or removed; other files in it are left alone).
    levels : sequence of float
        Nominal speed levels in m/s (see :func:`parse_levels`).
    per_level : int
        Images per level; files are ``<level>/1.jpg`` … ``<level>/<per_level>.jpg``.
    seed : int
        Dataset seed (>= 0); image seeds come from :func:`image_seed`.
    scene : SceneConfig or VariedScene, optional
        Rig and camera parameters (default: the paper's rig). A
        :class:`~blurmeter.sim.varied.VariedScene` draws a rig per image and
        its manifest gains ``marker_x``, ``marker_y`` (px, mid-exposure),
        ``jpeg_quality`` and ``params`` (every drawn value, JSON).
    quality : int, optional
        JPEG quality 1..100: 92 by default; a varied scene draws it per image
        unless it is given (which fixes it, the other draws unchanged).
    workers : int
        Rendering threads (1 renders in the calling thread). The output does
        not depend on it.
    progress : callable, optional
        Called with no arguments once per image written.

    Returns
    -------
    pathlib.Path
        The manifest ``out_dir/manifest.csv`` with columns ``path`` (relative,
        POSIX), ``velocity`` (nominal level, m/s, as the folder name),
        ``blur_px`` (true blur length, px), ``velocity_actual`` (m/s) and
        ``seed`` (the image's seed).

    Raises
    ------
    SimulationError
        On bad arguments or an output folder that must not be written into.
    """
    try:
        levels = [float(v) for v in levels]
    except (TypeError, ValueError):
        raise SimulationError(f"levels must be numbers in m/s, got {levels!r}") from None
    _check_levels(levels, levels)
    for name, value, low in (("per_level", per_level, 1), ("workers", workers, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise SimulationError(f"{name} must be an integer >= {low}, got {value!r}")
    if quality is not None and (isinstance(quality, bool) or not isinstance(quality, (int, np.integer))
                                or not 1 <= quality <= 100):
        raise SimulationError(f"JPEG quality must be an integer 1..100, got {quality!r}")
    if scene is not None and not isinstance(scene, (SceneConfig, VariedScene)):
        raise SimulationError(f"scene must be a SceneConfig or a VariedScene, got {type(scene).__name__}")
    varied = isinstance(scene, VariedScene)
    if varied and quality is not None:
        scene = scene.replace(jpeg_quality=(int(quality), int(quality)))
    quality = 92 if quality is None else int(quality)

    out = Path(out_dir)
    previous = _prepare_out(out)
    (out / MARKER_NAME).write_text("blurmeter simulated dataset; see manifest.csv\n", encoding="utf-8")
    names = level_folder_names(levels)
    jobs = []
    nominal = {}
    for li, (level, name) in enumerate(zip(levels, names)):
        (out / name).mkdir(exist_ok=True)
        for n in range(1, per_level + 1):
            rel = f"{name}/{n}.jpg"
            nominal[rel] = name
            jobs.append((str(out), rel, level, image_seed(seed, li, n), scene, quality))

    rows = {}
    if workers == 1 or len(jobs) == 1:
        for job in jobs:
            row = _render_one(job)
            rows[row["path"]] = row
            if progress is not None:
                progress()
    else:
        # Threads, not processes: the heavy work (NumPy on arrays, OpenCV, JPEG)
        # releases the GIL, and threads start instantly and never inherit locks.
        pool = ThreadPoolExecutor(max_workers=min(workers, len(jobs)))
        try:
            futures = [pool.submit(_render_one, job) for job in jobs]
            for fut in as_completed(futures):
                row = fut.result()
                rows[row["path"]] = row
                if progress is not None:
                    progress()
        except BaseException:
            # Ctrl-C or a failed image: drop the queued images instead of rendering them all.
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown(wait=True)

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(VARIED_MANIFEST_COLUMNS if varied else MANIFEST_COLUMNS)
    for job in jobs:
        row = rows[job[1]]
        cells = [row["path"], nominal[row["path"]], f"{row['blur_px']:.4f}", f"{row['velocity_actual']:.5f}",
                 row["seed"]]
        if varied:
            cells += [f"{row['marker_x']:.3f}", f"{row['marker_y']:.3f}", row["jpeg_quality"], row["params"]]
        writer.writerow(cells)
    manifest = out / MANIFEST_NAME
    _atomic_write(manifest, buf.getvalue().encode("utf-8"))
    _remove_stale(out, previous, set(rows))
    return manifest


_REL_IMAGE = re.compile(r"^[^/\\]+/[0-9]+\.jpg$")


def _remove_stale(out: Path, previous: list[str], current: set[str]) -> None:
    """Delete images of the earlier dataset that the new manifest no longer lists."""
    for rel in previous:
        if rel in current or not _REL_IMAGE.match(rel) or ".." in rel:
            continue
        path = out / rel
        if path.is_file():
            path.unlink()
        folder = path.parent
        if folder != out and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
