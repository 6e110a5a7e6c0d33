import math

import numpy as np
import pytest

from blurmeter.pipeline.summary import image_maq, stage_stats, valid_ratios


def test_image_maq_is_the_mean_of_abs_q_by_default():
    q = np.array([-4.0, 2.0, np.nan, 6.0])
    maq, std = image_maq(q)
    assert maq == pytest.approx(4.0) and std == pytest.approx(2.0)
    signed, sstd = image_maq(q, "mean-signed")
    assert signed == pytest.approx(4.0 / 3) and sstd == pytest.approx(np.std([-4, 2, 6], ddof=1))


def test_image_maq_nan_when_no_row_and_zero_std_for_one_row():
    assert all(math.isnan(v) for v in image_maq(np.array([np.nan, np.nan])))
    assert image_maq(np.array([3.0, np.nan])) == (3.0, 0.0)


def test_valid_ratios_and_stage_stats_are_plain_means_over_finite_rows():
    p = np.array([2.0, 4.0, np.nan, np.nan])
    j = np.array([10.0, np.nan, 20.0, 30.0])
    q = np.array([-1.0, np.nan, np.nan, np.nan])
    assert valid_ratios(p, j, q) == {"mape": 0.5, "rope": 0.75, "maq": 0.25}
    st = stage_stats(p, j, q)
    assert st["mape"] == {"bias_px": 3.0, "variance_px2": 2.0, "valid": 0.5, "n": 2}
    assert st["rope"]["bias_px"] == 20.0 and st["rope"]["variance_px2"] == 100.0
    assert st["maq"]["bias_px"] == -1.0 and st["maq"]["variance_px2"] == 0.0
    empty = stage_stats(np.zeros(0), np.zeros(0), np.zeros(0))
    assert math.isnan(empty["maq"]["bias_px"]) and empty["maq"]["valid"] == 0.0
