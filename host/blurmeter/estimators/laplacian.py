"""``laplacian``: variance of the Laplacian (Pech-Pacheco et al. 2000), a classic focus measure."""

from __future__ import annotations

import cv2
import numpy as np

from .base import Estimator

__all__ = ["LaplacianVariance"]


class LaplacianVariance(Estimator):
    """Variance of OpenCV's 3×3 Laplacian of the grey crop (grey levels²; falls as blur grows).

    A sharpness score, not a length: it depends on the scene's contrast, the
    noise and the marker's size as much as on the blur, and it flattens out
    once the edges are wider than the kernel. Not measurable on a flat crop.
    """

    name = "laplacian"
    unit = "score"
    increases_with_blur = False
    summary = "variance of the Laplacian (OpenCV), a sharpness score that falls with blur"

    def __init__(self, options=None, *, ksize: int = 1):
        super().__init__(options)
        if ksize not in (1, 3, 5, 7):
            raise ValueError(f"ksize must be 1, 3, 5 or 7, got {ksize!r}")
        self.ksize = ksize

    def params(self) -> dict:
        return {"ksize": self.ksize}

    def _measure(self, grey: np.ndarray):
        g = np.asarray(grey, dtype=np.float64)
        if float(g.max() - g.min()) < 1.0:
            return self.fail("the crop is flat: no edges to measure")
        lap = cv2.Laplacian(g, cv2.CV_64F, ksize=self.ksize)
        return self.result(float(lap.var()))
