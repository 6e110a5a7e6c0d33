"""The batch's measurability verdicts: every record judged, the batch its own calibration set."""

from __future__ import annotations

import math

from .records import ImageRecord

__all__ = ["judge_records"]


def judge_records(records: list[ImageRecord], options=None) -> None:
    """Set every record's measurability verdict (and its reason) in place.

    Every record is judged by :func:`blurmeter.pipeline.judge` from what it holds: its own
    value (an estimator's NaN is its not-measurable verdict), the crop's contrast, whether
    a round dark marker is in it and whether it is alone there (for estimators that need
    it). For position-sensitive estimators (``maq``) the batch is its own calibration set:
    the validity check compares each image with the median MAQ validity of the images that
    pass the checks above, and the offset check its marker offset with the offsets those
    images have at its velocity (:class:`~blurmeter.pipeline.measurability.OffsetTrend`:
    on the fixed crop the trailing end moves with the blur). See
    :mod:`blurmeter.pipeline.measurability`.
    """
    from ..measurement import estimator_class
    from ..pipeline.measurability import (MarkerContrast, MeasurabilityOptions, OffsetTrend, judge,
                                         reference_span)

    def contrast(r):
        return None if not math.isfinite(r.marker_contrast) else \
            MarkerContrast(math.nan, math.nan, math.nan, r.marker_contrast)

    groups: dict[str, list[ImageRecord]] = {}
    for r in records:
        groups.setdefault(r.estimator, []).append(r)
    for name, group in groups.items():
        cls = estimator_class(name)
        # A NaN offset means "no marker found" only where offsets were measured at all: a
        # results.csv from before the marker_offset_px column has none, and says nothing.
        measured = any(math.isfinite(r.marker_offset_px) for r in group if r.ok)

        def first(r):
            own = r.reason.removeprefix("not measurable: ") or "no MAQ"
            return judge(r.reading, r.valid_maq, contrast(r), options=options,
                         marker_found=math.isfinite(r.marker_offset_px) if measured else None,
                         clutter=r.marker_clutter, needs_marker_alone=cls.needs_marker_alone,
                         no_value=own)

        verdicts = {id(r): first(r) for r in group if r.ok}
        if cls.position_sensitive:
            passed = [r for r in group if r.ok and verdicts[id(r)].measurable]
            span = reference_span([r.valid_maq for r in passed])
            trend = OffsetTrend.fit([r.velocity for r in passed], [r.marker_offset_px for r in passed])
            widening = (options or MeasurabilityOptions()).max_marker_offset_px / 2.0
            for r in passed:
                verdicts[id(r)] = judge(
                    r.reading, r.valid_maq, None, span=span, options=options,
                    offset=r.marker_offset_px,
                    offset_span=trend.band(r.velocity, widening) if trend is not None else None,
                    # "at v" reads off the batch's trend line (see above).
                    offset_source=f"the batch's images at {r.velocity:g} m/s")
        for r in group:
            if not r.ok:
                r.measurable = False
                continue
            verdict = verdicts[id(r)]
            r.measurable = verdict.measurable
            if not verdict.measurable and math.isfinite(r.reading):
                r.reason = f"not measurable: {verdict.reason}"
