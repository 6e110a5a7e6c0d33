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
    velocity in m/s (``0.0`` ... ``1.0``). Velocity comes from the folder name.
``velocity-files``
    ``<set>/<v>.jpg``: the authors' script layout, one image per velocity,
    velocity from the file stem (``0.2.jpg`` -> 0.2, ``1.0_a.jpg`` -> 1.0). A
    name without a number keeps the item with velocity NaN and records a problem.

Folder and file names are read by one rule, :func:`parse_velocity_name`: a
number with a decimal point (``0.2``, ``1.``) or an integer, an optional unit
(``mps``, ``m_s``, ``m-s``, ``ms``), then nothing or a separator (``_``, ``-``,
space) and a tag. A name that could mean two velocities is refused, never
guessed: a decimal comma (``0,3``) or an integer followed by a separator and
digits (``0_6``: 0.6 m/s, or image 6 of 0 m/s?), and a tag that is another unit
(``0.5 mm``, ``50_mmps``, ``0.5 rpm``: not m/s). So is a folder named like a
speed (``0.3``) given as the dataset while its images are named by integers
(``1.jpg`` ... ``10.jpg``), which would read as 1 ... 10 m/s.

Only files with an extension in :data:`blurmeter.imageio.IMAGE_EXTENSIONS`
count; hidden files and folders (name starting with ``.``, e.g. macOS
``._0.1.jpg`` resource forks) are skipped silently. Every other entry left
out (a ``.webp`` or text file, a folder inside a speed folder) is listed in
:attr:`Dataset.problems`. Items are sorted by velocity (NaN last), then in
natural file order (``2.jpg`` before ``10.jpg``), so every run sees the same order.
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
    "parse_velocity_name",
    "velocity_from_name",
    "MANIFEST_NAME",
]

#: File name looked for in a dataset root.
MANIFEST_NAME = "manifest.csv"

_NUMBER = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)")
_UNIT = re.compile(r"^\s*(?:mps|m_s|m-s|ms)(?=$|[\s_\-])", re.IGNORECASE)
_SEPARATORS = "_- "
#: A tag that is a unit other than m/s ("0.5 mm", "50_mmps", "0.5 rpm") says the number
#: is not in m/s: read as a tag it would give a plausible, wrong speed.
_FOREIGN_UNITS = frozenset({"mm", "cm", "km", "um", "mmps", "cmps", "kmps", "mms", "cms", "kmh",
                            "kph", "mph", "rpm", "rps", "hz", "px", "pxps", "fps", "in", "ft"})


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
        Entries that could not be taken as given: duplicate manifest rows
        (dropped), image names whose velocity cannot be parsed (kept with NaN
        velocity), images in a speed-folder tree outside any velocity folder,
        folders not named by velocity, unsupported files (``.webp``, text) and
        nested folders (all skipped). A manifest row naming a missing file, a
        folder or a non-image is kept as an item; reading it fails with the reason.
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


class NameVelocity(NamedTuple):
    """What a file stem or folder name says about the velocity.

    ``velocity`` is NaN when the name holds none; ``ambiguous`` is None, or why
    the name could mean two velocities (then ``velocity`` is NaN too).
    """

    velocity: float
    ambiguous: str | None = None


def parse_velocity_name(name: str) -> NameVelocity:
    """Velocity (m/s) of a file stem or folder name, parsed strictly.

    Parameters
    ----------
    name : str
        Folder name, or file name *without* extension (``"0.2"``, ``"1.0_a"``,
        ``"0.35mps"``).

    Returns
    -------
    NameVelocity
        ``(velocity, ambiguous)``; see the module docstring for the rule.

    Examples
    --------
    >>> parse_velocity_name("1.0_a")
    NameVelocity(velocity=1.0, ambiguous=None)
    >>> parse_velocity_name("0,3").ambiguous
    'decimal comma: write 0.3'
    """
    match = _NUMBER.match(name)
    if not match:
        return NameVelocity(math.nan)
    number, rest = match.group(1), name[match.end():]
    unit = _UNIT.match(rest)
    if unit:
        rest = rest[unit.end():]
    if rest.strip() == "":
        return NameVelocity(float(number))
    head, after = rest[0], rest[1:2]
    if head == "," and after.isdigit():
        digits = re.match(r"\d+", rest[1:]).group(0)
        return NameVelocity(math.nan, f"decimal comma: write {number}.{digits}")
    if head in _SEPARATORS and after.isdigit() and "." not in number:
        digits = re.match(r"\d+", rest[1:]).group(0)
        return NameVelocity(math.nan, f"{number}{head}{digits} could be {number}.{digits} m/s or image "
                                      f"{digits} of {number} m/s: write {number}.{digits} or "
                                      f"{number}.0{head}{digits}")
    if head in _SEPARATORS:
        tag = re.split(r"[_\- ]", rest.lstrip("_- "), maxsplit=1)[0]
        if tag.lower() in _FOREIGN_UNITS:
            return NameVelocity(math.nan, f"unit {tag}, not m/s: name it by the speed in m/s, "
                                          "e.g. 0.3 or 0.3mps")
        return NameVelocity(float(number))
    return NameVelocity(math.nan)  # "0.2.3", "1.0a": not one number followed by a tag


def velocity_from_name(name: str) -> float:
    """Velocity (m/s) from a file stem, NaN when it holds none or is ambiguous.

    See :func:`parse_velocity_name`, which also says why a name is ambiguous.
    """
    return parse_velocity_name(name).velocity


def _folder_velocity(name: str) -> float | None:
    parsed = parse_velocity_name(name)
    return parsed.velocity if math.isfinite(parsed.velocity) else None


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
    images = [p for p in entries if p.is_file() and is_image_path(p)]
    _refuse_ambiguous_names(root, [d for d in subdirs if _images_in(d)] + images)
    speed_dirs = [(d, _folder_velocity(d.name)) for d in subdirs]
    speed_dirs = [(d, v) for d, v in speed_dirs if v is not None and _images_in(d)]
    if speed_dirs:
        return _load_speed_folders(root, entries, speed_dirs)

    if images:
        _refuse_level_folder(root, images)
        return _load_velocity_files(root, entries, images)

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


def _refuse_ambiguous_names(root: Path, named: list[Path]) -> None:
    """A name that could mean two velocities stops the load: guessing would merge levels."""
    bad = []
    for p in named:
        parsed = parse_velocity_name(p.name if p.is_dir() else p.stem)
        if parsed.ambiguous:
            bad.append(f"{p.name} ({parsed.ambiguous})")
    if bad:
        shown = "; ".join(bad[:5]) + (f"; and {len(bad) - 5} more" if len(bad) > 5 else "")
        raise DatasetError(f"ambiguous velocity name(s) in {root}: {shown}. Rename them, or list "
                           f"path,velocity in a {MANIFEST_NAME}")


def _refuse_level_folder(root: Path, images: list[Path]) -> None:
    """A speed-named folder of integer-named images is one level, not a velocity-files set."""
    level = _folder_velocity(root.resolve().name)
    integers = [p for p in images if re.fullmatch(r"\d+", p.stem)]
    if level is None or not integers:
        return
    shown = ", ".join(p.name for p in integers[:3]) + (", ..." if len(integers) > 3 else "")
    raise DatasetError(
        f"{root} is named like a speed folder ({level:g} m/s) but its images are named by integers "
        f"({shown}), which would be read as velocities of {integers[0].stem} m/s and up. To analyse "
        f"the sweep, pass the folder that holds the speed folders ({root.resolve().parent}); to "
        f"analyse this level alone, write a {MANIFEST_NAME} with path,velocity")


def _skipped(folder: Path, entries, *, nested: str) -> list[DatasetProblem]:
    """Entries of ``folder`` that are neither taken images nor hidden: listed, not silent."""
    problems = []
    for p in entries:
        if _hidden(p):
            continue
        if p.is_dir():
            problems.append(DatasetProblem(p, nested))
        elif p.is_file() and not is_image_path(p):
            problems.append(DatasetProblem(
                p, f"not a supported image file ({p.suffix or 'no extension'}; supported: "
                   f"{', '.join(sorted(_exts()))}); skipped"))
    return problems


def _load_speed_folders(root: Path, entries, speed_dirs) -> Dataset:
    items, problems = [], []
    for folder, velocity in speed_dirs:
        items.extend(DatasetItem(p, velocity) for p in _images_in(folder))
        problems += _skipped(folder, sorted(folder.iterdir(), key=_natural_key),
                             nested="folder inside a speed folder; its contents are not read")
    for p in entries:
        if p.is_file() and is_image_path(p):
            problems.append(DatasetProblem(p, "image outside any velocity folder; ignored"))
    taken = {d for d, _ in speed_dirs}
    for d in entries:
        if d.is_dir() and d not in taken and _images_in(d):
            problems.append(DatasetProblem(d, "folder name is not a velocity in m/s; its images are ignored"))
    return Dataset(root, "speed-folders", _sort_items(items), problems)


def _load_velocity_files(root: Path, entries, images) -> Dataset:
    items, problems = [], []
    for p in images:
        v = velocity_from_name(p.stem)
        if not math.isfinite(v):
            problems.append(DatasetProblem(
                p, f"cannot parse a velocity from the name {p.stem!r} "
                   "(expected a number such as 0.2, optionally followed by _tag); kept with velocity NaN"))
        items.append(DatasetItem(p, v))
    problems += _skipped(root, [p for p in entries if p not in set(images)],
                         nested="folder in a set of velocity-named files; its contents are not read")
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
        if velocity < 0:
            # A speed, not a signed velocity: a stray minus would become its own level.
            raise DatasetError(f"manifest {manifest}, line {line}: velocity {text!r} is negative; "
                               "write the marker's speed in m/s (>= 0)")
        p = Path(rel)
        if not p.is_absolute():
            p = base / p
        # A listed file that is missing, a folder or not an image stays an item: the batch
        # reports it as an error row (exit 1) rather than quietly analysing fewer images.
        key = p.resolve()
        if key in seen:
            problems.append(DatasetProblem(p, f"line {line}: duplicate manifest entry; skipped"))
            continue
        seen.add(key)
        extra = {names[i]: cells[i] for i in range(len(names)) if i not in (i_path, i_vel)}
        items.append(DatasetItem(p, velocity, extra))
    if not any(it.path.is_file() for it in items):
        detail = f": none of the {len(items)} listed file(s) exists (e.g. {items[0].path})" if items \
            else (f" ({len(problems)} entries skipped, e.g. {problems[0].path}: {problems[0].reason})"
                  if problems else "")
        raise DatasetError(f"no images found in manifest {manifest}{detail}")
    return Dataset(base, "manifest", _sort_items(items), problems, manifest)
