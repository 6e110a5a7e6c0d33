"""Rig frames with what real rigs put around the dot: a card on a dark wall, the rod, a
shadow, an LCD module below (the project's simulated dot and smear, composited).

Until the simulator draws these itself, they are the stand-in scene of the measurability
and marker-finder tests (issue 15): the dot is ``blurmeter.sim``'s, so its smear is the
physical one; the card's half-size and the shift (trigger jitter) are the test's to choose.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from blurmeter.sim import render_frame


@lru_cache(maxsize=32)
def _sim(velocity: float, seed: int):
    frame = render_frame(velocity, seed=seed)
    frame.image.setflags(write=False)
    return frame


def card_frame(velocity: float, *, seed: int = 0, shift=(0, 0), card_half=(170, 190),
               wall: float = 0.22, rod: bool = True, shadow: bool = True, lcd: bool = True):
    """``(rgb, (x, y))``: a simulated rig frame shifted by ``shift`` = (dx, dy) px, with the
    card (``card_half`` = half width, half height, px, about the dot) left as it is and the
    rest darkened to a wall at ``wall`` times the card's grey; the dot's true 0-based centre.
    """
    return _composite(float(velocity), int(seed), tuple(shift), tuple(card_half), float(wall),
                      bool(rod), bool(shadow), bool(lcd))


@lru_cache(maxsize=32)
def _composite(velocity, seed, shift, card_half, wall, rod, shadow, lcd):
    frame = _sim(velocity, seed)
    img = frame.image.astype(np.float32)
    h, w = img.shape[:2]
    mx, my = frame.marker_xy
    yy, xx = np.mgrid[:h, :w]
    hw, hh = card_half
    card = (np.abs(xx - mx) <= hw) & (np.abs(yy - my) <= hh)
    out = np.where(card[:, :, None], img, img * wall)
    if shadow:
        # A soft shadow beside the card, on the wall.
        band = (~card) & (xx > mx + hw) & (xx < mx + hw + 25) & (np.abs(yy - my - 12) <= hh)
        out[band] *= 0.6
    if rod:
        # A grey rod from the card's top edge up to the frame's top.
        bar = (~card) & (np.abs(xx - mx) <= 35) & (yy < my - hh)
        out[bar] = 150.0
    if lcd:
        # A black bezel with a neutral grey panel 300 px below the dot (a grey print of the module).
        top, left = int(my + 300), int(mx - 170)
        out[top:top + 170, left:left + 340] = 25.0
        out[top + 35:top + 135, left + 30:left + 310] = 120.0
    rgb = np.clip(out + 0.5, 0, 255).astype(np.uint8)
    dx, dy = shift
    rgb = np.roll(rgb, (dy, dx), axis=(0, 1))
    rgb.setflags(write=False)
    return rgb, (mx + dx, my + dy)
