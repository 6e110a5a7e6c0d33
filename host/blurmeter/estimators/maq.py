"""``maq``: the paper's MAPE–ROPE–MAQ pipeline, unchanged, as an estimator."""

from __future__ import annotations

from ..pipeline import analyze
from .base import Estimator, EstimatorResult

__all__ = ["MaqEstimator"]


class MaqEstimator(Estimator):
    """Image MAQ in px (``blurmeter.pipeline.analyze`` with the given options).

    ``details`` holds the per-stage valid ratios and the MAQ's std; the full
    :class:`~blurmeter.pipeline.AnalysisResult` is kept in ``last_analysis``
    for callers that want rows and overlays.
    """

    name = "maq"
    unit = "px"
    increases_with_blur = True
    summary = "the paper's MAPE-ROPE-MAQ scanline pipeline (image MAQ, px; saturates above ~0.7 m/s)"
    pipeline_value = True
    position_sensitive = True
    needs_marker_alone = True

    def params(self) -> dict:
        return {"preset": self.options.preset}

    def measure(self, image) -> EstimatorResult:
        res = analyze(image, options=self.options)
        details = {"maq_std_px": res.maq_std, "valid": dict(res.valid)}
        if not res.ok:
            return self.fail(res.reason or "no row survived", **details)
        return self.result(res.maq, **details)
