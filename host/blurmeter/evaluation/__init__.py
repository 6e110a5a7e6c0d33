"""The paper's evaluation and the project's studies (``docs/evaluation.md``).

* :mod:`.stats` — per-velocity stage statistics and the combined score S_k (spec §4.1);
* :mod:`.cnr` — CNR before/after preprocessing and the quality loss (spec §4.3);
* :mod:`.robustness` — the additive-noise ladder (spec §4.4) and JPEG, lens, offset, flicker ladders;
* :mod:`.sensitivity` — one-at-a-time and paired parameter perturbations (paper §5.4);
* :mod:`.accuracy` — LOIO calibration error of every estimator on simulated sweeps;
* :mod:`.report_data` — the JSON study files ``blurmeter report`` reads.

Calibration metrics (LOIO CV-MAE, max and p95 error) come from
:func:`blurmeter.calibration.fit_inverse`.
"""

from .accuracy import JITTER_FLOOR_MPS, SETTINGS, SweepSetting, accuracy_study, estimator_from_spec, sweep_values
from .cnr import CNR_STAGES, cnr, quality_loss, signal_box, stage_image
from .report_data import read_study, write_study
from .robustness import LADDERS, NOISE_LEVELS, perturb, robustness_study, study_size
from .sensitivity import PARAMETERS, sensitivity_study, variants
from .stats import STAGES, StageRow, combined_scores, stage_table

__all__ = [
    "JITTER_FLOOR_MPS", "SETTINGS", "SweepSetting", "accuracy_study", "estimator_from_spec", "sweep_values",
    "CNR_STAGES", "cnr", "quality_loss", "signal_box", "stage_image", "read_study", "write_study",
    "LADDERS", "NOISE_LEVELS", "perturb", "robustness_study", "study_size",
    "PARAMETERS", "sensitivity_study", "variants", "STAGES", "StageRow", "combined_scores", "stage_table",
]
