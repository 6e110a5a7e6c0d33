"""Finding the images of a calibration dataset and the velocity of each.

Three layouts are recognised (method spec §2):

``manifest``
    A ``manifest.csv`` with at least the columns ``path`` and ``velocity``
    (m/s); every other column is kept per item as a string in ``extra``.
    Relative paths are resolved against the manifest's folder. A path given
    directly to a ``.csv`` file is a manifest, and a ``manifest.csv`` in the
    given folder takes precedence over the other layouts.
``speed-folders``
    ``<root>/<v>/*.jpg``: the paper's velocity dataset, 11 folders named by
    velocity in m/s (``0.0`` ... ``1.0``; a unit suffix ``mps``/``m_s``/``ms``
    is accepted). Velocity comes from the folder name.
``velocity-files``
    ``<set>/<v>.jpg``: the authors' script layout, one image per velocity,
    velocity = the leading run of digits and dots of the file stem
    (``0.2.jpg`` -> 0.2, ``1.0_a.jpg`` -> 1.0). A name without a parsable
    number keeps the item with velocity NaN and records a problem.

Only files with an extension in :data:`blurmeter.imageio.IMAGE_EXTENSIONS`
count; hidden files and folders (name starting with ``.``, e.g. macOS
``._0.1.jpg`` resource forks) are skipped in the folder layouts. Items are sorted by velocity (NaN last), then in natural file order
(``2.jpg`` before ``10.jpg``), so every run sees the same order.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, NamedTuple

from .imageio import is_image_path

__all__ = [
    "Dataset",
    "DatasetError",
    "DatasetItem",
    "DatasetProblem",
    "load_dataset",
    "velocity_from_name",
    "MANIFEST_NAME",
]

#: File name looked for in a dataset root.
MANIFEST_NAME = "manifest.csv"

_FOLDER_VELOCITY = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*(?:mps|m_s|m-s|ms)?\s*$", re.IGNORECASE)
_LEADING_NUMBER = re.compile(r"^[0-9.]+")


class DatasetError(ValueError):
    """The dataset cannot be loaded at all (the message says why)."""


@dataclass(frozen=True)
class DatasetItem:
    """One image of a dataset.

    Attributes
    ----------
    path : pathlib.Path
        Image file (absolute or as given, resolved against a manifest's folder).
    velocity : float
        Ground-truth marker velocity in m/s; NaN when unknown.
    extra : dict
        Other manifest columns, as strings (empty for the folder layouts).
    """

    path: Path
    velocity: float
    extra: dict = field(default_factory=dict)


class DatasetProblem(NamedTuple):
    """An entry that could not be taken as given: ``(path, reason)``."""

    path: Path
    reason: str


@dataclass
class Dataset:
    """A loaded dataset: ``len(ds)`` images, iterable as :class:`DatasetItem`.

    Attributes
    ----------
    root : pathlib.Path
        The dataset folder (for a manifest: the manifest's folder).
    layout : str
        ``"manifest"``, ``"speed-folders"`` or ``"velocity-files"``.
    items : list of DatasetItem
        Sorted by velocity (NaN last), then natural path order.
    manifest : pathlib.Path or None
        The manifest file for the ``manifest`` layout, else None.
    problems : list of DatasetProblem
        Entries that could not be taken as given: files listed in a manifest
        that do not exist (dropped), duplicate manifest rows (dropped),
        non-image files listed in a manifest (dropped), image names whose
        velocity cannot be parsed (kept with NaN velocity), images in a
        speed-folder tree outside any velocity folder (dropped).
    """

    root: Path
    layout: str
    items: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    manifest: Path | None = None

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self) -> Iterator[DatasetItem]:
        return iter(self.items)

    def __getitem__(self, index):
        return self.items[index]

    @property
    def velocities(self) -> list[float]:
        """Distinct finite velocities (m/s), ascending."""
        return sorted({round(i.velocity, 9) for i in self.items if math.isfinite(i.velocity)})


def velocity_from_name(name: str) -> float:
    """Velocity (m/s) from a file stem: the leading run of digits and dots.

    Parameters
    ----------
    name : str
        File name *without* extension (``"0.2"``, ``"1.0_a"``).

    Returns
    -------
    float
        The parsed number, or NaN when the stem does not start with a
        number or the run is not one number (``"x"``, ``"0.2.3"``, ``"."``),
        as MATLAB's ``str2double`` in the authors' script.
    """
    match = _LEADING_NUMBER.match(name)
    if not match:
        return math.nan
    try:
        return float(match.group(0))
    except ValueError:
        return math.nan


def _folder_velocity(name: str) -> float | None:
    match = _FOLDER_VELOCITY.match(name)
    return float(match.group(1)) if match else None


def _natural_key(path: Path) -> tuple:
    parts = re.split(r"(\d+)", str(path).lower())
    return tuple((0, int(p)) if p.isdigit() else (1, p) for p in parts if p != "")


def _sort_items(items: list) -> list:
    return sorted(items, key=lambda it: (not math.isfinite(it.velocity),
                                         it.velocity if math.isfinite(it.velocity) else 0.0,
                                         _natural_key(it.path)))


def _hidden(path: Path) -> bool:
    # macOS "._x.jpg" resource forks and other dot-files are not images.
    return path.name.startswith(".")


def _images_in(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.is_file() and is_image_path(p) and not _hidden(p)]


def load_dataset(path) -> Dataset:
    """Load a dataset, detecting its layout.

    Parameters
    ----------
    path : str or os.PathLike
        A dataset folder, or a manifest ``.csv`` file.

    Returns
    -------
    Dataset

    Raises
    ------
    DatasetError
        When the path does not exist, is neither a folder nor a ``.csv``
        file, contains no images, or the manifest is malformed (missing
        columns are named; a non-numeric velocity gives its line number).
    """
    root = Path(path)
    if not root.exists():
        raise DatasetError(f"dataset not found: {root} does not exist")
    if root.is_file():
        if root.suffix.lower() == ".csv":
            return _load_manifest(root)
        raise DatasetError(f"{root} is a file; give a dataset folder or a manifest .csv file")
    if not root.is_dir():
        raise DatasetError(f"{root} is neither a folder nor a manifest file")

    manifest = root / MANIFEST_NAME
    if manifest.is_file():
        return _load_manifest(manifest)

    try:
        entries = sorted(root.iterdir(), key=_natural_key)
    except PermissionError:
        raise DatasetError(f"cannot list {root}: permission denied") from None
    entries = [p for p in entries if not _hidden(p)]
    subdirs = [p for p in entries if p.is_dir()]
    speed_dirs = [(d, _folder_velocity(d.name)) for d in subdirs]
    speed_dirs = [(d, v) for d, v in speed_dirs if v is not None and _images_in(d)]
    if speed_dirs:
        return _load_speed_folders(root, entries, speed_dirs)

    images = [p for p in entries if p.is_file() and is_image_path(p)]
    if images:
        return _load_velocity_files(root, images)

    with_images = [d.name for d in subdirs if _images_in(d)]
    hint = ""
    if with_images:
        shown = ", ".join(with_images[:5]) + (" ..." if len(with_images) > 5 else "")
        hint = (f"; its subfolders with images ({shown}) are not named by velocity: "
                "pass one of them (velocity-named files) or write a manifest.csv")
    raise DatasetError(f"no images found in {root} (looked for "
                       f"{', '.join(sorted(_exts()))} files, a {MANIFEST_NAME}, "
                       f"or velocity-named subfolders){hint}")


def _exts():
    from .imageio import IMAGE_EXTENSIONS

    return IMAGE_EXTENSIONS


def _load_speed_folders(root: Path, entries, speed_dirs) -> Dataset:
    items, problems = [], []
    for folder, velocity in speed_dirs:
        items.extend(DatasetItem(p, velocity) for p in _images_in(folder))
    for p in entries:
        if p.is_file() and is_image_path(p):
            problems.append(DatasetProblem(p, "image outside any velocity folder; ignored"))
    taken = {d for d, _ in speed_dirs}
    for d in entries:
        if d.is_dir() and d not in taken and _images_in(d):
            problems.append(DatasetProblem(d, "folder name is not a velocity in m/s; its images are ignored"))
    return Dataset(root, "speed-folders", _sort_items(items), problems)


def _load_velocity_files(root: Path, images) -> Dataset:
    items, problems = [], []
    for p in images:
        v = velocity_from_name(p.stem)
        if not math.isfinite(v):
            problems.append(DatasetProblem(
                p, f"cannot parse a velocity from the name {p.stem!r} "
                   "(expected a leading number such as 0.2); kept with velocity NaN"))
        items.append(DatasetItem(p, v))
    return Dataset(root, "velocity-files", _sort_items(items), problems)


def _load_manifest(manifest: Path) -> Dataset:
    base = manifest.parent
    try:
        with open(manifest, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            try:
                header = next(reader)
            except StopIteration:
                raise DatasetError(f"manifest {manifest} is empty: expected a header row "
                                   "with columns path,velocity") from None
            rows = list(reader)
    except UnicodeDecodeError:
        raise DatasetError(f"manifest {manifest} is not UTF-8 text") from None
    except csv.Error as exc:
        raise DatasetError(f"manifest {manifest} is not valid CSV: {exc}") from None
    except PermissionError:
        raise DatasetError(f"cannot read manifest {manifest}: permission denied") from None

    names = [h.strip() for h in header]
    lower = [n.lower() for n in names]
    missing = [c for c in ("path", "velocity") if c not in lower]
    if missing:
        raise DatasetError(
            f"manifest {manifest} lacks required column(s) {', '.join(missing)} "
            f"(found: {', '.join(names) if any(names) else 'none'}); required: path,velocity")
    i_path, i_vel = lower.index("path"), lower.index("velocity")

    items, problems, seen = [], [], set()
    for line, row in enumerate(rows, start=2):
        if not any(cell.strip() for cell in row):
            continue  # blank lines carry no entry
        cells = row + [""] * (len(names) - len(row))
        rel = cells[i_path].strip()
        text = cells[i_vel].strip()
        if not rel:
            raise DatasetError(f"manifest {manifest}, line {line}: empty path")
        try:
            velocity = float(text)
        except ValueError:
            velocity = None
        if velocity is None or math.isinf(velocity):
            raise DatasetError(f"manifest {manifest}, line {line}: velocity {text!r} is not a number "
                               "(m/s; write nan for an unknown velocity)")
        p = Path(rel)
        if not p.is_absolute():
            p = base / p
        if not is_image_path(p):
            problems.append(DatasetProblem(p, f"line {line}: not an image file extension; skipped"))
            continue
        if not p.is_file():
            problems.append(DatasetProblem(p, f"line {line}: listed in the manifest but "
                                              f"{'is a folder' if p.is_dir() else 'does not exist'}; skipped"))
            continue
        key = p.resolve()
        if key in seen:
            problems.append(DatasetProblem(p, f"line {line}: duplicate manifest entry; skipped"))
            continue
        seen.add(key)
        extra = {names[i]: cells[i] for i in range(len(names)) if i not in (i_path, i_vel)}
        items.append(DatasetItem(p, velocity, extra))
    if not items:
        detail = f" ({len(problems)} entries skipped, e.g. {problems[0].path}: {problems[0].reason})" \
            if problems else ""
        raise DatasetError(f"no images found in manifest {manifest}{detail}")
    return Dataset(base, "manifest", _sort_items(items), problems, manifest)
