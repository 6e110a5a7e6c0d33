"""Blur estimators as plugins: image in, one value with its unit and a measurability verdict out.

>>> from blurmeter.estimators import get_estimator
>>> est = get_estimator("blur-length")
>>> r = est.measure(frame)                      # doctest: +SKIP
>>> r.value, r.unit, r.measurable, r.reason     # doctest: +SKIP

Built in (``docs/estimators.md``): ``maq`` (the paper's pipeline), ``blur-length``
(the project's physical smear length), ``cepstrum``, ``laplacian`` and
``blur-effect``. A plugin subclasses :class:`Estimator` and registers itself
with :func:`register`.
"""

from .base import Estimator, EstimatorError, EstimatorResult, grey_crop
from .blur_effect import BlurEffect
from .blur_length import BlurLength
from .cepstrum import CepstrumLength
from .laplacian import LaplacianVariance
from .maq import MaqEstimator
from .registry import ESTIMATORS, estimator_names, get_estimator, register

for _cls in (MaqEstimator, BlurLength, CepstrumLength, LaplacianVariance, BlurEffect):
    register(_cls)
del _cls

__all__ = [
    "Estimator", "EstimatorError", "EstimatorResult", "grey_crop", "register", "get_estimator",
    "estimator_names", "ESTIMATORS", "MaqEstimator", "BlurLength", "CepstrumLength",
    "LaplacianVariance", "BlurEffect",
]
