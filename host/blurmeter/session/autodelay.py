"""Automatic trigger delay: move the shutter instant until the marker sits at the crop centre.

The paper's authors tuned the beam-break → shutter delay by hand. Here each probe shot at a
level gives the marker's position in the frame, and the delay is corrected from it:

* along the motion the marker moves ``k = s · v`` px per ms of delay (``s``: signed px per mm of
  marker travel in image x, ``v``: measured speed in m/s, since 1 m/s = 1 mm/ms). The first
  correction uses the plan's guess of ``s``; after two probes at one level ``k`` is measured (a
  secant step), which also fixes a wrong guess of the scale or of the image direction, and the
  measured ``s`` is carried to the next levels;
* between levels the delay is predicted from the levels already tuned: the marker must travel a
  fixed arc ``D`` from the beam to the camera axis, less what it travels during the camera's own
  latency ``L``, so ``delay · v = D − L · v``. One tuned level gives ``D`` (``L`` = 0), two or
  more give both by least squares;
* a frame without the marker means the delay is far off: the tuner steps through delays around
  the last one (``+1, −1, +2, −2 … × search_step_mm / v``) until the marker appears.

:class:`DelayTuner` is pure (no rig, no camera): the session feeds it observations.
"""

from __future__ import annotations

import math

import numpy as np

from .plan import AutoDelay

__all__ = ["DelayTuner", "marker_offset_px", "MAX_DELAY_MS"]

MAX_DELAY_MS = 60000.0


def marker_offset_px(image, options) -> tuple[float | None, tuple | None]:
    """The marker's x offset from the crop centre (px; + = to the right) and its 1-based centre.

    Returns ``(None, None)`` when no marker stands out in the frame.
    """
    from ..pipeline.crop import crop_box, find_marker

    centre = find_marker(image)
    if centre is None:
        return None, None
    h, w = image.shape[:2]
    if options.crop_center == "auto":
        return 0.0, centre  # the crop follows the marker
    box = crop_box(w, h, options)
    cx = box.left + 1 + (box.width - 1) / 2.0
    return float(centre[0] - cx), centre


class DelayTuner:
    """Propose delays for one level after another (see the module docstring)."""

    def __init__(self, settings: AutoDelay, *, start_ms: float = 0.0):
        self.settings = settings
        self.start_ms = float(settings.initial_ms if settings.initial_ms is not None else start_ms)
        guess = settings.px_per_mm * (-1.0 if settings.cw_motion == "left" else 1.0)
        self.slope = {"CW": guess, "CCW": -guess}   # px per mm of marker travel, image x
        self.tuned: list[tuple[float, float]] = []  # (v m/s, delay ms) of centred levels
        #: A delay below 0 was asked for in this level (a correction or a search step was cut
        #: at 0 ms): the marker may pass the camera before any shot can open.
        self.below_zero = False
        self._probes: list[tuple[float, float, float]] = []
        self._search = 0
        self._direction = "CW"
        self._anchor = 0.0

    # -- between levels -------------------------------------------------------------------
    def predict(self, velocity: float) -> float:
        """Delay (ms) to try first at a level of ``velocity`` m/s."""
        if not self.tuned or velocity <= 0:
            return self.start_ms
        v = np.array([t[0] for t in self.tuned])
        travel = np.array([t[0] * t[1] for t in self.tuned])  # mm
        if len(self.tuned) >= 2 and np.ptp(v) > 1e-6:
            slope, intercept = np.polyfit(v, travel, 1)       # travel = D - L v
            d = (intercept + slope * velocity) / velocity
        else:
            d = float(np.mean(travel)) / velocity
        return _clamp(d)

    def begin_level(self, velocity: float, direction: str, start_ms: float | None = None) -> float:
        """Start tuning a level; returns the first delay to try (``start_ms`` or the prediction)."""
        self._probes = []
        self._search = 0
        self.below_zero = False
        self._direction = direction
        self._anchor = self.predict(velocity) if start_ms is None else _clamp(start_ms)
        return self._anchor

    def forget(self, velocity: float) -> None:
        """Drop what was learnt at a level (its delay no longer centres the marker)."""
        self.tuned = [t for t in self.tuned if abs(t[0] - velocity) > 0.005]

    # -- within a level -------------------------------------------------------------------
    def observe(self, delay_ms: float, speed_mps: float, offset_px: float | None) -> tuple[str, float]:
        """Record a probe; return ``(outcome, next delay ms)``.

        ``outcome`` is ``"centred"`` (keep ``delay_ms``), ``"adjust"`` (a correction from the
        marker's position) or ``"search"`` (marker not in the frame).
        """
        v = max(float(speed_mps), 1e-3)
        if offset_px is None:
            self._search += 1
            k = (self._search + 1) // 2
            sign = 1 if self._search % 2 else -1
            return "search", self._propose(self._anchor + sign * k * self.settings.search_step_mm / v)
        self._search = 0
        self._anchor = delay_ms
        self._probes.append((delay_ms, offset_px, v))
        if abs(offset_px) <= self.settings.tolerance_px:
            self.tuned.append((v, delay_ms))
            return "centred", delay_ms
        k = self._measured_k(v)
        if k is None:
            k = self.slope[self._direction] * v
        return "adjust", self._propose(delay_ms - offset_px / k)

    def _propose(self, delay_ms: float) -> float:
        if delay_ms < 0:
            self.below_zero = True
        return _clamp(delay_ms)

    def _measured_k(self, v: float) -> float | None:
        """px per ms from the last two probes with different delays; updates the carried slope."""
        if len(self._probes) < 2:
            return None
        (d0, x0, v0), (d1, x1, v1) = self._probes[-2], self._probes[-1]
        if abs(d1 - d0) < 1e-6:
            return None
        k = (x1 - x0) / (d1 - d0)
        if not math.isfinite(k) or abs(k) < 1e-6:
            return None
        s = k / (0.5 * (v0 + v1))
        self.slope[self._direction] = s
        self.slope["CCW" if self._direction == "CW" else "CW"] = -s
        return k


def _clamp(delay_ms: float) -> float:
    return float(min(max(delay_ms, 0.0), MAX_DELAY_MS))
