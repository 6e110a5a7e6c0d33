"""Regenerate ``docs/img/overlay.png``: the diagnostic overlay of one simulated rig frame.

Uses ``blurmeter.sim.render_frame`` (0.5 m/s, seed 1) when the simulator is
installed, otherwise the spec §7 synthetic disc (L = 35 px, seed 1). Run:
``python bench/make_overlay_figure.py [OUT.png]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from blurmeter.overlay import render_overlay, save_png
from blurmeter.pipeline import analyze


def frame() -> tuple[np.ndarray, str]:
    try:
        from blurmeter.sim import render_frame

        return render_frame(0.5, seed=1).image, "simulated rig frame, 0.5 m/s"
    except Exception:
        yy, xx = np.mgrid[:1600, :900]
        img = np.where((yy - 719) ** 2 + (xx - 449) ** 2 <= 64 ** 2, 30.0, 230.0)
        img = cv2.filter2D(img, -1, np.ones((1, 35)) / 35, borderType=cv2.BORDER_REPLICATE)
        img = img + np.random.default_rng(1).normal(0, 2, img.shape)
        grey = np.clip(np.floor(img + 0.5), 0, 255).astype(np.uint8)
        return np.repeat(grey[:, :, None], 3, axis=2), "synthetic disc, L = 35 px"


def main() -> int:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / "docs/img/overlay.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    image, label = frame()
    result = analyze(image)
    save_png(out, render_overlay(result, scale=2))
    print(f"{out}: {label}; MAQ {result.maq:.2f} px, validity {result.valid['maq']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
