"""The analysed region: crop-box computation, cropping and marker centring (spec §1.2).

Coordinates: the script works in MATLAB 1-based pixel coordinates, and the
crop centre is given in them (the rig centre is ``(W/2, 720)``). A
:class:`CropBox` stores **0-based** numpy offsets (``left``, ``top``) so that
``image[top:top+height, left:left+width]`` is the crop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._numeric import matlab_round
from .options import PipelineOptions

__all__ = ["CropBox", "crop_box", "apply_crop", "find_marker"]


@dataclass(frozen=True)
class CropBox:
    """A crop rectangle in 0-based pixel offsets.

    Attributes
    ----------
    left, top : int
        0-based column and row of the crop's top-left pixel (may be negative
        or beyond the image when the crop does not fit).
    width, height : int
        Size in px.
    """

    left: int
    top: int
    width: int
    height: int

    @property
    def right(self) -> int:
        """0-based column just past the crop (half-open end)."""
        return self.left + self.width

    @property
    def bottom(self) -> int:
        """0-based row just past the crop (half-open end)."""
        return self.top + self.height

    def fits(self, image_width: int, image_height: int) -> bool:
        """True when the whole box lies inside a ``image_width × image_height`` image."""
        return (self.left >= 0 and self.top >= 0 and self.right <= image_width
                and self.bottom <= image_height)

    def describe(self) -> str:
        """Human-readable extent in the script's 1-based inclusive convention."""
        return (f"columns {self.left + 1}…{self.right}, rows {self.top + 1}…{self.bottom} "
                f"(1-based)")

    def to_dict(self) -> dict:
        """``left``/``top`` (0-based px), ``width``/``height`` (px)."""
        return {"left": self.left, "top": self.top, "width": self.width, "height": self.height}


def _span(center: float, size: int, ends: str) -> int:
    """1-based first index of a crop of ``size`` px around ``center``."""
    if ends == "inclusive":
        # Script: round(c - h/2) ... round(c + h/2), both ends included, h = size - 1.
        return int(matlab_round(center - (size - 1) / 2.0))
    return int(matlab_round(center - size / 2.0))


def crop_box(image_width: int, image_height: int, options: PipelineOptions | None = None,
             center: tuple[float, float] | None = None) -> CropBox:
    """Compute the crop rectangle for an image of the given size.

    Parameters
    ----------
    image_width, image_height : int
        Frame size in px (W, H).
    options : PipelineOptions, optional
        Uses ``crop_center``, ``crop_row``, ``crop_anchor``, ``crop_size`` and
        ``crop_ends``; defaults to the reference preset.
    center : (float, float), optional
        Explicit 1-based (column, row) centre; required when
        ``options.crop_center == "auto"`` (the caller locates the marker).

    Returns
    -------
    CropBox
        The box, which may lie partly outside the image (check :meth:`CropBox.fits`).

    Examples
    --------
    The reference crop of a 900-px-wide frame covers columns 250…650 and rows
    520…920 (1-based), i.e. ``CropBox(left=249, top=519, width=401, height=401)``.
    """
    opts = options if options is not None else PipelineOptions()
    size = opts.crop_size
    width, height = (size, size) if isinstance(size, int) else size
    anchor_top = False
    if center is None:
        if opts.crop_center == "rig":
            cx, cy = image_width / 2.0, opts.crop_row
            anchor_top = opts.crop_anchor == "top"
        elif opts.crop_center == "auto":
            raise ValueError("crop_center='auto' needs the marker position: pass center=(x, y)")
        else:
            cx, cy = opts.crop_center
    else:
        cx, cy = float(center[0]), float(center[1])
    left1 = _span(cx, width, opts.crop_ends)
    top1 = int(matlab_round(cy)) + 1 if anchor_top else _span(cy, height, opts.crop_ends)
    return CropBox(left=left1 - 1, top=top1 - 1, width=int(width), height=int(height))


def apply_crop(image: np.ndarray, box: CropBox) -> np.ndarray:
    """Return the crop (a view) of a 2-D or H×W×C image.

    Raises
    ------
    ValueError
        The box does not fit inside the image (the script has no clamping).
    """
    h, w = image.shape[:2]
    if not box.fits(w, h):
        raise ValueError(f"the {box.width}×{box.height} crop at {box.describe()} runs outside "
                         f"the {w}×{h} image")
    return image[box.top:box.bottom, box.left:box.right]


def find_marker(image: np.ndarray, *, min_contrast: float = 30.0, max_chroma: float = 40.0,
                step: int | None = None) -> tuple[float, float] | None:
    """Locate the dark marker (possibly motion-blurred) in a frame.

    The frame is subsampled, converted to grey and smoothed. Pixels darker
    than halfway between the background (median) and the darkest smoothed
    value form candidate blobs (in RGB frames only neutral-coloured pixels:
    ink is black, a blue LCD is not); thin or hollow shapes (an LCD frame, the rod,
    text) are discarded by requiring the blob to fill at least half of its
    bounding box with an aspect ratio of at most 5. Of the remaining blobs the
    one with the largest darkness mass is the marker, and its
    darkness-weighted centroid is returned.

    Parameters
    ----------
    image : ndarray
        2-D grey or H×W×3 RGB frame (uint8 or float on 0..255).
    min_contrast : float
        Minimum grey-level difference between background and marker; below
        it there is no marker.
    max_chroma : float
        RGB frames only: pixels whose channel spread (max - min, 0..255) is at
        least this are not ink (black ink is neutral grey).
    step : int, optional
        Subsampling step (default: 1 for frames under 600 px, else 2–4).

    Returns
    -------
    (float, float) or None
        1-based (column, row) centre, the convention of ``crop_center``; None
        when no marker stands out from the background.
    """
    import cv2

    from .grey import to_grey

    h, w = image.shape[:2]
    if step is None:
        step = max(1, min(4, min(h, w) // 300))
    grey = np.asarray(to_grey(image[::step, ::step]), dtype=np.float32)
    if grey.shape[0] < 3 or grey.shape[1] < 3:
        return None
    smooth = cv2.GaussianBlur(grey, (5, 5), 0)
    background = float(np.median(smooth))
    darkest = float(smooth.min())
    if background - darkest < min_contrast:
        return None
    dark = smooth < (background + darkest) / 2.0
    if image.ndim == 3:
        # Ink is neutral: strongly coloured dark areas (a blue LCD, a green board) are not the marker.
        sub = np.asarray(image[::step, ::step, :3], dtype=np.float32)
        scale = 255.0 if sub.max() <= 1.0 else 1.0
        chroma = (sub.max(axis=2) - sub.min(axis=2)) * scale
        dark &= cv2.GaussianBlur(chroma, (5, 5), 0) < max_chroma
    mask = dark.astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    darkness = np.clip(background - smooth, 0.0, None).astype(np.float64)
    mass = np.bincount(labels.ravel(), weights=darkness.ravel(), minlength=count)
    best, best_mass = 0, 0.0
    for label in range(1, count):
        bw, bh, area = stats[label, cv2.CC_STAT_WIDTH], stats[label, cv2.CC_STAT_HEIGHT], stats[label, cv2.CC_STAT_AREA]
        compact = area >= 0.5 * bw * bh and max(bw, bh) <= 5 * min(bw, bh) and area >= 4
        if compact and mass[label] > best_mass:
            best, best_mass = label, mass[label]
    if best == 0:
        return None
    weight = np.where(labels == best, darkness, 0.0)
    rows, cols = np.indices(weight.shape)
    cy0 = float((weight * rows).sum() / best_mass) * step
    cx0 = float((weight * cols).sum() / best_mass) * step
    return (cx0 + 1.0, cy0 + 1.0)
