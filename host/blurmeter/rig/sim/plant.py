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
import random
from dataclasses import dataclass

__all__ = ["MOTOR_FAMILY", "Plant", "PlantParams", "family_motor", "random_motor", "slot_arc_m"]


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


# The family of DC motors the firmware's speed controller must hold its figures on (issue 14;
# docs/firmware.md, "Motor family"; the same table as firmware/test/host/motor_family.h): gain in
# mm/s of marker speed per duty count above the dead band, dead band in counts, time constant in s.
MOTOR_FAMILY: dict[str, tuple[float, float, float]] = {
    "weak-free-fast": (7.5, 0.0, 0.3), "weak-free-slow": (7.5, 0.0, 2.0),
    "weak-sticky-fast": (7.5, 40.0, 0.3), "weak-sticky-slow": (7.5, 40.0, 2.0),
    "strong-free-fast": (30.0, 0.0, 0.3), "strong-free-slow": (30.0, 0.0, 2.0),
    "strong-sticky-fast": (30.0, 40.0, 0.3), "strong-sticky-slow": (30.0, 40.0, 2.0),
    "middle": (15.0, 20.0, 1.0), "plant.h": (15.0, 12.0, 0.8),
    "simavr": (5000.0 / (255 * 0.97), 0.03 * 255, 0.3),
}


def _params(gain: float, dead: float, tau: float, base: PlantParams) -> PlantParams:
    """bmsim's parameters for a motor given as gain (mm/s per count), dead band (counts), tau (s)."""
    return PlantParams(vmax=gain * (255.0 - dead) / 1000.0, tau=tau, dead=dead / 255.0,
                       load=base.load, jitter_us=base.jitter_us, pulse_frac=base.pulse_frac,
                       glitch_us=base.glitch_us)


def family_motor(name: str, base: PlantParams | None = None) -> PlantParams:
    """The named motor of :data:`MOTOR_FAMILY`; KeyError for an unknown name."""
    return _params(*MOTOR_FAMILY[name], base or PlantParams())


def random_motor(seed: int, base: PlantParams | None = None) -> PlantParams:
    """A motor drawn from the whole family: gain log-uniform in 7.5 .. 30 mm/s per count, dead band
    uniform in 0 .. 40 counts, tau log-uniform in 0.3 .. 2 s, redrawn until it reaches 1.5 m/s."""
    rng = random.Random(f"motor-{seed}")
    while True:
        gain = 7.5 * 4.0 ** rng.random()
        dead = 40.0 * rng.random()
        tau = 0.3 * (2.0 / 0.3) ** rng.random()
        if gain * (255.0 - dead) >= 1500.0:
            return _params(gain, dead, tau, base or PlantParams())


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
