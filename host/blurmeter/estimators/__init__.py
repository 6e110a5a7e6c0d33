"""Blur estimators as plugins: image in, one value with its unit and a measurability verdict out.

>>> from blurmeter.estimators import get_estimator
>>> est = get_estimator("blur-length")
>>> r = est.measure(frame)                      # doctest: +SKIP
>>> r.value, r.unit, r.measurable, r.reason     # doctest: +SKIP

Built in (``docs/estimators.md``): ``maq`` (the paper's pipeline), ``blur-length``
(the project's physical smear length), ``cepstrum``, ``laplacian`` and
``blur-effect``. A plugin subclasses :class:`Estimator` and registers itself
with :func:`register`. Commands name one by spec, ``NAME[:key=value,...]``
(:func:`parse_estimator_spec`, :func:`estimator_from_spec`).
"""

from .base import Estimator, EstimatorError, EstimatorResult, grey_crop
from .blur_effect import BlurEffect
from .blur_length import BlurLength
from .cepstrum import CepstrumLength
from .laplacian import LaplacianVariance
from .maq import MaqEstimator
from .registry import (ESTIMATORS, estimator_from_spec, estimator_names, estimator_param_names,
                       format_estimator_spec, get_estimator, param_differences, parse_estimator_spec,
                       register, stated_params)

for _cls in (MaqEstimator, BlurLength, CepstrumLength, LaplacianVariance, BlurEffect):
    register(_cls)
del _cls

__all__ = [
    "Estimator", "EstimatorError", "EstimatorResult", "grey_crop", "register", "get_estimator",
    "estimator_names", "ESTIMATORS", "MaqEstimator", "BlurLength", "CepstrumLength",
    "LaplacianVariance", "BlurEffect", "parse_estimator_spec", "estimator_from_spec",
    "format_estimator_spec", "estimator_param_names", "param_differences", "stated_params",
]
