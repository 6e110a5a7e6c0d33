"""Models that put a real frame's reading at an impossible speed, for every estimator.

Issue 15 item 6: an estimate beyond the calibrated span by more than the documented margin
(``MeasurabilityOptions.extrapolation_margin``, 25 % of its width), or below zero by more than
its 95 % interval, is ``not measurable`` in every entry point that gives a speed (``estimate``
and the window), whatever the estimator. The frame is a real simulated rig frame that every
estimator measures; only the model is made up, around the value that estimator read.
"""

from __future__ import annotations

import numpy as np

from blurmeter.calibration import CalibrationModel
from blurmeter.estimators import ESTIMATORS, get_estimator
from blurmeter.measurement import measure
from blurmeter.pipeline import resolve_options

#: case -> the words of the refusal (measurement._outside_possible).
CASES = {"beyond-span": "beyond the calibrated span", "below-zero": "below zero by more than its 95 %"}


def frame_and_values():
    """A 0.5 m/s rig frame and every estimator's measured value of it."""
    from blurmeter.sim import render_frame

    image = render_frame(0.5, seed=12).image
    values = {}
    for name in ESTIMATORS:
        m = measure(image, None, name)
        assert m.measurable, (name, m.reason)      # else the test below would prove nothing
        values[name] = m.value
    return image, values


def impossible_model(name: str, value: float, case: str) -> CalibrationModel:
    """A linear model of ``name`` on which ``value`` reads an impossible speed.

    ``beyond-span``: the calibrated values span [value - 5w, value - 4w] (w > 0), so ``value``
    lies 4 widths beyond it. ``below-zero``: the span [value - w, value + w] holds it and
    the model reads -0.08 m/s there (inside the 0.25 margin of the 0-1 m/s range, outside
    twice its ± of ~0.01 m/s).
    """
    w = max(abs(value) * 0.2, 1.0)
    lo, hi = (value - 5 * w, value - 4 * w) if case == "beyond-span" else (value - w, value + w)
    slope = 1.0 / (hi - lo)                       # 0 .. 1 m/s over the span
    v_at = -0.08 if case == "below-zero" else None
    intercept = (-0.08 - slope * value) if v_at is not None else -slope * lo
    est = get_estimator(name).record()
    return CalibrationModel([intercept, slope], (lo, hi), (0.0, 1.0), resolve_options("reference"),
                            residual_sd_mps=0.005, cv_rmse_mps=0.005,
                            metrics={"n_levels": 7, "fit_maq_px": list(np.linspace(lo, hi, 7))},
                            estimator={"name": est["name"], "unit": est["unit"],
                                       "revision": est["revision"], "params": est["params"]})
