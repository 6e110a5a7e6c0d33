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

__all__ = ["CropBox", "crop_box", "apply_crop", "find_marker", "marker_centre"]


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
                step: int | None = None, anchor: str = "centroid",
                motion: str = "left") -> tuple[float, float] | None:
    """Locate the dark marker (possibly motion-blurred) in a frame.

    The marker is the round dark blob of :func:`.marker.locate_marker`: darker
    than its own surround (so a dark wall around the card does not hide it),
    round at both pairs of ends (so the LCD module, the rod, a card edge or a
    shadow band is never taken for it), neutral in RGB frames.

    Parameters
    ----------
    image : ndarray
        2-D grey or H×W×3 RGB frame (uint8, uint16 or float on 0..255).
    min_contrast : float
        Minimum grey-level difference between the marker's surround and the
        marker (0..255); below it there is no marker. For uint16 frames both thresholds are
        taken on the bits in use (12-bit data: of 0..4095), not of 0..65535.
    max_chroma : float
        RGB frames only: pixels whose channel spread (max - min, 0..255) is at
        least this are not ink (black ink is neutral grey).
    step : int, optional
        Subsampling step (default: 1 for frames under 600 px, else 2–4).
    anchor : {"centroid", "trailing-end"}
        ``"centroid"``: the marker's centre at mid-exposure (the midpoint of the
        blob's half-contrast crossings across and along the motion). ``"trailing-end"``:
        the centre a resting marker would have if its trailing edge were where
        the smear's trailing end is (``x_end -/+ r``): the end is found at full
        resolution as the half-contrast crossing of the smear's mean row
        profile, and the radius ``r`` from its vertical profile (horizontal blur
        leaves the height alone). Falls back to the centroid when the trailing
        side shows no clean ramp.
    motion : {"left", "right"}
        Direction the marker moves in the image; the trailing end is the
        smear's right end for ``"left"``.

    Returns
    -------
    (float, float) or None
        1-based (column, row) centre, the convention of ``crop_center``; None
        when no marker stands out from the background.
    """
    from .marker import locate_marker

    if anchor not in ("centroid", "trailing-end") or motion not in ("left", "right"):
        raise ValueError(f"find_marker: anchor must be 'centroid' or 'trailing-end' and motion "
                         f"'left' or 'right', got {anchor!r}, {motion!r}")
    found = locate_marker(image, min_contrast=min_contrast, max_chroma=max_chroma, step=step)
    if found is None:
        return None
    return marker_centre(image, found, anchor=anchor, motion=motion)


def marker_centre(image: np.ndarray, found, *, anchor: str = "centroid",
                  motion: str = "left") -> tuple[float, float]:
    """The 1-based centre :func:`find_marker` gives for a marker already located
    (:func:`.marker.locate_marker`), with its ``anchor`` and ``motion``."""
    if anchor == "trailing-end":
        s = found.step
        left, top, width, height = found.box
        end = _trailing_end_centre(image, (left // s, top // s, -(-width // s), -(-height // s)), s, motion)
        if end is not None:
            return end
        # No clean ramp on the trailing side (the smear runs off the patch, a ragged blob):
        # the centre is the best remaining estimate.
    return (found.x, found.y)


def _half_crossings(profile: np.ndarray) -> tuple[float, float] | None:
    """Sub-pixel positions where a dark dip crosses half way between its floor and the background.

    The background is the lighter-side-agnostic ``min`` of the profile's two ends; returns the
    (first, last) crossing, or None when the dip does not rise back on both sides.
    """
    p = np.asarray(profile, dtype=np.float64)
    if p.size < 3:
        return None
    level = (min(p[0], p[-1]) + p.min()) / 2.0
    below = np.flatnonzero(p < level)
    if below.size == 0 or below[0] == 0 or below[-1] == p.size - 1:
        return None
    i, j = int(below[0]), int(below[-1])
    first = i - (level - p[i]) / (p[i - 1] - p[i])          # between i-1 (above) and i (below)
    last = j + (level - p[j]) / (p[j + 1] - p[j])           # between j (below) and j+1 (above)
    return float(first), float(last)


def _outer_crossing(p: np.ndarray, level: float, side: str) -> float | None:
    """The outermost sub-pixel position on ``side`` ("left"/"right") where ``p`` crosses ``level``."""
    below = np.flatnonzero(p < level)
    if below.size == 0:
        return None
    if side == "right":
        j = int(below[-1])
        if j + 1 >= p.size:
            return None
        return j + (level - p[j]) / (p[j + 1] - p[j])
    i = int(below[0])
    if i == 0:
        return None
    return i - (level - p[i]) / (p[i - 1] - p[i])


def _trailing_end_centre(image: np.ndarray, box, step: int, motion: str):
    """Centre (1-based) of a resting marker whose trailing edge is the smear's trailing end.

    Along the smear's middle row the darkness ramps linearly over the blur length
    ``L`` at each end (a disc's chord swept by the motion). The crossings at 20 %,
    50 % and 80 % of the contrast on the trailing side give ``L`` (their spread is
    0.6 L, less the softening of an unblurred edge, measured on the vertical
    profile) and the foot of the ramp, ``x50 + L/2``: the marker's edge when the
    shutter opened. The radius comes from the vertical profile, which the
    horizontal motion leaves unblurred.
    """
    from .grey import to_grey

    left, top, width, height = box
    h, w = image.shape[:2]
    margin = 3 * step + 4
    # The blob mask ends at half darkness; the ramps reach up to half the smear's width beyond.
    reach = margin + (width * step) // 2
    x0, x1 = max(0, left * step - reach), min(w, (left + width) * step + reach)
    y0, y1 = max(0, top * step - margin), min(h, (top + height) * step + margin)
    patch = np.asarray(to_grey(np.ascontiguousarray(image[y0:y1, x0:x1])), dtype=np.float64)
    if patch.shape[0] < 3 or patch.shape[1] < 3:
        return None
    # A narrow band of columns in the middle: away from it a resting disc's chords shorten.
    half_band = max(1, patch.shape[1] // 16)
    mid = patch.shape[1] // 2
    vertical = patch[:, max(0, mid - half_band): mid + half_band].mean(axis=1)
    rows = _half_crossings(vertical)
    if rows is None:
        return None
    radius = (rows[1] - rows[0]) / 2.0
    cy = (rows[0] + rows[1]) / 2.0
    if radius <= 0:
        return None
    band = max(1, int(radius / 8))
    profile = patch[max(0, int(round(cy)) - band): int(round(cy)) + band + 1].mean(axis=0)
    side = "right" if motion == "left" else "left"
    ends = profile[-4:] if side == "right" else profile[:4]
    background, floor = float(np.median(ends)), float(profile.min())
    if background - floor <= 0:
        return None
    found = [_outer_crossing(profile, background - f * (background - floor), side) for f in (0.2, 0.5, 0.8)]
    if any(x is None for x in found):
        return None
    x20, x50, x80 = found
    # The optics soften every edge; the vertical (unblurred) edge says by how much.
    v_floor, v_back = float(vertical.min()), float(np.median(vertical[-4:]))
    v20, v80 = (_outer_crossing(vertical, v_back - f * (v_back - v_floor), "right") for f in (0.2, 0.8))
    soft = abs(v20 - v80) / 0.6 if v20 is not None and v80 is not None else 0.0
    length = max(0.0, abs(x20 - x80) / 0.6 - soft)
    foot = x50 + length / 2.0 if side == "right" else x50 - length / 2.0
    cx = foot - radius if side == "right" else foot + radius
    return (x0 + cx + 1.0, y0 + cy + 1.0)
