import numpy as np

from blurmeter.pipeline.normalize import flat_rows, invert, zscore_rows


def test_invert_uint8_and_float():
    assert invert(np.array([[0, 30, 255]], dtype=np.uint8)).tolist() == [[255, 225, 0]]
    assert invert(np.array([[0.5]])).tolist() == [[254.5]]


def test_zscore_sample_std_by_default():
    z = zscore_rows(np.array([[1.0, 2.0, 3.0]]))
    # mean 2, sample std 1 -> -1, 0, 1 (population std would give ±1.2247)
    assert np.allclose(z, [[-1.0, 0.0, 1.0]])
    zp = zscore_rows(np.array([[1.0, 2.0, 3.0]]), ddof=0)
    assert np.allclose(zp, [[-np.sqrt(1.5), 0.0, np.sqrt(1.5)]])


def test_flat_rows_become_nan_or_zero():
    x = np.array([[5, 5, 5], [1, 2, 4]], dtype=np.uint8)
    assert flat_rows(x).tolist() == [True, False]
    assert np.all(np.isnan(zscore_rows(x)[0])) and np.all(np.isfinite(zscore_rows(x)[1]))
    assert zscore_rows(x, flat="zero")[0].tolist() == [0.0, 0.0, 0.0]


def test_inversion_is_a_sign_flip_after_zscore():
    rng = np.random.default_rng(0)
    g = rng.integers(0, 256, (4, 9)).astype(np.uint8)
    assert np.allclose(zscore_rows(invert(g)), -zscore_rows(g))
