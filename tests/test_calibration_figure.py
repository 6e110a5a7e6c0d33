"""calibration.png: the drawn values are the report's values (calibration/figure.py)."""

import math

import cv2
import numpy as np
import pytest

from blurmeter.calibration import calibrate, plot_calibration, save_calibration_figure


@pytest.fixture(scope="module")
def sweep():
    velocities = np.round(np.arange(11) * 0.1, 1)
    level_q = np.array([2.68, 3.74, 6.21, 11.58, 16.20, 21.52, 26.71, 31.64, 35.67, 40.06, 44.75])
    v = np.repeat(velocities, 3)
    q = np.repeat(level_q, 3) + np.tile([-1.0, 0.0, 1.0], 11)
    return v, q, calibrate(v, q, degree=2, max_velocity=0.7)


def _by_label(ax, prefix):
    found = [a for a in ax.get_lines() if a.get_label().startswith(prefix)]
    assert len(found) == 1, [a.get_label() for a in ax.get_lines()]
    return found[0]


def test_figure_draws_the_images_level_means_curves_and_residuals(sweep):
    v, q, report = sweep
    fig = plot_calibration(report, v, q, excluded=([0.3], [60.0]))
    top, bottom = fig.axes[:2]
    images = _by_label(top, "images")
    np.testing.assert_array_equal(images.get_xdata(), v)
    np.testing.assert_array_equal(images.get_ydata(), q)
    crosses = _by_label(top, "not measurable")
    assert list(crosses.get_xdata()) == [0.3] and list(crosses.get_ydata()) == [60.0]
    means = [c for c in top.containers if c.get_label() == "level means ± sd"][0]
    x, y = means.lines[0].get_data()
    np.testing.assert_allclose(y, [lv.maq_mean for lv in report.levels])
    np.testing.assert_allclose(x, [lv.velocity for lv in report.levels])
    for key, fit in (("v <= 0.7 m/s fit", report.restricted), ("full-range fit", report.full)):
        curve = _by_label(top, key)
        np.testing.assert_allclose(curve.get_xdata(), fit.predict(curve.get_ydata()))
        assert curve.get_ydata().min() == pytest.approx(fit.maq_range[0])
        assert curve.get_ydata().max() == pytest.approx(fit.maq_range[1])
        assert f"R² {fit.r2:.4f}" in curve.get_label()
        res = _by_label(bottom, key)
        used = [lv for lv in fit.levels if lv.n > 0]
        np.testing.assert_allclose(res.get_ydata(), [lv.velocity - float(fit.predict(lv.maq_mean))
                                                     for lv in used])
    assert len(_by_label(bottom, "v <= 0.7").get_xdata()) == 8
    assert len(_by_label(bottom, "full-range").get_xdata()) == 11


def test_saved_png(sweep, tmp_path):
    v, q, report = sweep
    path = save_calibration_figure(report, v, q, tmp_path / "calibration.png")
    img = cv2.imread(str(path))
    assert img.shape == (700, 800, 3) and (img < 128).mean() > 0.005
    assert not list(tmp_path.glob("*.tmp*"))
    assert math.isfinite(report.full.r2)
