"""Diagnostic overlay of one analysis: what MAPE, ROPE and MAQ found on every row.

:func:`render_overlay` draws on the enlarged grey crop:

* MAPE candidates — the lags ``p`` (cyan) and ``p̄`` (magenta) used as 1-based
  column positions, as the quantification does, where they fall in the crop;
* ROPE origins ``ĵ`` (yellow), after the threshold;
* kept MAQ pairs (green segment from the chosen candidate to ``ĵ``);

with a legend band below the crop that also states the image MAQ.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

__all__ = ["render_overlay", "save_png", "OVERLAY_COLOURS"]

#: RGB colours of the overlay marks.
OVERLAY_COLOURS = {
    "p": (0, 200, 255),
    "p_bar": (255, 0, 200),
    "j_hat": (255, 220, 0),
    "maq": (0, 220, 0),
}

_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _legend(width: int, result, scale: float) -> np.ndarray:
    band_h = int(round(34 * scale)) + 8
    band = np.full((band_h, width, 3), 255, dtype=np.uint8)
    fs = 0.42 * scale
    th = max(1, int(round(scale)))
    items = (("p", "MAPE p"), ("p_bar", "MAPE p-bar"), ("j_hat", "ROPE j"), ("maq", "kept MAQ pair"))
    x = 6
    y1 = int(round(12 * scale)) + 2
    for key, label in items:
        cv2.circle(band, (x + 4, y1 - 4), max(2, int(round(3 * scale))), OVERLAY_COLOURS[key], -1)
        cv2.putText(band, label, (x + 12, y1), _FONT, fs, (0, 0, 0), th, cv2.LINE_AA)
        x += 12 + cv2.getTextSize(label, _FONT, fs, th)[0][0] + 12
    maq = result.maq
    text = (f"MAQ {maq:.2f} px, valid MAPE {result.valid['mape']:.2f} ROPE {result.valid['rope']:.2f} "
            f"MAQ {result.valid['maq']:.2f}" if math.isfinite(maq) else f"MAQ NaN: {result.reason}")
    cv2.putText(band, text, (6, y1 + int(round(16 * scale))), _FONT, fs, (0, 0, 0), th, cv2.LINE_AA)
    return band


def render_overlay(result, scale: int = 2, legend: bool = True) -> np.ndarray:
    """Draw the per-row MAPE/ROPE/MAQ outputs of an analysis on its crop.

    Parameters
    ----------
    result : AnalysisResult
        From :func:`blurmeter.pipeline.analyze`.
    scale : int
        Enlargement factor of the crop (nearest neighbour), >= 1.
    legend : bool
        Draw the legend band below the crop (a saved picture). The window draws its own
        legend in its font instead: a band drawn into the image shrinks with the view and
        was unreadable at display size.

    Returns
    -------
    ndarray, shape (scale*H [+ legend], scale*W, 3), uint8
        RGB image. A result without a crop (e.g. the image was too small)
        gives a legend band carrying the reason only.
    """
    scale = int(scale)
    if scale < 1:
        raise ValueError(f"scale must be >= 1, got {scale}")
    grey = result.crop_grey
    if grey.size == 0:
        return _legend(max(320, 160 * scale), result, 1.0)
    h, w = grey.shape
    canvas = cv2.resize(np.repeat(grey[:, :, None], 3, axis=2), (w * scale, h * scale),
                        interpolation=cv2.INTER_NEAREST)
    rows = result.rows
    radius = max(1, scale // 2)

    def px(col1: float, row0: int) -> tuple[int, int]:
        # 1-based column -> centre of the enlarged pixel.
        return (int((col1 - 1) * scale + scale // 2), int(row0 * scale + scale // 2))

    def inside(col1: float) -> bool:
        return math.isfinite(col1) and 1 <= col1 <= w

    for i in range(len(rows)):
        for key in ("p", "p_bar", "j_hat"):
            c = float(getattr(rows, key)[i])
            if inside(c):
                cv2.circle(canvas, px(c, i), radius, OVERLAY_COLOURS[key], -1)
    kept = np.flatnonzero(np.isfinite(rows.q))
    for i in kept:
        j = float(rows.j_hat[i])
        c = j - float(rows.q[i])  # the chosen candidate
        a, b = px(min(max(c, 1.0), w), i), px(j, i)
        cv2.line(canvas, a, b, OVERLAY_COLOURS["maq"], max(1, scale // 2))
        cv2.circle(canvas, b, radius + 1, OVERLAY_COLOURS["j_hat"], -1)
    if not legend:
        return canvas
    return np.vstack([canvas, _legend(canvas.shape[1], result, max(1.0, scale / 2))])


def save_png(path, rgb: np.ndarray) -> Path:
    """Write an RGB uint8 image as PNG (the parent folder must exist).

    Raises
    ------
    OSError
        The file could not be written.
    """
    path = Path(path)
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"save_png expects an H×W×3 uint8 RGB image, got {rgb.dtype} {rgb.shape}")
    ok, data = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not encode {path} as PNG")
    try:
        path.write_bytes(data.tobytes())
    except OSError as exc:
        raise OSError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path
