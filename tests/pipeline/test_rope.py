import numpy as np
import pytest

from blurmeter.pipeline.rope import ema, rope_threshold, slope, steepest_step


def test_ema_starts_at_the_first_sample():
    e = ema(np.array([[1.0, 0.0, 0.0, 2.0]]), 0.5)
    assert e.tolist() == [[1.0, 0.5, 0.25, 1.125]]


def test_ema_default_alpha_hand_computed():
    e = ema(np.array([[0.0, 1.0, 1.0]]))
    assert e[0].tolist() == pytest.approx([0.0, 0.15, 0.15 + 0.15 * 0.85])


def test_first_slope_sign_rule_picks_max_or_min_with_1_based_index():
    s = slope(np.array([[0.0, 1.0, 3.0, 2.0, 6.0],       # s1 = 1 > 0 -> max 4 at index 4
                        [0.0, -1.0, 3.0, 0.0, 2.0],      # s1 = -1 -> min -3 at index 3
                        [0.0, 0.0, 5.0, 0.0, 0.0]]))     # s1 = 0 -> min (-5 at index 3)
    j, v = steepest_step(s)
    assert j.tolist() == [4.0, 3.0, 3.0]
    assert v.tolist() == [4.0, -3.0, -5.0]


def test_ties_go_to_the_first_occurrence_and_nan_rows_stay_nan():
    s = np.array([[1.0, 2.0, 2.0], [np.nan, np.nan, np.nan]])
    j, v = steepest_step(s)
    assert j[0] == 2.0 and np.isnan(j[1]) and np.isnan(v[1])


def test_zero_row_gives_index_1():
    j, v = steepest_step(slope(ema(np.zeros((1, 5)))))
    assert j.tolist() == [1.0] and v.tolist() == [0.0]


def test_script_threshold_drops_the_strongest_rows_paper_keeps_only_them():
    j = np.array([10.0, 20.0, 30.0, 40.0, np.nan])
    v = np.array([1.0, -0.8, 0.81, -0.5, np.nan])
    out, t = rope_threshold(j, v, 0.8, "script")
    assert t == pytest.approx(0.8)
    # |v| = 0.8 is not > T: kept by the script rule
    assert np.array_equal(out, [np.nan, 20.0, np.nan, 40.0, np.nan], equal_nan=True)
    out, _ = rope_threshold(j, v, 0.8, "paper")
    assert np.array_equal(out, [10.0, np.nan, 30.0, np.nan, np.nan], equal_nan=True)


def test_threshold_with_no_finite_row():
    out, t = rope_threshold(np.array([np.nan]), np.array([np.nan]))
    assert np.isnan(out[0]) and np.isnan(t)
