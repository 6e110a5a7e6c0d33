"""The marker finder's order statistics are numpy's, to the last bit.

The finder reads percentiles and medians of small arrays many times per image; its own
versions (``_numeric.percentile``, ``median`` and the histogram ones of 8-bit patches) skip
numpy's general machinery, and must give the same floats, so that every centre, box and
verdict is what it was with ``np.percentile`` / ``np.median``.
"""

import numpy as np
import pytest

from blurmeter.pipeline import locate_marker
from blurmeter.pipeline._numeric import median as _median, percentile as _percentile
from blurmeter.pipeline.marker import _levels_median, _levels_percentile
from blurmeter.sim import render_frame

SIZES = (1, 2, 3, 4, 5, 10, 99, 100, 101, 4096, 10001)
QS = (0, 0.5, 1, 5, 37.3, 50, 99, 100)


def _samples(rng, dtype):
    for n in SIZES:
        yield rng.normal(120, 50, n).astype(dtype)                       # distinct values
        yield np.round(rng.uniform(0, 255, n)).astype(dtype)              # ties
        yield (rng.integers(100, 104, n) + 0.25).astype(dtype)            # few levels


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_percentile_and_median_are_numpys(dtype):
    rng = np.random.default_rng(5)
    for v in _samples(rng, dtype):
        assert _median(v) == float(np.median(v))
        for q in QS:
            assert _percentile(v, q) == float(np.percentile(v, q)), (v.size, q)
        # 2-D input (the smoothed image) and no change to it.
        m = v[: v.size // 2 * 2].reshape(2, -1) if v.size >= 2 else v.reshape(1, 1)
        before = m.copy()
        assert _percentile(m, 99) == float(np.percentile(m, 99))
        assert np.array_equal(m, before)


def test_histogram_order_statistics_are_numpys_on_grey_levels():
    rng = np.random.default_rng(6)
    for n in SIZES:
        for lo, hi in ((0, 256), (200, 203), (17, 18)):
            u = rng.integers(lo, hi, n).astype(np.uint8)
            counts = np.bincount(u, minlength=256)
            f = u.astype(np.float64)
            assert _levels_median(counts) == float(np.median(f))
            for q in QS:
                assert _levels_percentile(counts, q) == float(np.percentile(f, q)), (n, q)


@pytest.mark.parametrize("speed", [0.0, 0.5, 1.0])
def test_the_finder_with_numpys_order_statistics_finds_the_same(monkeypatch, speed):
    # The histograms are those of the ring and the core (not of the whole patch): the finder
    # with numpy's functions on the expanded values gives the same marker to the last bit.
    from blurmeter.pipeline import marker

    frame = render_frame(speed, seed=11).image
    fast = locate_marker(frame)

    def expand(counts):
        return np.repeat(np.arange(256, dtype=np.float64), counts)

    monkeypatch.setattr(marker, "median", lambda v: float(np.median(v)))
    monkeypatch.setattr(marker, "percentile", lambda v, q: float(np.percentile(v, q)))
    monkeypatch.setattr(marker, "_levels_median", lambda c: float(np.median(expand(c))))
    monkeypatch.setattr(marker, "_levels_percentile", lambda c, q: float(np.percentile(expand(c), q)))
    slow = locate_marker(frame)
    assert fast is not None and fast == slow


def test_refine_reads_the_ring_and_the_core_apart():
    # A grey frame as uint8 (histograms) and as float64 (numpy's functions on the same values):
    # the same centre, levels and box, also with ink in the ring that is not the marker's.
    from blurmeter.pipeline import to_grey
    from blurmeter.pipeline.marker import _refine

    grey = to_grey(render_frame(0.6, seed=12).image)
    found = locate_marker(grey)
    assert found is not None
    assert locate_marker(grey.astype(np.float64)) == found
    left, top, width, height = found.box
    marked = grey.copy()
    marked[top - 6, left - 4:left + width + 4] = 0      # a dark line in the ring
    marked[top:top + height // 2, left:left + width] = np.minimum(marked[top:top + height // 2,
                                                                         left:left + width], 90)
    a = _refine(marked, found.box, found.step)
    b = _refine(marked.astype(np.float64), found.box, found.step)
    assert a is not None and a == b
    assert a.dark < found.dark + 60 and a.surround > 150
