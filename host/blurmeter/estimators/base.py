"""The estimator interface: one image in, one value with its unit and a verdict out."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..pipeline import CropBox, PipelineOptions, apply_crop, crop_box, find_marker, resolve_options, to_grey
from ..pipeline._image import as_image

__all__ = ["Estimator", "EstimatorResult", "EstimatorError", "grey_crop"]


class EstimatorError(ValueError):
    """Unknown estimator name or a bad estimator parameter."""


@dataclass(frozen=True)
class EstimatorResult:
    """One estimator's reading of one image.

    Attributes
    ----------
    estimator : str
        Registry name of the estimator that produced it.
    value : float
        The reading in ``unit``; NaN when the image is not measurable.
    unit : str
        ``"px"`` (a length along the motion) or ``"score"`` (unitless).
    measurable : bool
        False when the value must not be trusted; ``reason`` says why.
    reason : str or None
        Why the image is not measurable (None when it is).
    details : dict
        Estimator-specific extras (units in the key names).
    """

    estimator: str
    value: float
    unit: str
    measurable: bool
    reason: str | None = None
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"estimator": self.estimator, "value": self.value, "unit": self.unit,
                "measurable": self.measurable, "reason": self.reason, "details": dict(self.details)}


class Estimator:
    """Base class of blur estimators (a plugin: subclass, set the class attributes, register).

    Subclasses implement :meth:`_measure` on the grey crop and may override
    :meth:`measure` to see the whole image. Every estimator analyses the same
    crop as the MAQ pipeline (``options``: crop size and centre), so their
    readings of one image are comparable.

    Class attributes
    ----------------
    name : str
        Registry name (``blurmeter batch --estimator NAME``).
    unit : str
        ``"px"`` or ``"score"``.
    increases_with_blur : bool
        Whether the value grows with the blur (a sharpness score falls).
    summary : str
        One line for ``--help`` and reports.
    revision : int
        Raised whenever a change makes the values differ from the previous code's on the same
        image: a calibration maps one revision's scale, so a model records it and
        ``blurmeter estimate`` refuses a model of another revision (missing = 1).
    revision_note : str
        What the current revision changed (quoted when an older model is refused).
    pipeline_value : bool
        The value is the MAQ pipeline's image MAQ (``maq``): :func:`blurmeter.measure`
        reads it off the analysis instead of measuring twice, and the MAQ columns are its own.
    position_sensitive : bool
        The value depends on where the marker sits in the crop and on which rows hold it
        (``maq``): the MAQ validity and marker offset checks apply to it.
    needs_marker_alone : bool
        The value is only specified for a crop that holds the marker alone (``maq``): a crop
        with a card edge, the rod or a shadow in it is not measurable.
    """

    name = ""
    unit = "score"
    increases_with_blur = True
    summary = ""
    revision = 1
    revision_note = ""
    pipeline_value = False
    position_sensitive = False
    needs_marker_alone = False

    def __init__(self, options: PipelineOptions | None = None):
        if options is not None and not isinstance(options, PipelineOptions):
            raise EstimatorError(f"options must be PipelineOptions, got {type(options).__name__}")
        self.options = options if options is not None else resolve_options("reference")

    def params(self) -> dict:
        """The estimator's own parameters (recorded with its values, e.g. in model files)."""
        return {}

    def record(self) -> dict:
        """``{"name", "unit", "revision", "params"}``: what summaries, sessions and model files
        record of the estimator that measured their values."""
        return {"name": self.name, "unit": self.unit, "revision": int(self.revision),
                "params": self.params()}

    def measure(self, image) -> EstimatorResult:
        """Read one image (2-D grey or H×W×3 RGB, uint8 or float)."""
        grey, _box, reason = grey_crop(image, self.options)
        if reason is not None:
            return self.fail(reason)
        return self._measure(grey)

    def _measure(self, grey: np.ndarray) -> EstimatorResult:  # pragma: no cover - abstract
        raise NotImplementedError

    def result(self, value: float, reason: str | None = None, **details) -> EstimatorResult:
        value = float(value)
        if reason is None and not math.isfinite(value):
            reason = "the estimate is not a finite number"
        ok = reason is None
        return EstimatorResult(self.name, value if ok else math.nan, self.unit, ok, reason, details)

    def fail(self, reason: str, **details) -> EstimatorResult:
        return EstimatorResult(self.name, math.nan, self.unit, False, reason, details)

    def __repr__(self) -> str:
        return f"<estimator {self.name} ({self.unit})>"


def grey_crop(image, options: PipelineOptions) -> tuple[np.ndarray | None, CropBox | None, str | None]:
    """The pipeline's crop of ``image`` in grey: ``(grey, box, None)`` or ``(None, box, reason)``.

    Raises TypeError/ValueError for arrays that are not images (as ``analyze``).
    """
    img = as_image(image)
    h, w = img.shape[:2]
    center = None
    if options.crop_center == "auto":
        center = find_marker(img)
        if center is None:
            return None, None, "no marker found"
    box = crop_box(w, h, options, center)
    if not box.fits(w, h):
        return None, box, (f"the {box.width}×{box.height} crop at {box.describe()} runs outside "
                           f"the {w}×{h} image")
    return to_grey(apply_crop(img, box)), box, None
