import numpy as np

from blurmeter.pipeline._numeric import matlab_round, quantize


def test_matlab_round_is_half_away_from_zero():
    assert matlab_round([0.5, 1.5, 2.5, -0.5, -2.5, 2.4999]).tolist() == [1, 2, 3, -1, -3, 2]
    assert np.round(2.5) == 2.0   # why the helper exists: numpy rounds half to even


def test_quantize_merges_round_off_but_keeps_real_differences():
    a = 0.1 + 0.2
    assert a != 0.3 and quantize(a, 10) == quantize(0.3, 10)
    assert quantize(0.3 + 1e-9, 10) != quantize(0.3, 10)
    assert np.isnan(quantize(np.nan, 10))
