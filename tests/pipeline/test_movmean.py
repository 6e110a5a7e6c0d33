import numpy as np
import pytest

from blurmeter.pipeline._movmean import movmean, movsum_int, window_bounds


def test_odd_window_is_centred_and_shrinks_at_the_ends():
    assert movmean(np.array([1.0, 2.0, 3.0, 4.0, 5.0]), 3).tolist() == pytest.approx(
        [1.5, 2.0, 3.0, 4.0, 4.5])


def test_even_window_has_k_over_2_before_and_k_over_2_minus_1_after():
    # k = 4: window [i-2, i+1]
    lo, hi = window_bounds(6, 4)
    assert lo.tolist() == [0, 0, 0, 1, 2, 3] and hi.tolist() == [1, 2, 3, 4, 5, 5]
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert movmean(x, 4).tolist() == pytest.approx([1.5, 2.0, 2.5, 3.5, 4.5, 5.0])
    assert movmean(x, 2).tolist() == pytest.approx([1.0, 1.5, 2.5, 3.5, 4.5, 5.5])


def test_window_longer_than_the_data_is_the_mean_of_what_is_present():
    x = np.array([1.0, 2.0, 6.0])
    assert movmean(x, 401).tolist() == pytest.approx([3.0, 3.0, 3.0])
    assert movmean(x, 1).tolist() == [1.0, 2.0, 6.0]


def test_integer_sums_are_exact():
    s, c = movsum_int(np.array([10**12, 1, 2], dtype=np.int64), 3)
    assert s.tolist() == [10**12 + 1, 10**12 + 3, 3] and c.tolist() == [2, 3, 2]
