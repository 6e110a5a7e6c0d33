import numpy as np
import pytest

from blurmeter.pipeline import resolve_options
from blurmeter.pipeline.maq import (adaptive_filter, fill_sigma, lower_peaks, quantify, slope_sigma,
                                    trend_windows)


def test_sigma_is_the_sample_std_and_ignores_nan():
    s = np.array([[1.0, 2.0, 3.0], [1.0, np.nan, 3.0], [np.nan, np.nan, np.nan]])
    sig = slope_sigma(s)
    assert sig[0] == 1.0 and sig[1] == pytest.approx(np.sqrt(2.0)) and np.isnan(sig[2])


def test_lower_peaks_are_strict_minima_and_skip_nan_rows():
    sigma = np.array([5.0, 3.0, 4.0, np.nan, 2.0, 2.0, 6.0, 1.0])
    # minima: row 1 (3 < 5, 4); rows 4-5 flat minimum (first row 4) once NaN row 3 is skipped;
    # row 7 is the last finite row -> never a lower peak.
    assert lower_peaks(sigma).tolist() == [1, 4]


def test_forward_fill_versus_nearest_fill():
    sigma = np.array([9.0, 1.0, 9.0, 9.0, 9.0, 2.0, 9.0])
    peaks = np.array([1, 5])
    assert fill_sigma(sigma, peaks, "forward").tolist() == [1, 1, 1, 1, 1, 2, 2]
    # nearest: row 3 is 2 from both peaks -> the left one
    assert fill_sigma(sigma, peaks, "nearest").tolist() == [1, 1, 1, 1, 2, 2, 2]


def test_trend_windows_in_percent_of_columns_or_pixels():
    assert trend_windows(401, resolve_options()) == (401, 100)
    assert trend_windows(401, resolve_options("paper-text")) == (100, 25)
    assert trend_windows(101, resolve_options()) == (101, 25)    # round(25.25)
    assert trend_windows(102, resolve_options()) == (102, 26)    # round(25.5) half away from zero


def test_rejection_rule_keeps_rows_with_fast_below_slow_and_sigma_below_slow():
    opts = resolve_options(trend_window_unit="pixels", slow_window=5, fast_window=1)
    sigma = np.array([3.0, 1.0, 3.0, 1.0, 3.0])
    out = adaptive_filter(sigma, 5, opts)
    # lower peaks at rows 1 and 3 -> filled [1,1,1,1,1]: slow = fast = 1 everywhere;
    # so m_f > m_s never; rows with sigma 3 > 1 are rejected, rows with sigma 1 = m_s kept.
    assert out.lower_peaks.tolist() == [1, 3]
    assert not out.reject_fast.any()
    assert out.reject_sigma.tolist() == [True, False, True, False, True]


def test_fast_trend_above_slow_rejects():
    opts = resolve_options(trend_window_unit="pixels", slow_window=7, fast_window=1)
    sigma = np.array([9.0, 1.0, 9.0, 5.0, 9.0, 5.0, 9.0])
    out = adaptive_filter(sigma, 7, opts)
    # filled forward: [1,1,1,5,5,5,5]; slow window 7 (3 either side) vs fast = itself
    assert out.sigma_filled.tolist() == [1, 1, 1, 5, 5, 5, 5]
    # row 6: shrunk window rows 3..6 -> slow 5 = fast 5, not above: kept by this test
    assert out.reject_fast.tolist() == [False, False, False, True, True, True, False]
    assert out.trend_slow[0] == pytest.approx(8 / 4)
    # rows 0-2 pass the trend test; sigma 9 > slow trend rejects rows 0 and 2, row 6 too
    assert out.reject_sigma.tolist() == [True, False, True, False, False, False, True]


def test_nan_sigma_is_kept_and_empty_lower_peak_set_skips_or_rejects():
    opts = resolve_options()
    sigma = np.array([1.0, 2.0, 3.0, np.nan])   # monotone: no lower peak
    out = adaptive_filter(sigma, 10, opts)
    assert not out.reject_fast.any() and not out.reject_sigma.any() and not out.reject_all
    assert np.all(np.isnan(out.trend_slow))
    out = adaptive_filter(sigma, 10, resolve_options(empty_lower_peaks="reject-all"))
    assert out.reject_all


def test_quantify_picks_the_nearer_candidate_ties_to_p_and_keeps_theta():
    j = np.array([50.0, 50.0, 50.0, np.nan, 100.0, 70.0])
    p = np.array([40.0, 45.0, -10.0, 5.0, 40.0, 10.0])
    pb = np.array([361.0, 55.0, -391.0, 396.0, 361.0, 391.0])
    q, over = quantify(j, p, pb, theta=60.0)
    # row1 tie |45-50| = |55-50| -> p; row2: q = 60 = θ kept; row4: q = 60 kept;
    # row5: nearer is p (60 away) -> q = 60 kept
    assert np.array_equal(q, [10.0, 5.0, 60.0, np.nan, 60.0, 60.0], equal_nan=True)
    q, over = quantify(j, p, pb, theta=59.0)
    assert np.isnan(q[2]) and over[2] and not over[3]


def test_quantify_with_negative_lags_is_almost_always_beyond_theta():
    # p = -d: candidates {-d, -(N-d)} -> q = j + d > θ (spec §1.8)
    q, over = quantify(np.array([200.0]), np.array([-200.0]), np.array([-201.0]), 60.0)
    assert np.isnan(q[0]) and over[0]


def test_nan_sigma_row_is_never_rejected_even_when_the_filter_runs():
    opts = resolve_options(trend_window_unit="pixels", slow_window=3, fast_window=1)
    sigma = np.array([5.0, 1.0, np.nan, 9.0, 2.0, 9.0])
    out = adaptive_filter(sigma, 6, opts)
    # NaN row 2 is skipped by the lower-peak search (peaks: rows 1 and 4) and keeps its place
    assert out.lower_peaks.tolist() == [1, 4]
    assert not out.reject_sigma[2] and np.isfinite(out.sigma_filled[2])
    assert out.reject_sigma[3] or out.reject_fast[3]


def test_huge_integer_sums_switch_to_exact_python_integers():
    # 15 decimals on 300 rows overflows int64 in the cross-multiplication: the filter must
    # still decide like the int64 path does at 10 decimals (no tie closer than 1e-10 here).
    sigma = np.abs(np.random.default_rng(0).normal(size=300)) + 1
    a = adaptive_filter(sigma, 300, resolve_options())
    b = adaptive_filter(sigma, 300, resolve_options(compare_decimals=15))
    assert np.array_equal(a.reject_fast, b.reject_fast)
    assert np.array_equal(a.reject_sigma, b.reject_sigma)
    assert np.allclose(a.trend_slow, b.trend_slow, rtol=1e-9)
