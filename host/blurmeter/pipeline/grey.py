"""Grey conversion with MATLAB ``rgb2gray`` semantics (spec §1.1)."""

from __future__ import annotations

import numpy as np

from ._image import as_image
from ._numeric import matlab_round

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
    wr, wg, wb = RGB2GRAY_WEIGHTS
    rgb = img.astype(np.float64, copy=False)
    grey = wr * rgb[:, :, 0] + wg * rgb[:, :, 1] + wb * rgb[:, :, 2]
    if img.dtype == np.uint8:
        return np.clip(matlab_round(grey), 0, 255).astype(np.uint8)
    return grey
