"""The fast path keeps its large work arrays between calls (per thread, per shape).

Results must never alias those arrays, and concurrent threads must not share them.
"""

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from blurmeter.pipeline.mape import autocorrelation_half
from blurmeter.pipeline.rope import ema_slope


def _rows(seed, shape=(70, 41)):
    return np.random.default_rng(seed).normal(size=shape) * 20.0


def test_ema_slope_results_survive_later_calls_of_the_same_shape():
    a, b = _rows(1), _rows(2)
    first = ema_slope(a)
    kept = first.copy()
    ema_slope(b)
    assert np.array_equal(first, kept)
    assert np.array_equal(ema_slope(a), kept)


def test_ema_slope_uint8_steps_match_the_float_path():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, size=(30, 25)).astype(np.uint8)
    img[:, 10] = 255          # the largest steps either way
    img[:, 11] = 0
    scale = rng.uniform(0.01, 1.0, 30)
    assert np.array_equal(ema_slope(img, scale=scale), ema_slope(img.astype(float), scale=scale))
    assert np.array_equal(ema_slope(img), ema_slope(img.astype(float)))


def test_ema_slope_after_other_shapes():
    a = _rows(4)
    expect = ema_slope(a)
    for shape in [(5, 9), (41, 70), (70, 41), (1, 2), (3, 1)]:
        ema_slope(_rows(5, shape))
    assert np.array_equal(ema_slope(a), expect)


def test_acf_results_survive_later_calls_of_the_same_shape():
    a, b = _rows(6, (150, 41)), _rows(7, (150, 41))
    first = autocorrelation_half(a)
    kept = first.copy()
    autocorrelation_half(b)
    autocorrelation_half(b[:3])           # a short final block leaves stale rows behind
    assert np.array_equal(first, kept)
    assert np.array_equal(autocorrelation_half(a), kept)


def test_threads_get_their_own_work_arrays():
    inputs = [_rows(10 + k, (120, 61)) for k in range(8)]
    serial = [(ema_slope(x), autocorrelation_half(x)) for x in inputs]

    def run(x):
        return [(ema_slope(x), autocorrelation_half(x)) for _ in range(5)]

    with ThreadPoolExecutor(max_workers=4) as pool:
        results = list(pool.map(run, inputs))
    for (s_ref, h_ref), runs in zip(serial, results):
        for s, h in runs:
            assert np.array_equal(s, s_ref)
            assert np.array_equal(h, h_ref)
