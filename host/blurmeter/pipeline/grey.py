"""Grey conversion with MATLAB ``rgb2gray`` semantics (spec §1.1)."""

from __future__ import annotations

import numpy as np

from ._compiled import grey_rgb
from ._image import as_image

__all__ = ["RGB2GRAY_WEIGHTS", "to_grey"]

#: MATLAB's ``rgb2gray`` weights for R, G and B. The paper's 0.2989/0.5870/0.1140
#: are these rounded to four digits.
RGB2GRAY_WEIGHTS = (0.298936021293775, 0.587043074451121, 0.114020904255103)


def to_grey(image) -> np.ndarray:
    """Convert an image to grey as MATLAB's ``rgb2gray`` does.

    Parameters
    ----------
    image : ndarray
        2-D grey (returned as is, after validation) or H×W×3 RGB / H×W×4 RGBA
        (alpha dropped), uint8 or float (see ``_image.as_image`` for scales).

    Returns
    -------
    ndarray
        uint8 input: uint8, ``round(wR*R + wG*G + wB*B)`` with MATLAB rounding
        (half away from zero). Float input: float64 on the 0..255 scale, not
        rounded (MATLAB keeps doubles unrounded too).

    Notes
    -----
    The weighted sum is evaluated term by term in R, G, B order (not as a
    dot product) so that every implementation produces the same bits.
    """
    img = as_image(image)
    if img.ndim == 2:
        return img
    if img.dtype == np.uint8:
        fast = grey_rgb(img, _LUT)
        if fast is not None:
            return fast
        # Table look-ups give the same float64 products w*R as the arithmetic below
        # (and are summed in the same order), at a fraction of the cost.
        g = np.take(_LUT[0], img[:, :, 0])
        g += np.take(_LUT[1], img[:, :, 1])
        g += np.take(_LUT[2], img[:, :, 2])
        g += 0.5
        return g.astype(np.uint8)  # truncation of g + 0.5 >= 0 is MATLAB rounding
    wr, wg, wb = RGB2GRAY_WEIGHTS
    return wr * img[:, :, 0] + wg * img[:, :, 1] + wb * img[:, :, 2]


_LUT = tuple(w * np.arange(256, dtype=np.float64) for w in RGB2GRAY_WEIGHTS)
