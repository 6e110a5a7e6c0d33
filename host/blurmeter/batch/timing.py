"""Where a batch's wall time went: start-up, analysis, figure (the honest printed rate)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

__all__ = ["BatchTiming"]


@dataclass
class BatchTiming:
    """Monotonic timestamps (s) of one batch, filled in by the pool and the writers.

    ``started``: when the command began (default: when this object was made);
    ``analysis_start``: when the first image began to be read (in whichever process);
    ``analysis_end``: when the last record arrived; ``figure_s``: drawing the figure after
    the analysis (NaN when none was drawn); ``images``: records that arrived.
    """

    started: float = math.nan
    analysis_start: float = math.nan
    analysis_end: float = math.nan
    figure_s: float = math.nan
    images: int = 0

    def __post_init__(self):
        if not math.isfinite(self.started):
            self.started = time.monotonic()

    def image_started(self, t: float) -> None:
        """An image began to be read at ``t`` (monotonic, the same clock in every process)."""
        if not self.analysis_start <= t:
            self.analysis_start = t

    def image_done(self) -> None:
        self.images += 1
        self.analysis_end = time.monotonic()

    @property
    def startup_s(self) -> float:
        """From the command's start to the first image's read: imports, dataset, worker start."""
        return self.analysis_start - self.started

    @property
    def analysis_s(self) -> float:
        """From the first image's read to the last record: reading and measuring every image."""
        return self.analysis_end - self.analysis_start

    @property
    def images_per_s(self) -> float:
        """Images per second of analysis (NaN without a measurable span)."""
        span = self.analysis_s
        return self.images / span if span > 0 else math.nan

    def to_dict(self) -> dict:
        """``{"startup_s", "analysis_s", "figure_s", "images_per_s"}`` (NaN: did not happen)."""
        return {"startup_s": self.startup_s, "analysis_s": self.analysis_s, "figure_s": self.figure_s,
                "images_per_s": self.images_per_s}
