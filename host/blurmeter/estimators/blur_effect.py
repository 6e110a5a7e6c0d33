"""``blur-effect``: Crete et al.'s no-reference blur metric, through ``skimage.measure.blur_effect``."""

from __future__ import annotations

import numpy as np

from .base import Estimator

__all__ = ["BlurEffect"]


class BlurEffect(Estimator):
    """Crete-Roffet et al. (2007) perceptual blur, 0 (sharp) … 1 (blurred), unitless.

    scikit-image compares the image with a re-blurred copy along each axis and
    returns the largest of the per-axis scores (``axis=None``) or one axis'
    score; ``axis=1`` (along the rows) follows the rig's horizontal motion.
    It is a perceptual score of the whole crop: the paper around the marker
    dilutes it, and it saturates for long smears.
    """

    name = "blur-effect"
    unit = "score"
    increases_with_blur = True
    summary = "Crete et al.'s no-reference blur score via skimage.measure.blur_effect (0 sharp .. 1 blurred)"

    def __init__(self, options=None, *, h_size: int = 11, axis: int | None = 1):
        super().__init__(options)
        if axis not in (None, 0, 1):
            raise ValueError(f"axis must be None, 0 or 1, got {axis!r}")
        if int(h_size) < 3:
            raise ValueError(f"h_size must be >= 3, got {h_size!r}")
        self.h_size, self.axis = int(h_size), axis

    def params(self) -> dict:
        return {"h_size": self.h_size, "axis": self.axis}

    def _measure(self, grey: np.ndarray):
        from skimage.measure import blur_effect  # scikit-image costs ~0.3 s to import

        g = np.asarray(grey, dtype=np.float64) / 255.0
        if float(g.max() - g.min()) < 1.0 / 255.0:
            return self.fail("the crop is flat: no edges to measure")
        if self.axis is None:
            return self.result(float(blur_effect(g, h_size=self.h_size)))
        per_axis = []
        value = blur_effect(g, h_size=self.h_size, reduce_func=None)
        per_axis = [float(x) for x in value]
        return self.result(per_axis[self.axis], per_axis=per_axis)
