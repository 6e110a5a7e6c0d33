import numpy as np
import pytest

from blurmeter.pipeline import resolve_options
from blurmeter.pipeline.mape import (apply_tie_rule, autocorrelation_half, complement, full_from_half,
                                     mape, prominence_threshold, second_peak, tie_signs)
from blurmeter.pipeline.normalize import zscore_rows


def test_global_acf_hand_computed():
    x = np.array([[1.0, 2.0, 3.0]])
    z = zscore_rows(x)                     # -1, 0, 1; a[0] = 2, a[1] = 0, a[2] = -1
    h = autocorrelation_half(z, "global")
    assert h.tolist() == [[1.0, 0.0, -0.5]]
    assert full_from_half(h).tolist() == [[-0.5, 0.0, 1.0, 0.0, -0.5]]


def test_per_lag_acf_is_plus_minus_one_at_the_extreme_lag():
    z = zscore_rows(np.array([[1.0, 2.0, 4.0, 3.0]]))
    h = autocorrelation_half(z, "per-lag")
    # lag N-1 pairs one sample with one sample: a / sqrt(x0^2 x3^2) = sign(x0 x3)
    assert abs(h[0, -1]) == 1.0
    assert h[0, 0] == 1.0


def test_fft_acf_equals_direct_sums():
    rng = np.random.default_rng(1)
    z = zscore_rows(rng.normal(size=(5, 37)))
    h = autocorrelation_half(z)
    for i in range(5):
        a = [np.dot(z[i, l:], z[i, :37 - l]) for l in range(37)]
        assert np.allclose(h[i], np.array(a) / a[0], atol=1e-10)


def test_dynamic_threshold_is_a_tenth_of_the_sample_std_of_all_lags():
    h = np.array([[1.0, 0.0, -0.5]])
    full = [-0.5, 0.0, 1.0, 0.0, -0.5]
    assert prominence_threshold(h)[0] == pytest.approx(0.1 * np.std(full, ddof=1))
    assert prominence_threshold(h, ddof=0)[0] == pytest.approx(0.1 * np.std(full))
    assert prominence_threshold(h, "fixed", fixed=0.1)[0] == 0.1


def test_second_peak_is_the_first_index_of_the_mirror_pair():
    # symmetric r with side peaks at ±2 (0.5) and ±4 (0.3)
    h = np.array([[1.0, 0.2, 0.5, 0.1, 0.3, 0.0]])
    p = second_peak(h, np.array([0.01]))
    assert p.tolist() == [-2.0]
    assert apply_tie_rule(p, "first").tolist() == [-2.0]
    assert apply_tie_rule(p, "positive").tolist() == [2.0]


def test_second_peak_skips_peaks_below_the_prominence_threshold():
    h = np.array([[1.0, 0.6, 0.55, 0.58, 0.25, 0.5, 0.125]])
    # The shoulder peak at 3 (0.58) has MATLAB prominence 0.58 - 0.55 = 0.03 (its left walk
    # stops at 0.6); the peak at 5 (0.5) has 0.5 - 0.25 = 0.25 exactly.
    assert second_peak(h, np.array([0.05])).tolist() == [-5.0]
    assert second_peak(h, np.array([0.01])).tolist() == [-3.0]
    assert second_peak(h, np.array([0.25])).tolist() == [-5.0]      # >= rho is kept
    assert np.isnan(second_peak(h, np.array([0.26]))[0])


def test_no_side_peak_gives_nan_and_paper_prominence_differs():
    h = np.array([[1.0, 0.5, 0.2, 0.1, 0.0]])   # monotone: only lag 0 is a peak
    assert np.isnan(second_peak(h, np.array([0.0]))[0])
    h2 = np.array([[1.0, 0.9, 0.45, 0.5, 0.2, 0.1]])
    # Peak at 3: MATLAB prominence 0.5 - 0.45 = 0.05; paper 0.5 - min(entire sides) = 0.4.
    assert np.isnan(second_peak(h2, np.array([0.1]))[0])
    assert second_peak(h2, np.array([0.1]), "paper").tolist() == [-3.0]


def test_random_tie_rule_is_seeded_per_row():
    p = np.array([-3.0, -5.0, np.nan, -7.0] * 5)
    a = apply_tie_rule(p, "random", seed=4)
    assert np.array_equal(a, apply_tie_rule(p, "random", seed=4), equal_nan=True)
    assert np.array_equal(np.abs(a), np.abs(p), equal_nan=True)
    signs = tie_signs(20, 4)
    assert set(signs.tolist()) == {1.0, -1.0}


def test_complement_rules():
    p = np.array([3.0, -3.0, 0.0, np.nan])
    assert np.array_equal(complement(p, 10, "script"), [7.0, -7.0, 10.0, np.nan], equal_nan=True)
    assert np.array_equal(complement(p, 10, "paper"), [-7.0, 7.0, 10.0, np.nan], equal_nan=True)


def test_single_blob_row_puts_the_second_peak_at_the_window_truncation_kink():
    # One bright blob starting at column a: d ≈ N - a (spec §1.8), so p̄ = N - d ≈ a.
    n, a = 101, 30
    row = np.zeros(n)
    row[a:a + 40] = 1.0
    row += np.random.default_rng(0).normal(0, 0.01, n)
    out = mape(zscore_rows(row[None, :]), resolve_options())
    assert out.p[0] > 0 and abs(out.p_bar[0] - a) <= 3
