"""Stage statistics, combined score, CNR and LOIO metrics against values computed by hand."""

import math

import numpy as np
import pytest

from blurmeter.calibration import fit_inverse
from blurmeter.evaluation import cnr, combined_scores, quality_loss, signal_box, stage_table
from blurmeter.evaluation.stats import StageRow


def _s(mape, rope, maq):
    return {k: {"bias_px": b, "variance_px2": v, "valid": val}
            for k, (b, v, val) in (("mape", mape), ("rope", rope), ("maq", maq))}


STATS = [
    _s((10.0, 4.0, 0.8), (200.0, 100.0, 1.0), (2.0, 1.0, 0.1)),     # v = 0.1
    _s((14.0, 6.0, 0.6), (202.0, 300.0, 0.9), (4.0, 3.0, 0.3)),     # v = 0.1
    _s((20.0, 8.0, 0.7), (210.0, 50.0, 0.95), (math.nan, math.nan, 0.0)),  # v = 0.2, MAQ failed
]


def test_per_level_means_cv_and_rmse():
    t = stage_table([0.1, 0.1, 0.2], STATS)
    (v1, rows1), (v2, rows2) = t["levels"]
    assert (v1, v2) == (0.1, 0.2)
    mape = rows1[0]
    assert (mape.bias, mape.variance, mape.valid) == (12.0, 5.0, pytest.approx(0.7))
    # CV over the two images' biases 10 and 14: std (ddof 1) = 2*sqrt(2), mean 12.
    assert mape.cv == pytest.approx(2 * math.sqrt(2) / 12)
    assert mape.rmse == pytest.approx(math.sqrt(144 + 5))
    maq2 = rows2[2]
    assert math.isnan(maq2.bias) and maq2.valid == 0.0 and math.isnan(maq2.score)


def test_combined_score_of_one_level_by_hand():
    t = stage_table([0.1, 0.1, 0.2], STATS)
    mape, rope, maq = t["levels"][0][1]
    # |b|: 12, 201, 3 -> min 3, max 201; sigma^2: 5, 200, 2 -> min 2, max 200.
    assert mape.norm_bias == pytest.approx((12 - 3) / 198)
    assert rope.norm_bias == 1.0 and maq.norm_bias == 0.0
    assert mape.norm_var == pytest.approx(3 / 198)
    assert mape.score == pytest.approx(0.4 * 9 / 198 + 0.4 * 3 / 198 + 0.2 * (1 - 0.7))
    assert rope.score == pytest.approx(0.4 + 0.4 + 0.2 * (1 - 0.95))
    assert maq.score == pytest.approx(0.2 * (1 - 0.2))


def test_pooled_values_average_the_levels_and_cv_pools_every_image():
    pooled = stage_table([0.1, 0.1, 0.2], STATS)["pooled"]
    mape = pooled[0]
    assert mape.velocity is None and mape.bias == pytest.approx((12 + 20) / 2)
    assert mape.variance == pytest.approx((5 + 8) / 2)
    b = np.array([10.0, 14.0, 20.0])
    assert mape.cv == pytest.approx(b.std(ddof=1) / b.mean())
    maq = pooled[2]
    assert maq.bias == 3.0          # the failed level has no mean and is skipped


def test_equal_biases_normalise_to_zero():
    rows = [StageRow(0.1, s, 1, 5.0, 1.0, 0.5, math.nan, math.nan) for s in ("mape", "rope", "maq")]
    assert [r.score for r in combined_scores(rows)] == [pytest.approx(0.1)] * 3


def test_signal_box_uses_matlab_rounding():
    # H = W = 10: h_s = 3, r_start = round(3.5) = 4 (1-based) -> rows 3..5 (0-based);
    # w_s = 7, c_start = round(1.5) = 2 -> columns 1..7.
    assert signal_box(10, 10) == (3, 6, 1, 8)
    # 401 x 401: h_s = round(120.3) = 120, r_start = round(140.5) = 141; w_s = round(280.7) = 281,
    # c_start = round(60) = 60.
    assert signal_box(401, 401) == (140, 260, 59, 340)


def test_cnr_by_hand():
    img = np.zeros((10, 10))
    img[::2, :] = 2.0                       # background rows alternate 2 / 0
    img[3:6, 1:8] = [[5.0], [7.0], [5.0]]   # signal rows 5, 7, 5
    sig = np.array([5.0] * 7 + [7.0] * 7 + [5.0] * 7)
    mask = np.ones((10, 10), bool)
    mask[3:6, 1:8] = False
    bg = img[mask]
    expected = abs(sig.mean() - bg.mean()) / math.sqrt(0.5 * (sig.var(ddof=1) + bg.var(ddof=1)))
    assert cnr(img) == pytest.approx(expected)
    assert cnr(np.ones((10, 10))) != cnr(np.ones((10, 10)))      # flat: NaN, no division by zero


def test_inversion_keeps_the_cnr_and_zscoring_changes_it():
    from blurmeter.sim import render_frame

    img = render_frame(0.3, seed=1).image
    same = quality_loss(img, "grey", "inverted")
    assert same["loss_pct"] == pytest.approx(0.0, abs=1e-9)
    z = quality_loss(img, "grey", "zscore")
    assert abs(z["loss_pct"]) > 10
    rgb = quality_loss(img)
    assert rgb["before"] == "rgb" and abs(rgb["loss_pct"]) < 10
    with pytest.raises(ValueError, match="CNR stage"):
        quality_loss(img, "raw", "grey")


def test_loio_cv_metrics_by_hand():
    # Degree 1, three levels with two images each; LOIO recomputes the held-out image's level mean.
    v = [0.0, 0.0, 0.5, 0.5, 1.0, 1.0]
    x = [0.0, 2.0, 10.0, 12.0, 20.0, 22.0]
    fit = fit_inverse(v, x, degree=1, max_velocity=None)
    errors = []
    for i in range(6):
        keep = [j for j in range(6) if j != i]
        means = [np.mean([x[j] for j in keep if v[j] == lv]) for lv in (0.0, 0.5, 1.0)]
        c = np.polyfit(means, [0.0, 0.5, 1.0], 1)
        errors.append(np.polyval(c, x[i]) - v[i])
    e = np.abs(errors)
    assert fit.cv_mae == pytest.approx(e.mean())
    assert fit.max_error == pytest.approx(e.max())
    assert fit.p95_error == pytest.approx(np.percentile(e, 95))
    assert fit.cv_rmse == pytest.approx(math.sqrt(np.mean(np.square(errors))))
