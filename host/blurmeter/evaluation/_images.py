"""Images of a study: a dataset's files read once, with their velocity labels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..datasets import load_dataset
from ..imageio import ImageReadError, read_image

__all__ = ["StudyImage", "pick_images"]


@dataclass(frozen=True)
class StudyImage:
    path: str
    velocity: float
    image: np.ndarray


def pick_images(dataset, per_level: int | None = 1, *, progress=None) -> tuple[list[StudyImage], list[str]]:
    """The first ``per_level`` images of every level (None: all), read; and the unreadable ones' errors."""
    ds = load_dataset(dataset)
    chosen, seen = [], {}
    for item in ds:
        key = round(float(item.velocity), 9)
        if per_level is not None and seen.get(key, 0) >= per_level:
            continue
        seen[key] = seen.get(key, 0) + 1
        chosen.append(item)
    images, problems = [], []
    for item in chosen:
        try:
            images.append(StudyImage(str(item.path), float(item.velocity), read_image(item.path)))
        except ImageReadError as exc:
            problems.append(str(exc))
        if progress is not None:
            progress()
    return images, problems
