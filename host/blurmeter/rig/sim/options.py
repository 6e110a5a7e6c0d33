"""Query options of ``sim://`` URLs (docs/rig.md lists them for users)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from urllib.parse import parse_qsl, urlsplit

from .plant import MOTOR_FAMILY, PlantParams, family_motor, random_motor

__all__ = ["SimOptions", "parse_sim_url"]


@dataclass
class SimOptions:
    speedup: float | None = 1.0     # None = "max": as fast as the CPU allows (lock-step)
    seed: int = 0
    stall_after_s: float | None = None   # the rod jams this long after the port opens
    glitches_hz: float = 0.0        # spurious beam-break pulses per second
    unplug_after_s: float | None = None  # the port vanishes this long after opening ...
    replug_after_s: float = 3.0     # ... and comes back this much later (the board reboots)
    garbage: float = 0.0            # probability per line sent of an extra line of noise
    camera_mm: float = 15.0         # camera axis, arc distance downstream of the beam (mm)
    motor: str = "simavr"           # a MOTOR_FAMILY name, or "random" (drawn from `seed`)
    record: bool = True             # the board was tuned before: its EEPROM holds its plant's model
    plant: PlantParams = field(default_factory=PlantParams)


_PLANT_KEYS = {f.name for f in fields(PlantParams)}
_HELP = ("sim:// options: speedup=N|max, seed=S, stall[=S], glitches=HZ, unplug_after=S, "
         "replug_after=S, garbage=P, camera_mm=MM, motor=random|NAME, record=none, "
         + ", ".join(f"{k}=X" for k in sorted(_PLANT_KEYS)))


def _number(key: str, text: str, lo: float = 0.0, hi: float = math.inf) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"sim:// option {key}={text!r} is not a number") from None
    if not (lo <= value <= hi) or not math.isfinite(value):
        raise ValueError(f"sim:// option {key}={text!r} is outside {lo:g} … {hi:g}")
    return value


def parse_sim_url(url: str) -> SimOptions:
    """Options of ``sim://?speedup=50&seed=1&stall=2...``; ValueError names a bad one."""
    parts = urlsplit(url)
    if parts.scheme.lower() != "sim":
        raise ValueError(f"not a sim:// URL: {url!r}")
    if parts.netloc or parts.path not in ("", "/"):
        raise ValueError(f"sim:// takes only query options (sim://?speedup=50&seed=1), got {url!r}")
    opt = SimOptions()
    explicit: dict[str, float] = {}
    for key, value in parse_qsl(parts.query, keep_blank_values=True):
        k = key.lower()
        if k == "speedup":
            opt.speedup = None if value.lower() == "max" else _number(k, value, 1e-3, 1e6)
        elif k == "seed":
            opt.seed = int(_number(k, value, 0, 2**63))
        elif k == "stall":
            opt.stall_after_s = 0.0 if value == "" else _number(k, value)
        elif k == "glitches":
            opt.glitches_hz = _number(k, value, 0, 1000)
        elif k == "unplug_after":
            opt.unplug_after_s = _number(k, value)
        elif k == "replug_after":
            opt.replug_after_s = _number(k, value, 0, 3600)
        elif k == "garbage":
            opt.garbage = _number(k, value, 0, 1)
        elif k == "camera_mm":
            opt.camera_mm = _number(k, value, -10000, 10000)
        elif k == "record":
            if value != "none":
                raise ValueError(f"sim:// option record={value!r}: only record=none (a board without "
                                 "a motor record) is accepted")
            opt.record = False
        elif k == "motor":
            if value != "random" and value not in MOTOR_FAMILY:
                raise ValueError(f"sim:// option motor={value!r}: use random or one of "
                                 + ", ".join(MOTOR_FAMILY))
            opt.motor = value
        elif k in _PLANT_KEYS:
            explicit[k] = _number(k, value, 0 if k != "tau" else 1e-3)
        else:
            raise ValueError(f"unknown sim:// option {key!r} ({_HELP})")
    # The motor first, then any plant key given explicitly on top of it.
    base = opt.plant
    opt.plant = random_motor(opt.seed, base) if opt.motor == "random" else family_motor(opt.motor, base)
    for k, v in explicit.items():
        setattr(opt.plant, k, v)
    return opt
