"""The speed reference a calibration is fitted on, and its uncertainty budget (docs/reference.md).

The rig's "known velocity" is a measurement: the tachometer times the beam breaks of the
rod's slots and the board reports ``v = slot arc / slot period``. This module turns what the
board reports into a reference speed with a standard (1-sigma) uncertainty:

* :func:`quantisation_u`: the resolution of the reported number (integer mm/s, rounded) and of
  the edge timestamps (``micros()``, 4 us steps on a 16 MHz AVR);
* :func:`stability_spread`: mean and sample standard deviation of the speed readings of a
  level while the board reported it stable;
* :func:`reference_u`: both in quadrature.

Units: m/s, s. The slot arc defaults to the firmware's geometry (``firmware/include/config.h``:
R = 500 mm, 20 slots, gear 1: 2 pi R / 20 = 157.080 mm).
"""

from __future__ import annotations

import math
import re

import numpy as np

__all__ = ["VELOCITY_SOURCES", "MARKER_RADIUS_M", "SLOTS_PER_REV", "SLOT_ARC_M", "REPORT_STEP_MPS",
           "TIMESTAMP_STEP_S", "quantisation_u", "stability_spread", "reference_u", "slot_arc_from_banner"]

#: What a calibration's velocities can be: the measured reference or the nominal level (the paper's).
VELOCITY_SOURCES = ("reference", "nominal")
MARKER_RADIUS_M = 0.5
SLOTS_PER_REV = 20
SLOT_ARC_M = 2 * math.pi * MARKER_RADIUS_M / SLOTS_PER_REV
#: The board reports speeds as whole mm/s, rounded (``(arc_nm + T/2) / T_us``): one step is 1 mm/s.
REPORT_STEP_MPS = 0.001
#: Resolution of the beam-edge timestamps: Arduino ``micros()`` counts in 4 us steps at 16 MHz.
TIMESTAMP_STEP_S = 4e-6


def quantisation_u(velocity, *, slot_arc_m: float = SLOT_ARC_M, report_step_mps: float = REPORT_STEP_MPS,
                   timestamp_step_s: float = TIMESTAMP_STEP_S):
    """Standard uncertainty (m/s) of one reported slot speed from the tachometer's resolution.

    Two terms in quadrature: the rounding of the reported value to ``report_step_mps``
    (uniform, ``step / sqrt(12)``) and the timestamp steps at both ends of the slot period
    (the difference of two uniform roundings is triangular, ``step / sqrt(6)``), propagated
    through ``v = arc / T``: ``dv = v**2 / arc * dT``.

    Parameters
    ----------
    velocity : float or array_like
        Reported speed (m/s); its sign is ignored.

    Returns
    -------
    float or numpy.ndarray
        Standard uncertainty in m/s (NaN for a NaN speed).
    """
    v = np.abs(np.asarray(velocity, dtype=float))
    rounding = report_step_mps / math.sqrt(12.0)
    timing = v ** 2 / slot_arc_m * timestamp_step_s / math.sqrt(6.0)
    out = np.sqrt(rounding ** 2 + timing ** 2)
    return float(out) if out.ndim == 0 else out


def stability_spread(readings) -> tuple[int, float, float]:
    """``(n, mean, sd)`` of speed readings (m/s); sd is the sample sd (ddof 1), NaN below 2 readings."""
    x = np.asarray([r for r in readings if r is not None], dtype=float)
    x = x[np.isfinite(x)]
    n = int(x.size)
    mean = float(np.mean(x)) if n else math.nan
    sd = float(np.std(x, ddof=1)) if n >= 2 else math.nan
    return n, mean, sd


def reference_u(velocity, spread_sd=math.nan, **geometry):
    """Combined standard uncertainty (m/s) of a reference speed: quantisation and the level's
    stability spread in quadrature (an unknown spread, NaN, counts as 0)."""
    q = np.asarray(quantisation_u(velocity, **geometry), dtype=float)
    s = np.asarray(spread_sd, dtype=float)
    out = np.sqrt(q ** 2 + np.where(np.isfinite(s), s, 0.0) ** 2)
    return float(out) if out.ndim == 0 else out


def slot_arc_from_banner(banner: str | None) -> float:
    """The slot arc (m) a board's banner states (``SLOTS,<n>,RADIUS_MM,<r>``); the default rig's
    when the banner does not say."""
    m = re.search(r"SLOTS,(\d+),RADIUS_MM,([0-9.]+)", banner or "")
    if not m:
        return SLOT_ARC_M
    slots, radius_mm = int(m.group(1)), float(m.group(2))
    if slots <= 0 or not radius_mm > 0:
        return SLOT_ARC_M
    return 2 * math.pi * radius_mm / 1000.0 / slots
