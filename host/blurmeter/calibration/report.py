"""The calibration report: both ranges of :func:`calibrate` (the paper's "07max" and "fullrange")."""

from __future__ import annotations

from dataclasses import dataclass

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
    """

    restricted: FitReport | None
    full: FitReport
    forward: dict
    levels: list

    def to_dict(self) -> dict:
        return {
            "restricted": self.restricted.to_dict() if self.restricted is not None else None,
            "full": self.full.to_dict(),
            "forward": {k: (f.to_dict() if f is not None else None) for k, f in self.forward.items()},
            "levels": [lv.to_dict() for lv in self.levels],
        }


def calibrate(velocity, maq, *, degree: int = 2, max_velocity: float | None = 0.7,
              valid=None) -> CalibrationReport:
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

    Returns
    -------
    CalibrationReport

    Raises
    ------
    CalibrationError
        If either inverse fit is impossible (the message names the subset).
    """
    full = fit_inverse(velocity, maq, degree, None)
    restricted = fit_inverse(velocity, maq, degree, max_velocity) if max_velocity is not None else None
    forward = {"restricted": None, "full": None}
    for key, mv in (("full", None), ("restricted", max_velocity)):
        if key == "restricted" and max_velocity is None:
            continue
        try:
            forward[key] = fit_forward(velocity, maq, degree, mv)
        except CalibrationError:
            forward[key] = None  # the inverse fit succeeded; only the plot curve is missing
    return CalibrationReport(restricted, full, forward, level_stats(velocity, maq, valid))

