"""blurmeter: measure motion blur against known velocity.

The public API is re-exported here; see ``docs/method.md`` for the method.

>>> from blurmeter import analyze
"""

__version__ = "0.1.0"

# Calibration (calibration/), datasets and image I/O (datasets.py, imageio.py).
from .calibration import (  # noqa: E402
    CalibrationError,
    CalibrationModel,
    CalibrationReport,
    Estimate,
    FitReport,
    ModelError,
    ModelMismatchError,
    calibrate,
    fit_forward,
    fit_inverse,
    fit_polynomial,
    level_stats,
)
from .datasets import Dataset, DatasetError, DatasetItem, load_dataset  # noqa: E402
from .imageio import IMAGE_EXTENSIONS, ImageReadError, read_image  # noqa: E402

# The MAPE-ROPE-MAQ pipeline (pipeline/) and its overlay (overlay.py).
from .pipeline import (  # noqa: E402
    PRESETS,
    AnalysisResult,
    CropBox,
    PipelineOptions,
    RowOutputs,
    analyze,
    resolve_options,
)

# Simulated rig frames, datasets and the illustrative trajectory model (sim/).
from .sim import (  # noqa: E402
    SceneConfig,
    SimFrame,
    SimulationError,
    encode_jpeg,
    parse_levels,
    render_frame,
    write_dataset,
)

# Blur estimators as plugins (estimators/); the evaluation lives in blurmeter.evaluation.
from .estimators import (  # noqa: E402
    Estimator,
    EstimatorError,
    EstimatorResult,
    estimator_names,
    get_estimator,
)

# Measure an image, then judge it: the one path of every command and the window (measurement.py).
from .measurement import (  # noqa: E402
    CropFacts,
    Measurement,
    ModelEstimate,
    estimate_with_model,
    measure,
    measure_each,
)
