"""The rod and its motor, as the simavr harness models them (``firmware/sim/bmsim.c``).

First-order DC motor with inertia driven by the PWM duty through an H-bridge:
``v' = (vmax·u − v) / tau`` with ``u`` the duty above a static-friction dead band, less a constant
drag; the marker's path position advances with ``v``, and every slot of the tachometer disk gives
a beam break at the exact instant the position crosses it. The same parameters and defaults as
bmsim, so ``sim://`` and ``simavr://`` spin up alike and the conformance suite holds both to the
same expectations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Plant", "PlantParams", "slot_arc_m"]


def slot_arc_m(radius_mm: float, slots: int, gear: int = 1) -> float:
    """Marker travel between two beam breaks (m)."""
    return 2.0 * math.pi * (radius_mm / 1000.0) / (slots * gear)


@dataclass
class PlantParams:
    vmax: float = 5.0        # m/s of marker speed at 100 % duty, no load
    tau: float = 0.3         # s, mechanical time constant
    dead: float = 0.03       # duty fraction lost to static friction
    load: float = 0.0        # m/s of drag subtracted from the no-load speed
    jitter_us: float = 0.0   # gaussian sigma of the beam-break times
    pulse_frac: float = 0.3  # share of a slot period the beam stays interrupted
    glitch_us: float = 20.0  # width of a spurious pulse (``glitches=HZ``)


class Plant:
    """Marker speed ``v`` (m/s, signed: + = clockwise) and path position ``x`` (m)."""

    def __init__(self, params: PlantParams, arc_m: float):
        self.p = params
        self.arc_m = arc_m
        self.v = 0.0
        self.x = 0.0
        self.jammed = False

    def step(self, duty: int, ccw: bool, dt_s: float, rng) -> list[float]:
        """Advance ``dt_s`` at a constant duty (0..255); returns the beam-break offsets (s) into
        the step at which the marker path crossed a slot, in order."""
        u = duty / 255.0
        drive = (u - self.p.dead) / (1.0 - self.p.dead) if u > self.p.dead else 0.0
        target = (-1.0 if ccw else 1.0) * drive * self.p.vmax if duty else 0.0
        if target > 0:
            target = max(0.0, target - self.p.load)
        elif target < 0:
            target = min(0.0, target + self.p.load)
        if self.jammed:
            self.v = 0.0
            return []
        self.v += (target - self.v) * (1.0 - math.exp(-dt_s / self.p.tau))
        if abs(self.v) < 1e-6 and target == 0:
            self.v = 0.0
        v = self.v
        if v == 0.0:
            return []
        x0 = self.x
        x1 = x0 + v * dt_s
        self.x = x1
        # Slot boundaries k·arc strictly passed while moving from x0 to x1 (either direction).
        lo, hi = (x0, x1) if v > 0 else (x1, x0)
        k_first = math.floor(lo / self.arc_m) + 1
        k_last = math.floor(hi / self.arc_m)
        if v < 0 and hi == k_last * self.arc_m:
            k_last -= 1  # leaving a boundary backwards is not crossing it again
        out = []
        for k in range(k_first, k_last + 1):
            t = (k * self.arc_m - x0) / v
            if self.p.jitter_us > 0:
                t += rng.gauss(0.0, self.p.jitter_us * 1e-6)
            out.append(min(max(t, 1e-7), dt_s))
        out.sort()
        return out
