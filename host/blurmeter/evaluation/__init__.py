"""The paper's evaluation and the project's studies (``docs/evaluation.md``)."""

from .accuracy import JITTER_FLOOR_MPS, SETTINGS, SweepSetting, accuracy_study, sweep_values

__all__ = ["JITTER_FLOOR_MPS", "SETTINGS", "SweepSetting", "accuracy_study", "sweep_values"]
