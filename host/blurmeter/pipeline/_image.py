"""Validation of the image array handed to :func:`blurmeter.pipeline.analyze`."""

from __future__ import annotations

import os

import numpy as np


def as_image(image) -> np.ndarray:
    """Check an image array and bring it to a 2-D grey or H×W×3 RGB array.

    uint8 (and other integer arrays with values 0..255) are returned as uint8;
    uint16 arrays (16-bit files, and 10/12/14-bit camera data stored in them)
    are returned unchanged, so that grey conversion keeps their precision
    (:func:`blurmeter.pipeline.to_grey` brings them to the 0..255 scale). Float arrays are returned as float64 on the 0..255 scale: a float image
    whose maximum is <= 1 is taken to be on the [0, 1] scale and multiplied
    by 255, otherwise it is taken to be on [0, 255] already. An RGBA image
    loses its alpha channel.

    Raises
    ------
    TypeError
        Not an array of numbers (strings, objects, booleans, complex).
    ValueError
        Wrong number of dimensions or channels, empty, non-finite or
        out-of-range values.
    """
    if isinstance(image, (str, bytes, os.PathLike)):
        raise TypeError(f"expected an image array, got the path {os.fsdecode(image)!r}: read the file "
                        "first with blurmeter.read_image(path) (it says why a file cannot be read)")
    if not isinstance(image, np.ndarray):
        try:
            image = np.asarray(image)
        except Exception as exc:  # ragged lists and the like
            raise TypeError(f"image must be a numpy array, got {type(image).__name__}") from exc
    kind = image.dtype.kind
    if kind not in "uif":
        raise TypeError(f"image must hold numbers (uint8 or float), got dtype {image.dtype}")
    if image.ndim == 3:
        channels = image.shape[2]
        if channels == 4:
            image = image[:, :, :3]
        elif channels == 1:
            image = image[:, :, 0]
        elif channels != 3:
            raise ValueError(f"a 3-D image must have 3 (RGB) or 4 (RGBA) channels, "
                             f"got shape {image.shape}")
    elif image.ndim != 2:
        raise ValueError(f"image must be 2-D (grey) or H×W×3 (RGB), got shape {image.shape}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"image is empty (shape {image.shape})")
    if kind == "f":
        image = image.astype(np.float64, copy=False)
        if not np.all(np.isfinite(image)):
            raise ValueError("image contains NaN or infinite values")
        lo, hi = float(image.min()), float(image.max())
        if lo < 0 or hi > 255:
            raise ValueError(f"float image values must lie in [0, 1] or [0, 255], got {lo:g}..{hi:g}")
        return image * 255.0 if hi <= 1.0 else image
    if image.dtype == np.uint16:
        return image
    if image.dtype != np.uint8:
        lo, hi = int(image.min()), int(image.max())
        if lo < 0 or hi > 255:
            raise ValueError(f"integer image values must lie in 0..255, got {lo}..{hi}")
        image = image.astype(np.uint8)
    return image
