"""The MAPE–ROPE–MAQ scanline pipeline (``docs/method.md``; spec in ``/work/shared/method-spec.md``).

>>> from blurmeter.pipeline import analyze
>>> result = analyze(frame)            # doctest: +SKIP
>>> result.maq, result.valid["maq"]    # doctest: +SKIP

Stages are pure functions, one module per concept: :mod:`.grey`,
:mod:`.crop`, :mod:`.normalize`, :mod:`.mape`, :mod:`.rope`, :mod:`.maq`,
:mod:`.summary`; :mod:`.measurability` judges whether the crop holds a marker
to measure; :mod:`.options` holds the options and presets and
:mod:`.direct` a deliberately direct O(M·N²) oracle used by the tests.
The row stages run as compiled kernels when they are built (``_ckernels.c``)
and as numpy otherwise, with the same results; :func:`backend` tells which.
"""

from ._compiled import backend, kernels_error, set_backend
from .analysis import analyze, analyze_rows
from .crop import CropBox, apply_crop, crop_box, find_marker, marker_centre
from .marker import MarkerFind, crop_clutter, locate_marker
from .grey import RGB2GRAY_WEIGHTS, to_grey
from .measurability import (MarkerContrast, MeasurabilityOptions, OffsetTrend, Verdict, judge,
                            marker_contrast, marker_offset)
from .options import OPTION_CHOICES, PRESETS, PipelineOptions, option_names, resolve_options
from .result import REJECTION_CODES, AnalysisResult, RowOutputs

__all__ = [
    "analyze", "analyze_rows", "AnalysisResult", "RowOutputs", "REJECTION_CODES",
    "PipelineOptions", "PRESETS", "OPTION_CHOICES", "option_names", "resolve_options",
    "CropBox", "crop_box", "apply_crop", "find_marker", "marker_centre", "MarkerFind", "crop_clutter",
    "locate_marker", "to_grey", "RGB2GRAY_WEIGHTS",
    "backend", "set_backend", "kernels_error",
    "MarkerContrast", "MeasurabilityOptions", "OffsetTrend", "Verdict", "judge", "marker_contrast",
    "marker_offset",
]
