"""The batch's time split (start-up, analysis, figure), judged on counts and order, not speed."""

import math

import pytest

from blurmeter.batch import BatchTiming, run_batch
from blurmeter.datasets import load_dataset
from blurmeter.pipeline import resolve_options


def test_the_rate_is_images_over_the_analysis_span_only():
    t = BatchTiming(started=100.0)
    for start in (102.0, 101.5, 103.0):  # workers report their images' starts out of order
        t.image_started(start)
    t.images, t.analysis_end = 3, 107.5
    assert t.startup_s == 1.5 and t.analysis_s == 6.0 and t.images_per_s == 0.5
    d = t.to_dict()
    assert d["startup_s"] == 1.5 and math.isnan(d["figure_s"])


def test_no_analysis_gives_no_rate():
    t = BatchTiming(started=5.0)
    assert math.isnan(t.images_per_s) and math.isnan(t.startup_s)


@pytest.mark.parametrize("workers", [1, 2])
def test_run_batch_fills_the_timing_in_order(tmp_path, workers):
    import cv2
    import numpy as np

    for v in ("0.0", "0.5"):
        (tmp_path / v).mkdir()
        for k in range(2):
            cv2.imwrite(str(tmp_path / v / f"{k}.jpg"), np.full((1600, 900, 3), 200, np.uint8))
    items = load_dataset(tmp_path).items
    timing = BatchTiming()
    records = list(run_batch(items, resolve_options(), workers=workers, timing=timing))
    assert len(records) == timing.images == 4
    assert timing.started <= timing.analysis_start <= timing.analysis_end
