import numpy as np
import pytest

from blurmeter.sim import DEFAULT_SCENE
from blurmeter.sim import _raster


def _brute_coverage(cols, x_lo, x_hi, h, n_time=2001, n_space=400):
    # Direct numerical integration over the pixel width and the sweep.
    cs = np.linspace(x_lo, x_hi, n_time)
    out = []
    for j in cols:
        xs = j - 0.5 + (np.arange(n_space) + 0.5) / n_space
        inside = np.abs(xs[None, :] - cs[:, None]) <= h
        out.append(inside.mean())
    return np.array(out)


@pytest.mark.parametrize("x_lo, x_hi, h", [
    (10.3, 10.3, 4.2),      # static chord
    (10.0, 17.7, 4.2),      # sweep longer than the chord
    (10.2, 11.0, 6.0),      # short sweep
    (5.0, 25.0, 0.3),       # thin chord, long sweep
])
def test_moving_chord_coverage_matches_numerical_integration(x_lo, x_hi, h):
    cols = np.arange(0, 35)
    exact = _raster.moving_chord_coverage(cols, np.float64(x_lo), np.float64(x_hi), np.float64(h))
    assert exact.min() >= -1e-12 and exact.max() <= 1 + 1e-12
    np.testing.assert_allclose(exact, _brute_coverage(cols, x_lo, x_hi, h), atol=3e-3)


def test_coverage_conserves_the_swept_area():
    # The time-average of the covered length of one row is the chord length.
    cols = np.arange(-20, 120)
    cov = _raster.moving_chord_coverage(cols, np.float64(10.25), np.float64(73.9), np.float64(9.5))
    assert cov.sum() == pytest.approx(19.0, abs=1e-9)


def test_exposure_pieces_box_and_trapezoid_weights():
    t0, t1, w = _raster.exposure_pieces(DEFAULT_SCENE, 4)
    assert len(w) == 4
    np.testing.assert_allclose(w, 0.25)
    assert t0.min() == pytest.approx(-DEFAULT_SCENE.exposure_s / 2)
    assert t1.max() == pytest.approx(DEFAULT_SCENE.exposure_s / 2)

    scene = DEFAULT_SCENE.replace(shutter_ramp_s=0.004)
    t0, t1, w = _raster.exposure_pieces(scene, 4)
    assert w.sum() == pytest.approx(1.0)
    # The trapezoid's support is exposure + ramp and it is symmetric about mid-exposure.
    assert t0.min() == pytest.approx(-(scene.exposure_s + 0.004) / 2)
    assert t1.max() == pytest.approx((scene.exposure_s + 0.004) / 2)
    centre = np.sum(w * (t0 + t1) / 2)
    assert centre == pytest.approx(0.0, abs=1e-12)


def test_arc_pieces_follow_the_sagitta():
    assert _raster.arc_pieces_needed(DEFAULT_SCENE, 0.0) == 1
    assert _raster.arc_pieces_needed(DEFAULT_SCENE, 7.0) == 1
    # 70 px on a 2100 px radius bows by 0.29 px: needs the full 4 pieces at 0.02 px tolerance.
    assert _raster.arc_pieces_needed(DEFAULT_SCENE, 70.0) == 4


def test_tone_curve_matches_the_srgb_formula():
    x = np.linspace(-0.1, 1.2, 5001, dtype=np.float32).reshape(1, -1)
    fast = _raster.apply_tone(x, DEFAULT_SCENE).astype(int)
    ref = np.floor(_raster.encode_tone(x.astype(np.float64), DEFAULT_SCENE) * 255 + 0.5).astype(int)
    assert np.abs(fast - ref).max() <= 1
    assert (fast != ref).mean() < 0.01
    assert fast[0, 0] == 0 and fast[0, -1] == 255


def test_normal_table_has_unit_variance_and_zero_mean():
    rng = np.random.default_rng(5)
    z = _raster.standard_normal_field(rng, (400, 300, 3))
    assert abs(float(z.mean())) < 0.01
    assert float(z.std()) == pytest.approx(1.0, abs=0.01)
    # Roughly Gaussian tails: about 4.55 % beyond 2 sigma.
    assert np.mean(np.abs(z) > 2) == pytest.approx(0.0455, abs=0.004)
