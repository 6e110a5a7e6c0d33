"""Result containers of :func:`blurmeter.pipeline.analyze`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from .crop import CropBox
from .measurability import MarkerContrast
from .options import PipelineOptions

__all__ = ["RowOutputs", "AnalysisResult", "REJECTION_CODES"]

#: Codes of ``RowOutputs.rejected_by``: the first stage that lost the row.
REJECTION_CODES = {
    "": "kept: the row has a finite q",
    "degenerate": "constant row: cannot be z-scored (all outputs NaN)",
    "mape": "MAPE found fewer than two kept ACF peaks (p is NaN)",
    "rope-threshold": "the ROPE threshold removed ĵ",
    "filter-no-lower-peak": "σ had no lower peak and empty_lower_peaks='reject-all'",
    "filter-fast-trend": "adaptive filter: fast trend above the slow trend (m_f > m_s)",
    "filter-sigma": "adaptive filter: σ above the slow trend (σ > m_s)",
    "theta": "|q| exceeded the plausibility threshold θ",
}


@dataclass
class RowOutputs:
    """Per-row outputs, each a numpy array of length M (rows of the crop, top to bottom).

    Attributes
    ----------
    p, p_bar : float
        MAPE second-peak lag and its complement (signed, px), before the filter.
    rho : float
        Prominence threshold used for the row.
    j_hat : float
        ROPE origin: 1-based index into the slope vector (≈ column), after the
        threshold and before the filter.
    j_hat_raw : float
        ROPE origin before the threshold.
    v_hat : float
        Slope value at ``j_hat_raw``.
    q : float
        MAQ (px), NaN when rejected.
    sigma, sigma_filled, trend_slow, trend_fast : float
        Adaptive-filter quantities: slope std, its lower-peak fill, and the
        slow/fast moving means (NaN when the filter did not run).
    rejected_by : str
        Why the row has no q (see ``REJECTION_CODES``); ``""`` when kept.
    """

    p: np.ndarray
    p_bar: np.ndarray
    rho: np.ndarray
    j_hat: np.ndarray
    j_hat_raw: np.ndarray
    v_hat: np.ndarray
    q: np.ndarray
    sigma: np.ndarray
    sigma_filled: np.ndarray
    trend_slow: np.ndarray
    trend_fast: np.ndarray
    rejected_by: np.ndarray

    @classmethod
    def empty(cls) -> "RowOutputs":
        """Zero rows (the image could not be cropped)."""
        values = {f.name: np.zeros(0) for f in fields(cls)}
        values["rejected_by"] = np.zeros(0, dtype="<U20")
        return cls(**values)

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def to_dict(self) -> dict:
        """Plain lists (NaN stays NaN; ``to_json`` turns it into null)."""
        return {f.name: getattr(self, f.name).tolist() for f in fields(self)}


@dataclass
class AnalysisResult:
    """Outcome of analysing one image.

    Attributes
    ----------
    maq : float
        Image MAQ in px (mean |q| by default), NaN when no row survives.
    maq_std : float
        Sample std of the values averaged into ``maq`` (px).
    valid : dict
        ``{"mape", "rope", "maq"}``: fractions of rows (0..1) with a finite
        output (MAPE/ROPE before the adaptive filter).
    rows : RowOutputs
        Per-row arrays.
    stats : dict
        Per-stage bias/variance (``summary.stage_stats``).
    crop : CropBox
        The analysed rectangle (0-based offsets).
    crop_grey : ndarray
        The cropped grey image (uint8, before inversion), for overlays.
    options : PipelineOptions
        Resolved options.
    reason : str or None
        Why ``maq`` is NaN (None when it is finite).
    marker : MarkerContrast or None
        Contrast of the crop's darkest blob against background and noise
        (:mod:`.measurability`); None when the image could not be cropped.
    marker_offset_px : float
        Where the marker sits in the crop along the motion, px from the crop's
        centre (:func:`.measurability.marker_offset`); NaN when no marker was found.
    marker_clutter : float
        Fraction of the crop outside the marker that is neither the card nor the dot
        (:func:`.marker.crop_clutter`); NaN when no marker was found.

    Notes
    -----
    ``marker``, ``marker_offset_px`` and ``marker_clutter`` (the measurability facts, not
    part of MAQ) are computed from the crop on first access and kept: the marker finder
    costs more than the row stages, and only a verdict (``measurement.measure``) or a
    report reads them. Every reader gets the same values whenever it asks.
    """

    maq: float
    maq_std: float
    valid: dict
    rows: RowOutputs
    stats: dict
    crop: CropBox
    crop_grey: np.ndarray
    options: PipelineOptions
    reason: str | None = None
    #: The crop as the pipeline analysed it (float when the image was), for the facts; None:
    #: no crop, no facts. Dropped once the facts are computed.
    facts_grey: np.ndarray | None = field(default=None, repr=False, compare=False)
    _facts: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def _marker_facts(self) -> tuple:
        if self._facts is None:
            grey = self.facts_grey
            if grey is None:
                self._facts = (None, math.nan, math.nan)
            else:
                from .measurability import crop_marker_facts

                self._facts = crop_marker_facts(grey, self.options)
                self.facts_grey = None
        return self._facts

    @property
    def marker(self) -> MarkerContrast | None:
        return self._marker_facts()[0]

    @property
    def marker_offset_px(self) -> float:
        return self._marker_facts()[1]

    @property
    def marker_clutter(self) -> float:
        return self._marker_facts()[2]

    def __repr__(self) -> str:
        # The dataclass repr would print every row array (~54 000 characters for 401 rows).
        v = self.valid
        maq = f"{self.maq:.2f} px" if math.isfinite(self.maq) else "nan"
        why = f", reason={self.reason!r}" if self.reason else ""
        return (f"AnalysisResult(maq={maq}, maq_std={self.maq_std:.2f} px, valid(mape={v['mape']:.3f}, "
                f"rope={v['rope']:.3f}, maq={v['maq']:.3f}), rows={len(self.rows)}, "
                f"crop={self.crop.width}x{self.crop.height}@({self.crop.left},{self.crop.top}), "
                f"preset={self.options.preset!r}{why})")

    @property
    def ok(self) -> bool:
        """True when the image MAQ is finite."""
        return math.isfinite(self.maq)

    def to_dict(self, rows: bool = False) -> dict:
        """JSON-ready dict: ``maq_px``, ``maq_std_px``, ``valid``, ``stats``, ``crop``,
        ``reason``, ``marker``, ``marker_offset_px``, ``marker_clutter``, ``preset``, ``options`` (and ``rows`` when asked)."""
        out = {
            "maq_px": self.maq,
            "maq_std_px": self.maq_std,
            "valid": dict(self.valid),
            "stats": {k: dict(v) for k, v in self.stats.items()},
            "crop": self.crop.to_dict(),
            "reason": self.reason,
            "marker": self.marker.to_dict() if self.marker is not None else None,
            "marker_offset_px": self.marker_offset_px,
            "marker_clutter": self.marker_clutter,
            "preset": self.options.preset,
            "options": self.options.to_dict(),
        }
        if rows:
            out["rows"] = self.rows.to_dict()
        return out
