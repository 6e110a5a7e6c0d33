"""Private: the 16x4 character LCD that shows the speed in the simulated scene.

The paper's images carry the velocity on an LCD in the scene (§3.1). The module
is drawn as a green PCB (reflective, lit like the paper) with a black bezel and
a blue back-lit window (emissive, so it ignores the room light) whose white
characters are rendered with OpenCV's Hershey font.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from .scene import SceneConfig

# Physical size of a common 16x4 I2C module at the marker plane (m).
_PCB_M = (0.087, 0.060)
_WINDOW_M = (0.062, 0.026)
_PCB_REFLECTANCE = np.array([0.07, 0.22, 0.09], dtype=np.float32)
_BEZEL_REFLECTANCE = np.array([0.03, 0.03, 0.03], dtype=np.float32)
_BACKLIGHT = np.array([0.05, 0.12, 0.55], dtype=np.float32)   # linear, emissive
_PIXEL_ON = np.array([0.62, 0.68, 0.78], dtype=np.float32)    # linear, emissive


def lcd_box(scene: SceneConfig) -> tuple[int, int, int, int]:
    """(y0, y1, x0, x1) of the LCD module in the frame (end-exclusive), clipped to the frame."""
    ppm = scene.px_per_m
    w = int(round(_PCB_M[0] * ppm))
    h = int(round(_PCB_M[1] * ppm))
    cx, cy = scene.lcd_center_px
    x0 = int(round(cx - w / 2))
    y0 = int(round(cy - h / 2))
    x0c, y0c = max(x0, 0), max(y0, 0)
    x1c = min(x0 + w, scene.frame_width_px)
    y1c = min(y0 + h, scene.frame_height_px)
    return y0c, y1c, x0c, x1c


def _window(scene: SceneConfig, shape) -> tuple[int, int, int, int]:
    ppm = scene.px_per_m
    hh, ww = shape[:2]
    w = int(round(_WINDOW_M[0] * ppm))
    h = int(round(_WINDOW_M[1] * ppm))
    x0 = (ww - w) // 2
    y0 = (hh - h) // 2 - int(round(0.004 * ppm))
    return max(y0, 0), min(y0 + h, hh), max(x0, 0), min(x0 + w, ww)


@functools.lru_cache(maxsize=4)
def _panel(scene: SceneConfig) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    from ._raster import background  # local import: _raster imports nothing from here

    y0, y1, x0, x1 = lcd_box(scene)
    radiance = background(scene)["radiance"][y0:y1, x0:x1]
    patch = radiance * _PCB_REFLECTANCE
    win = _window(scene, patch.shape)
    by0, by1, bx0, bx1 = win
    m = max(2, int(round(0.003 * scene.px_per_m)))
    patch[max(by0 - m, 0):by1 + m, max(bx0 - m, 0):bx1 + m] = (
        radiance[max(by0 - m, 0):by1 + m, max(bx0 - m, 0):bx1 + m] * _BEZEL_REFLECTANCE)
    gains = np.asarray(scene.channel_gains_rgb, dtype=np.float32)
    patch[by0:by1, bx0:bx1] = _BACKLIGHT * gains
    patch.setflags(write=False)
    return patch, win


def render_lcd(scene: SceneConfig, lines: list[str]) -> tuple[tuple[int, int, int, int], np.ndarray]:
    """Linear (h, w, 3) float32 radiance of the LCD module showing ``lines`` (<= 4 x 16 chars).

    Returns the module's frame box ``(y0, y1, x0, x1)`` and the patch.
    """
    panel, (wy0, wy1, wx0, wx1) = _panel(scene)
    patch = panel.copy()
    mask = np.zeros((wy1 - wy0, wx1 - wx0), dtype=np.uint8)
    rows = 4
    cell_h = mask.shape[0] / rows
    scale = cell_h / 26.0
    for i, text in enumerate(lines[:rows]):
        baseline = int(round((i + 0.8) * cell_h))
        cv2.putText(mask, text[:16], (int(round(0.03 * mask.shape[1])), baseline),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.75 * scale, 255, 1, cv2.LINE_AA)
    alpha = (mask.astype(np.float32) / 255.0)[:, :, None]
    gains = np.asarray(scene.channel_gains_rgb, dtype=np.float32)
    window = patch[wy0:wy1, wx0:wx1]
    patch[wy0:wy1, wx0:wx1] = window * (1.0 - alpha) + (_PIXEL_ON * gains) * alpha
    return lcd_box(scene), patch
