"""MAQ -> velocity calibration (method spec §4.2) and the saved calibration model.

Units everywhere: velocity in m/s, MAQ in px (the image MAQ of the
pipeline, mean |q| over the valid rows). One module per concept:

* :mod:`.fitting`: :func:`level_stats` (image MAQs grouped by velocity level),
  :func:`fit_inverse` (the primary ``v = sum_j a_j * qbar**j`` on level means,
  with leave-one-image-out CV), :func:`fit_forward` (``qbar = poly(v)``, for
  plots) and :func:`fit_polynomial`.
* :mod:`.report`: :func:`calibrate` runs both fits on the restricted subset
  (v <= 0.7 m/s by default, the paper's "07max") and on all levels
  ("fullrange").
* :mod:`.figure`: :func:`plot_calibration` draws a report (``calibration.png``).
* :mod:`.model`: :class:`CalibrationModel`, the versioned JSON model file used
  by ``blurmeter estimate``, and its :class:`Estimate`.

Exact definitions are in ``docs/calibration.md``.
"""

# Private helpers stay importable from here as before the split (other branches used them).
from ._pipeline import _MISSING, _jsonable, _pipeline_dict, _same, _show, crop_spec  # noqa: F401
from ._poly import is_monotonic as _is_monotonic  # noqa: F401
from ._poly import metrics as _metrics  # noqa: F401
from ._poly import polyval as _polyval  # noqa: F401
from .fitting import _arrays, _subset, _subset_name  # noqa: F401
from .model import _REQUIRED_MODEL, _REQUIRED_TOP, _num  # noqa: F401
from .fitting import (LEVEL_DECIMALS, SUBSET_TOLERANCE, CalibrationError, FitReport, ForwardFit,
                      LevelStat, fit_forward, fit_inverse, fit_polynomial, level_stats)
from .model import (LEGACY_ESTIMATOR, MODEL_FORMAT, MODEL_VERSION, CalibrationModel, Estimate, Estimates,
                    EstimatorMismatchError, EstimatorParamsMismatchError, EstimatorRevisionError, ModelError,
                    ModelMismatchError)
from .report import CalibrationReport, calibrate

from .figure import plot_calibration, save_calibration_figure

__all__ = [
    "CalibrationError",
    "CalibrationModel",
    "CalibrationReport",
    "Estimate",
    "Estimates",
    "EstimatorMismatchError",
    "EstimatorParamsMismatchError",
    "EstimatorRevisionError",
    "LEGACY_ESTIMATOR",
    "FitReport",
    "ForwardFit",
    "LevelStat",
    "ModelError",
    "ModelMismatchError",
    "calibrate",
    "crop_spec",
    "fit_forward",
    "fit_inverse",
    "fit_polynomial",
    "level_stats",
    "plot_calibration",
    "save_calibration_figure",
    "MODEL_FORMAT",
    "MODEL_VERSION",
]
