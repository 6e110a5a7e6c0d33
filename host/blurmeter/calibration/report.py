"""The calibration report: both ranges of :func:`calibrate` (the paper's "07max" and "fullrange")."""

from __future__ import annotations

from dataclasses import dataclass, field

from .fitting import CalibrationError, FitReport, fit_forward, fit_inverse, level_stats


@dataclass
class CalibrationReport:
    """Both subsets of :func:`calibrate`.

    Attributes
    ----------
    restricted : FitReport or None
        Inverse fit on ``v <= max_velocity`` (None when ``max_velocity`` is None).
    full : FitReport
        Inverse fit on all levels.
    forward : dict
        ``{"restricted": ForwardFit | None, "full": ForwardFit}``.
    levels : list of LevelStat
        All levels.
    errors : dict
        ``{"restricted": why}`` when ``calibrate(..., partial=True)`` could fit the
        full range but not the restricted subset; empty otherwise.
    """

    restricted: FitReport | None
    full: FitReport
    forward: dict
    levels: list
    errors: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        out = {
            "restricted": self.restricted.to_dict() if self.restricted is not None else None,
            "full": self.full.to_dict(),
            "forward": {k: (f.to_dict() if f is not None else None) for k, f in self.forward.items()},
            "levels": [lv.to_dict() for lv in self.levels],
        }
        if self.errors:
            out["errors"] = dict(self.errors)
        return out


def calibrate(velocity, maq, *, degree: int = 2, max_velocity: float | None = 0.7,
              valid=None, partial: bool = False, level=None, velocity_u=None) -> CalibrationReport:
    """Fit the calibration on the restricted subset and on the full range.

    Parameters
    ----------
    velocity, maq : array_like
        Per-image velocity (m/s) and MAQ (px).
    degree : int, default 2
    max_velocity : float or None, default 0.7
        Restricted subset bound in m/s (the paper's "07max"); None skips it.
    valid : array_like, optional
        Per-image MAQ valid ratios, only used for the level table.
    partial : bool, default False
        When the full range can be fitted but the restricted subset cannot,
        return the report with ``restricted=None`` and the reason in
        ``errors["restricted"]`` instead of raising.
    level, velocity_u : array_like, optional
        Per-image nominal level and reference uncertainty (m/s) when ``velocity`` holds
        measured reference speeds (see :func:`~blurmeter.calibration.fit_inverse`).

    Returns
    -------
    CalibrationReport

    Raises
    ------
    CalibrationError
        If the full-range fit is impossible, or (unless ``partial``) the
        restricted one; the message names the subset.
    """
    ref = {"level": level, "velocity_u": velocity_u}
    full = fit_inverse(velocity, maq, degree, None, valid=valid, **ref)
    errors = {}
    restricted = None
    if max_velocity is not None:
        try:
            restricted = fit_inverse(velocity, maq, degree, max_velocity, valid=valid, **ref)
        except CalibrationError as exc:
            if not partial:
                raise
            errors["restricted"] = str(exc)
    forward = {"restricted": None, "full": None}
    for key, mv in (("full", None), ("restricted", max_velocity)):
        if key == "restricted" and max_velocity is None:
            continue
        try:
            forward[key] = fit_forward(velocity, maq, degree, mv, level=level)
        except CalibrationError:
            forward[key] = None  # the inverse fit succeeded; only the plot curve is missing
    return CalibrationReport(restricted, full, forward, level_stats(velocity, maq, valid, **ref), errors)

