import numpy as np
import pytest

from blurmeter.pipeline import direct
from blurmeter.pipeline._peaks import peak_mask, prominence_matlab, prominence_paper


def peaks(row):
    return np.flatnonzero(peak_mask(np.array([row], dtype=float))[0]).tolist()


def test_strict_peaks_and_ends_excluded():
    assert peaks([5, 1, 3, 2, 4]) == [2]          # ends 5 and 4 are never peaks
    assert peaks([1, 2, 3]) == []


def test_flat_top_reports_its_first_sample():
    assert peaks([0, 2, 2, 2, 1]) == [1]
    assert peaks([0, 2, 2, 3, 1]) == [3]          # a shoulder is not a peak
    assert peaks([3, 3, 1, 2, 2]) == []           # plateaus touching an end are not peaks


def test_nan_breaks_the_search():
    assert peaks([0, 2, np.nan, 1, 3, 0]) == [4]
    assert peaks([0, np.nan, 2, 1]) == []


def test_matlab_prominence_stops_at_a_higher_sample():
    v = np.array([[0, 5, 1, 3, 2, 6, 0]], dtype=float)
    prom = prominence_matlab(v, peak_mask(v))[0]
    # peak 3 (index 3): left walk stops at 5 (min 1), right walk stops at 6 (min 2) -> 3 - 2
    assert prom[3] == pytest.approx(1.0)
    # peak 5 at index 1: left min 0, right walk stops at 6 (min 1) -> 5 - 1
    assert prom[1] == pytest.approx(4.0)
    assert prom[5] == pytest.approx(6.0)


def test_paper_prominence_uses_the_entire_sides():
    v = np.array([[0, 5, 1, 3, 2, 6, 0]], dtype=float)
    prom = prominence_paper(v, peak_mask(v))[0]
    # peak 3: min(left side) = 0, min(right side) = 0 -> 3 (MATLAB definition gives 1)
    assert prom[3] == pytest.approx(3.0)
    assert prom[1] == pytest.approx(5.0)


def test_equal_height_peak_does_not_stop_the_walk():
    v = np.array([[0, 4, 1, 4, 2, 0]], dtype=float)
    prom = prominence_matlab(v, peak_mask(v))[0]
    assert prom[1] == pytest.approx(4.0) and prom[3] == pytest.approx(4.0)


def test_vectorised_peaks_match_the_oracle_on_random_rows_with_plateaus():
    rng = np.random.default_rng(5)
    v = rng.integers(0, 6, (30, 40)).astype(float)     # many ties and plateaus
    v[3, 7] = np.nan
    mask = peak_mask(v)
    prom = prominence_matlab(v, mask)
    for i in range(v.shape[0]):
        row = v[i].tolist()
        expect = direct.findpeaks(row)
        assert np.flatnonzero(mask[i]).tolist() == expect
        for k in expect:
            assert prom[i, k] == direct.prominence(row, k)
