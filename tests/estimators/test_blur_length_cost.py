"""blur-length's cost (issue 15 item 3): the work per frame, counted, and the shortcuts that cut it
giving the values of the direct computations. No timing here: the speed itself is
``bench/estimators.py``'s."""

import numpy as np

import blurmeter.estimators._smear_fit as smear_fit
import blurmeter.pipeline._smear_centre as smear_centre
from blurmeter.estimators import get_estimator
from blurmeter.estimators._marker_ink import _level_residual, _quadratic_course
from blurmeter.sim import DEFAULT_SCENE, render_frame

EST = get_estimator("blur-length")
STRONG = DEFAULT_SCENE.replace(flicker_depth=0.85, exposure_s=1 / 55, rolling_shutter_line_s=20e-3 / 1600)


def test_the_smear_fit_computes_each_points_parts_once(monkeypatch):
    # Gauss-Newton takes the Jacobian where it has just evaluated the residual: the exponentials,
    # sincs and the stretched marginal's FFTs at that point are computed once (revision 7's first
    # code computed them again for every Jacobian: 1080 evaluations for 595 points on the bench's
    # strong-flicker frames).
    points, evaluations, models = set(), [], []
    real = smear_fit._Model._parts

    def counted(self, u, d, s):
        models.append(self)            # alive, so that no later fit's model takes its id
        points.add((id(self), u, d, s))
        evaluations.append((id(self), u, d, s))
        return real(self, u, d, s)

    monkeypatch.setattr(smear_fit._Model, "_parts", counted)
    result = EST.measure(render_frame(0.6, seed=3, scene=STRONG).image)
    assert result.measurable and result.details.get("length_from") == "ramps"
    assert len(evaluations) == len(points) > 10


def test_the_ramp_fits_jacobian_trials_are_one_stacked_evaluation_with_the_single_ones_values(monkeypatch):
    rows = []
    real = smear_centre._Ramps.bases

    def counted(self, Q):
        rows.append(Q.shape[0])
        return real(self, Q)

    monkeypatch.setattr(smear_centre._Ramps, "bases", counted)
    result = EST.measure(render_frame(0.8, seed=5, scene=STRONG).image)
    assert result.details.get("length_from") == "ramps"
    # One evaluation of all five parameters' trials per Gauss-Newton iteration, the steps one by
    # one: far fewer calls than one per trial (revision 7's first code: 5 per iteration).
    stacked = [n for n in rows if n > 1]
    assert stacked and set(stacked) == {5} and len(rows) < 3 * len(stacked) + 3

    # The stacked evaluation is the single evaluations' (to rounding).
    x = np.arange(120, dtype=float)
    profile = 1.0 - 0.9 * np.clip((np.abs(x - 60.0) - 5.0) / -30.0 + 1.0, 0.0, 1.0)
    model = smear_centre._Ramps(x, profile, blur=True)
    q = np.array([60.0, 40.0, 30.0, 1.7, 1.5])
    Q = q[None, :] + np.diag([0.05, 0.05, 0.05, 0.005, 0.02])
    r_many, coef_many = model.solve_many(Q)
    for i in range(5):
        r_one, coef_one = model.solve(Q[i])
        np.testing.assert_allclose(r_many[i], r_one, rtol=0, atol=1e-12)
        np.testing.assert_allclose(coef_many[i], coef_one, rtol=1e-10, atol=1e-12)


def test_the_bands_quadratic_course_is_polyfits():
    rng = np.random.default_rng(1)
    xs = np.linspace(-1.0, 1.0, 401)
    profiles = np.stack([0.8 + 0.05 * xs - 0.03 * xs * xs + 0.01 * rng.standard_normal(401) for _ in range(2)])
    expected = [np.polyval(np.polyfit(xs, p, 2), xs) for p in profiles]
    np.testing.assert_allclose(_quadratic_course(profiles), expected, rtol=0, atol=1e-12)


def test_the_coverages_residue_from_the_rings_moments_is_the_pixelwise_least_squares():
    rng = np.random.default_rng(2)
    nr, nc = 150, 200
    ya, xb = np.mgrid[0:nr, 0:nc]
    c = 0.004 + 0.002 * ya / nr - 0.003 * (xb / nc) ** 2 + 0.001 * rng.standard_normal((nr, nc))
    c[50:100, 60:140] += 0.9                                   # the dot's smear
    got = _level_residual(c)
    # The direct fit over the ring's pixels (revision 7's first code).
    import cv2

    ink = cv2.dilate((cv2.blur(c.astype(np.float32), (5, 5)) > 0.03).astype(np.uint8), np.ones((9, 9), np.uint8))
    ys, xs = np.nonzero(~ink.astype(bool))
    a, b = ys * (2.0 / nr) - 1.0, xs * (2.0 / nc) - 1.0
    X = np.stack([np.ones_like(a), a, b, a * a, a * b, b * b])
    coef = np.linalg.solve(X @ X.T + 1e-9 * np.eye(6), X @ c[ys, xs])
    A = (np.arange(nr) * (2.0 / nr) - 1.0)[:, None]
    B = (np.arange(nc) * (2.0 / nc) - 1.0)[None, :]
    expected = c - (coef[0] + coef[1] * A + coef[2] * B + coef[3] * A * A + coef[4] * A * B + coef[5] * B * B)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    assert abs(float(np.median(got[:30]))) < 5e-4               # the paper's pedestal is gone


def test_the_flat_fields_row_median_is_numpys():
    from blurmeter.estimators._marker_ink import _row_median

    rng = np.random.default_rng(3)
    for cols in (1, 2, 99, 100):
        x = rng.random((40, cols))
        np.testing.assert_array_equal(_row_median(x.copy()), np.median(x, axis=1))


def test_the_shears_phase_ramp_is_the_direct_exponential():
    from blurmeter.estimators.blur_length import _phase_ramp

    a = 2 * np.pi * 0.013 * (np.arange(156.0) - 77.3)
    for count in (1, 16, 17, 153):
        k = np.arange(1, count + 1) / 512
        np.testing.assert_allclose(_phase_ramp(a, k), np.exp(1j * np.outer(a, k)), rtol=0, atol=1e-14)
