"""Grey conversion with MATLAB ``rgb2gray`` semantics (spec §1.1)."""

from __future__ import annotations

import numpy as np

from ._compiled import grey_rgb
from ._image import as_image

__all__ = ["RGB2GRAY_WEIGHTS", "UINT16_PER_GREY_LEVEL", "to_grey"]

#: 65535 / 255: one grey level of the 0..255 scale in uint16 steps.
UINT16_PER_GREY_LEVEL = 257.0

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
        (half away from zero). uint16 input: the same sum rounded at 16-bit
        precision (MATLAB's ``rgb2gray`` keeps uint16 for uint16 input), returned
        as float64 on the 0..255 scale (``/ 257``) so the later stages see the
        frame's own 65 536 levels, not 256: 12-bit camera data kept in 16-bit
        files uses only 0..4095, which through 8 bits would leave 16 grey levels.
        Float input: float64 on the 0..255 scale, not rounded (MATLAB keeps
        doubles unrounded too).

    Notes
    -----
    The weighted sum is evaluated term by term in R, G, B order (not as a
    dot product) so that every implementation produces the same bits.
    """
    img = as_image(image)
    if img.dtype == np.uint16:
        if img.ndim == 2:
            return img / UINT16_PER_GREY_LEVEL
        wr, wg, wb = RGB2GRAY_WEIGHTS
        g16 = wr * img[:, :, 0] + wg * img[:, :, 1] + wb * img[:, :, 2]
        return np.floor(g16 + 0.5) / UINT16_PER_GREY_LEVEL  # g16 >= 0: floor(x + .5) is MATLAB round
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
