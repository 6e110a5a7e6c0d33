"""Each image's measured reference speed, and which velocity a batch's fit is on."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["REFERENCE_COLUMNS", "REFERENCE_U_COLUMN", "FitVelocities", "fit_velocities",
           "item_reference", "attach_references"]

#: Manifest columns read as the measured reference speed (m/s) of each image, first found wins
#: (docs/reference.md): ours (a session's images/manifest.csv too), the independent renderer's,
#: and an older session's one-revolution average. ``blurmeter simulate``'s ``velocity_actual``
#: is not one: those datasets stand for the paper's labelled sets, fitted on the nominal.
REFERENCE_COLUMNS = ("reference_velocity", "actual_velocity", "measured_velocity")
#: Manifest column with each reference's standard uncertainty (m/s); without it, 0.
REFERENCE_U_COLUMN = "reference_uncertainty"


@dataclass
class FitVelocities:
    """The velocities a calibration is fitted on (see :func:`fit_velocities`).

    ``velocity`` per record (m/s); ``level`` the nominal level keys and ``u`` the reference
    uncertainties (m/s) when ``source`` is ``"reference"`` (None for ``"nominal"``); ``note``
    says why the nominal was used when the reference was only the default.
    """

    velocity: np.ndarray
    level: np.ndarray | None
    u: np.ndarray | None
    source: str
    note: str = ""

    def fit_kwargs(self) -> dict:
        """The ``level``/``velocity_u`` arguments of :func:`blurmeter.calibration.calibrate`."""
        return {} if self.source == "nominal" else {"level": self.level, "velocity_u": self.u}


def fit_velocities(records, velocity: str | None = None, *, what: str = "the dataset") -> FitVelocities:
    """Which velocity the fit uses: the measured reference (default) or the nominal level.

    ``velocity``: ``"reference"`` (required: a record without one is an error), ``"nominal"``
    (the paper's: the label) or None (the reference when every record has one, else the
    nominal with a note naming what is missing). An unknown reference uncertainty counts as 0.

    Raises
    ------
    ValueError
        ``velocity="reference"`` and some record has no reference, or an unknown ``velocity``.
    """
    if velocity not in (None, "reference", "nominal"):
        raise ValueError(f"velocity must be 'reference' or 'nominal', got {velocity!r}")
    nominal = np.array([r.velocity for r in records], dtype=float)
    if velocity == "nominal" or (velocity is None and not records):
        return FitVelocities(nominal, None, None, "nominal")
    ref = np.array([r.reference_velocity for r in records], dtype=float)
    missing = int(np.sum(~np.isfinite(ref)))
    if missing:
        why = (f"{what} has no measured reference velocity" if missing == len(records) else
               f"{missing} of {len(records)} images of {what} have no measured reference velocity")
        if velocity == "reference":
            raise ValueError(f"cannot fit on the reference velocity: {why} (use the nominal level: "
                             "--velocity nominal)")
        return FitVelocities(nominal, None, None, "nominal",
                             f"{why} (a manifest.csv column {' or '.join(REFERENCE_COLUMNS[:2])}): "
                             "fitted on the nominal level velocities")
    u = np.array([r.reference_uncertainty for r in records], dtype=float)
    return FitVelocities(ref, nominal, np.where(np.isfinite(u), u, 0.0), "reference")


def item_reference(item) -> tuple[float, float]:
    """A dataset item's measured reference speed and its uncertainty (m/s) from its manifest
    columns (:data:`REFERENCE_COLUMNS`, :data:`REFERENCE_U_COLUMN`); NaN where there is none
    (a blank, negative or non-numeric cell included)."""
    extra = {str(k).strip().lower(): v for k, v in (getattr(item, "extra", None) or {}).items()}

    def number(text):
        try:
            x = float(text)
        except (TypeError, ValueError):
            return math.nan
        return x if math.isfinite(x) and x >= 0 else math.nan

    name = next((c for c in REFERENCE_COLUMNS if c in extra), None)
    return (math.nan, math.nan) if name is None else (number(extra[name]), number(extra.get(REFERENCE_U_COLUMN)))


def attach_references(records: list, item) -> list:
    """Copy a dataset item's measured reference (:func:`item_reference`) into its records."""
    ref, u = item_reference(item)
    for r in records:
        r.reference_velocity, r.reference_uncertainty = ref, u
    return records
