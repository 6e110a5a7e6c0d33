"""Synthetic test frames: a dark disc on white, box-blurred horizontally, with Gaussian noise.

This is the spec §7 test image (disc diameter 128 px, grey 30 on 230, noise sd 2).
"""

from __future__ import annotations

import cv2
import numpy as np


def disc_image(blur: int = 1, seed: int = 0, size: int = 401, diameter: float = 128.0,
               offset: float = 0.0, noise: float = 2.0, fg: float = 30.0, bg: float = 230.0,
               shape: tuple[int, int] | None = None, center: tuple[float, float] | None = None):
    """Grey uint8 image (``size``×``size`` or ``shape`` = (H, W)) with a blurred, noisy disc.

    ``center`` is the 0-based (x, y) of the disc; default the image centre,
    moved right by ``offset`` px.
    """
    h, w = shape if shape is not None else (size, size)
    cx, cy = center if center is not None else ((w - 1) / 2 + offset, (h - 1) / 2)
    yy, xx = np.mgrid[:h, :w]
    img = np.full((h, w), bg)
    img[(yy - cy) ** 2 + (xx - cx) ** 2 <= (diameter / 2) ** 2] = fg
    if blur > 1:
        img = cv2.filter2D(img, -1, np.ones((1, blur)) / blur, borderType=cv2.BORDER_REPLICATE)
    if noise > 0:
        img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return np.clip(np.floor(img + 0.5), 0, 255).astype(np.uint8)


def rig_frame(blur: int = 20, seed: int = 0, width: int = 900, height: int = 1600):
    """An RGB rig-like frame: a blurred disc centred at the default crop centre (W/2, 720)."""
    grey = disc_image(blur, seed, shape=(height, width), center=(width / 2 - 1, 719.0))
    rgb = np.repeat(grey[:, :, None], 3, axis=2)
    rgb[:, :, 2] = np.clip(rgb[:, :, 2].astype(int) + 4, 0, 255)  # a slight tint
    return rgb
