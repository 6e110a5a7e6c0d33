import json
import math
import re

import numpy as np
import pytest

from blurmeter.calibration import (
    MODEL_VERSION,
    CalibrationError,
    CalibrationModel,
    ModelError,
    ModelMismatchError,
    calibrate,
    crop_spec,
    fit_forward,
    fit_inverse,
    fit_polynomial,
    level_stats,
)

REQUIRED_FIT_KEYS = {"max_velocity", "degree", "coefficients", "r2", "rmse", "mae", "cv_mae",
                     "max_error", "p95_error"}

PIPELINE = {"preset": "reference",
            "options": {"preset": "reference", "theta": 60, "rope_rule": "script",
                        "crop_center": None, "crop_size": 401, "windows_pct": [100, 25]}}


def images_around(level_maq, velocities, offsets=(-1.0, 0.0, 1.0)):
    """Per-image arrays whose level means are exactly ``level_maq``."""
    v = np.repeat(velocities, len(offsets))
    q = np.repeat(level_maq, len(offsets)) + np.tile(offsets, len(level_maq))
    return v, q


# --------------------------------------------------------------------------- level statistics

def test_level_stats_groups_and_ignores_nan():
    v = [0.1, 0.1, 0.1, 0.2, 0.2, math.nan, 0.30000000000000004, 0.3]
    q = [1.0, 3.0, math.nan, 5.0, math.nan, 99.0, math.nan, math.nan]
    stats = level_stats(v, q)
    assert [s.velocity for s in stats] == [0.1, 0.2, 0.3]
    a, b, c = stats
    assert (a.n, a.n_total, a.maq_mean) == (2, 3, 2.0)
    assert a.maq_sd == pytest.approx(math.sqrt(2.0))  # sample std of {1, 3}
    assert a.valid == pytest.approx(2 / 3)
    assert (b.n, b.n_total, b.maq_mean) == (1, 2, 5.0) and math.isnan(b.maq_sd)
    assert (c.n, c.n_total) == (0, 2) and math.isnan(c.maq_mean) and c.valid == 0.0


def test_level_stats_valid_ratio_is_mean_over_images_with_a_maq():
    stats = level_stats([0.0, 0.0, 0.0, 0.5, 0.7], [1.0, math.nan, 3.0, 2.0, math.nan],
                        valid=[0.2, 0.0, 0.4, math.nan, 0.1])
    assert stats[0].valid == pytest.approx(0.3)  # the NaN-MAQ image's 0.0 is not averaged in
    assert math.isnan(stats[1].valid)
    assert math.isnan(stats[2].valid)  # no image with a MAQ: no validity of measured rows


# --------------------------------------------------------------------------- polynomial fits

def test_fit_polynomial_ascending_and_errors():
    x = np.array([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(fit_polynomial(x, 2 - 3 * x + 0.5 * x ** 2, 2), [2, -3, 0.5], atol=1e-12)
    with pytest.raises(CalibrationError, match="at least 3 distinct points, got 2"):
        fit_polynomial([1, 1, 2], [0, 1, 2], 2)
    with pytest.raises(CalibrationError, match="finite"):
        fit_polynomial([1, math.nan, 2], [0, 1, 2], 1)
    with pytest.raises(CalibrationError, match="non-negative integer"):
        fit_polynomial([1, 2, 3], [0, 1, 2], 1.5)


def test_inverse_recovers_known_quadratic_exactly():
    a, b, c = -0.073966, 0.016817, -0.000025
    level_q = np.array([3.2, 8.0, 13.5, 19.0, 24.1, 29.7, 33.3, 36.9, 40.2, 42.5, 44.1])
    level_v = a + b * level_q + c * level_q ** 2
    v, q = images_around(level_q, level_v)
    fit = fit_inverse(v, q, degree=2)
    np.testing.assert_allclose(fit.coefficients, [a, b, c], rtol=1e-9, atol=1e-12)
    assert fit.r2 == pytest.approx(1.0, abs=1e-12)
    assert fit.rmse < 1e-12 and fit.mae < 1e-12
    assert fit.n_levels == 11 and fit.n_images == 33
    assert fit.maq_range == (pytest.approx(3.2), pytest.approx(44.1))
    assert fit.monotonic
    # Images scatter +-1 px about their level mean, so CV errors are not zero.
    assert fit.cv_mae > 0 and fit.max_error >= fit.p95_error >= 0
    assert REQUIRED_FIT_KEYS <= set(fit.to_dict())


def test_inverse_metrics_hand_computed_linear():
    # Level means (q, v): (0, 0), (2, 1), (4, 1.5). Least squares by hand:
    # slope 3/8, intercept 1/12; residuals -1/12, 1/6, -1/12;
    # SS_res = 1/24, SS_tot = 7/6 -> R² = 27/28, RMSE = sqrt(1/72), MAE = 1/9.
    fit = fit_inverse([0.0, 1.0, 1.5], [0.0, 2.0, 4.0], degree=1)
    np.testing.assert_allclose(fit.coefficients, [1 / 12, 3 / 8], atol=1e-12)
    assert fit.r2 == pytest.approx(27 / 28)
    assert fit.rmse == pytest.approx(math.sqrt(1 / 72))
    assert fit.mae == pytest.approx(1 / 9)
    assert fit.residual_sd == pytest.approx(math.sqrt(1 / 24))  # one degree of freedom


def test_leave_one_image_out_hand_computed_linear():
    # Levels: v=0 {q=0}, v=1 {q=1, q=3} (mean 2), v=2 {q=4}; full fit v = q/2.
    # Leaving out q=0 or q=4 empties its level; the two remaining points still
    # give v = q/2, so those predictions are exact. Leaving out q=1 gives points
    # (0,0),(3,1),(4,2): v = 6q/13 - 1/13, prediction 5/13 (error -8/13).
    # Leaving out q=3 gives (0,0),(1,1),(4,2): v = 6q/13 + 3/13, prediction
    # 21/13 (error +8/13).
    fit = fit_inverse([0, 1, 1, 2], [0, 1, 3, 4], degree=1)
    np.testing.assert_allclose(fit.coefficients, [0, 0.5], atol=1e-12)
    np.testing.assert_allclose(fit.cv_predicted, [0, 5 / 13, 21 / 13, 2], atol=1e-12)
    assert fit.cv_mae == pytest.approx(4 / 13)
    assert fit.max_error == pytest.approx(8 / 13)
    assert fit.p95_error == pytest.approx(8 / 13)
    assert fit.cv_rmse == pytest.approx(math.sqrt(32) / 13)
    assert fit.cv_bias == pytest.approx(0, abs=1e-12)
    assert fit.n_cv == 4


def test_p95_uses_linear_interpolation_of_abs_errors():
    # Degree 0 makes each CV prediction the mean of the remaining level
    # velocities: 4/3 while all three levels remain, 0.5 when the single v=3
    # image is left out. |errors| sorted: 1/3, 1/3, 4/3, 4/3, 5/2; the 95th
    # percentile sits at rank 0.95*4 = 3.8: 4/3 + 0.8*(5/2 - 4/3) = 34/15.
    fit = fit_inverse([0, 0, 1, 1, 3], [1, 2, 3, 4, 5], degree=0)
    assert fit.max_error == pytest.approx(2.5)
    assert fit.p95_error == pytest.approx(34 / 15)
    assert fit.cv_mae == pytest.approx(7 / 6)


def test_restricted_subset_uses_levels_up_to_max_velocity():
    velocities = np.arange(11) * 0.1  # 0.7 is 0.7000000000000001 here
    level_q = 3 + 50 * velocities
    v, q = images_around(level_q, velocities)
    rest = fit_inverse(v, q, degree=2, max_velocity=0.7)
    full = fit_inverse(v, q, degree=2)
    assert rest.n_levels == 8 and full.n_levels == 11
    assert rest.velocity_range == (0.0, pytest.approx(0.7))
    assert rest.maq_range == (3.0, pytest.approx(38.0))
    assert rest.max_velocity == 0.7 and full.max_velocity is None
    report = calibrate(v, q, degree=2, max_velocity=0.7)
    d = report.to_dict()
    assert d["restricted"]["n_levels"] == 8 and d["full"]["n_levels"] == 11
    assert d["forward"]["restricted"]["n_levels"] == 8
    assert REQUIRED_FIT_KEYS <= set(d["restricted"]) and REQUIRED_FIT_KEYS <= set(d["full"])
    assert len(d["levels"]) == 11


def test_restricted_and_full_differ_when_the_curve_saturates():
    velocities = np.arange(11) * 0.1
    level_q = np.minimum(60 * velocities, 40) + 2  # saturates above 0.67 m/s
    v, q = images_around(level_q, velocities)
    report = calibrate(v, q, degree=2)
    assert report.restricted.r2 > report.full.r2
    assert report.restricted.cv_mae < report.full.cv_mae


def test_nan_maq_images_and_levels_are_ignored():
    v = [0.0, 0.0, 0.1, 0.1, 0.2, 0.2, 0.3, 0.3]
    q = [1.0, math.nan, 3.0, 5.0, math.nan, math.nan, 7.0, 9.0]
    fit = fit_inverse(v, q, degree=1)
    assert fit.n_levels == 3 and fit.n_images == 5
    assert [lv.velocity for lv in fit.levels] == [0.0, 0.1, 0.2, 0.3]
    # Level means 1, 4, 8 for v = 0, 0.1, 0.3.
    expected = np.polynomial.polynomial.polyfit([1, 4, 8], [0, 0.1, 0.3], 1)
    np.testing.assert_allclose(fit.coefficients, expected)


def test_nan_velocities_are_ignored():
    fit = fit_inverse([0, 1, 2, math.nan], [0, 2, 4, 100], degree=1)
    assert fit.n_images == 3
    np.testing.assert_allclose(fit.coefficients, [0, 0.5], atol=1e-12)


@pytest.mark.parametrize("v, q, degree, message", [
    ([0, 1, 2], [math.nan] * 3, 2, "every image MAQ is NaN"),
    ([0.5, 0.5, 0.5], [1, 2, 3], 1, "1 velocity level"),
    ([0, 1, 2], [1, 2, 3], 3, "needs at least 4"),
    ([0.8, 0.9], [1, 2], 1, "no images with velocity <= 0.7"),
])
def test_degenerate_inputs_raise(v, q, degree, message):
    with pytest.raises(CalibrationError, match=message):
        fit_inverse(v, q, degree=degree, max_velocity=0.7 if "0.7" in message else None)


def test_mismatched_lengths_raise():
    with pytest.raises(CalibrationError, match="same length"):
        fit_inverse([0, 1], [1, 2, 3], degree=1)


def test_calibrate_names_the_failing_subset():
    with pytest.raises(CalibrationError, match=r"v <= 0.7 m/s has 2 velocity level"):
        calibrate([0.0, 0.5, 0.9, 1.0], [1, 2, 3, 4], degree=2)


def test_forward_fit_recovers_known_polynomial():
    velocities = np.arange(11) * 0.1
    level_q = 5 + 40 * velocities + 10 * velocities ** 2
    v, q = images_around(level_q, velocities)
    fwd = fit_forward(v, q, degree=2)
    np.testing.assert_allclose(fwd.coefficients, [5, 40, 10], atol=1e-9)
    assert fwd.r2 == pytest.approx(1.0) and fwd.rmse < 1e-9
    assert fit_forward(v, q, degree=2, max_velocity=0.5).n_levels == 6


# --------------------------------------------------------------------------- model file

@pytest.fixture
def model():
    velocities = np.arange(8) * 0.1
    level_q = 3 + 75 * velocities
    v, q = images_around(level_q, velocities, offsets=(-2.0, 0.0, 2.0))
    fit = fit_inverse(v, q, degree=2, max_velocity=0.7)
    return CalibrationModel.from_fit(fit, PIPELINE, source="results.csv")


def test_model_document_layout(model):
    doc = model.to_dict()
    assert doc["format"] == "blurmeter-calibration" and doc["version"] == MODEL_VERSION
    assert doc["pipeline"]["preset"] == "reference"
    assert doc["pipeline"]["crop"] == {"crop_center": None, "crop_size": 401}
    m = doc["model"]
    assert m["kind"] == "inverse-polynomial" and m["degree"] == 2 and len(m["coefficients"]) == 3
    assert m["maq_range_px"] == [pytest.approx(3.0), pytest.approx(55.5)]
    assert m["velocity_range_mps"] == [0.0, pytest.approx(0.7)]
    assert m["cv_mae_mps"] > 0 and m["cv_rmse_mps"] >= m["cv_mae_mps"]
    assert len(doc["training"]["levels"]) == 8 and doc["training"]["source"] == "results.csv"


def test_model_save_load_round_trip(model, tmp_path):
    path = model.save(tmp_path / "model.json")
    loaded = CalibrationModel.load(path)
    np.testing.assert_array_equal(loaded.coefficients, model.coefficients)
    assert loaded.to_dict() == json.loads(path.read_text())
    assert loaded.pipeline == model.pipeline
    q = [5.0, 20.0, 54.0]
    np.testing.assert_array_equal(loaded.estimate_many(q).velocity_mps, model.estimate_many(q).velocity_mps)


def test_model_load_refuses_other_formats_and_newer_versions(model, tmp_path):
    path = tmp_path / "m.json"
    path.write_text("{not json")
    with pytest.raises(ModelError, match="not JSON"):
        CalibrationModel.load(path)
    doc = model.to_dict()
    path.write_text(json.dumps(dict(doc, format="something-else")))
    with pytest.raises(ModelError, match="not a blurmeter calibration model"):
        CalibrationModel.load(path)
    path.write_text(json.dumps(dict(doc, version=MODEL_VERSION + 1)))
    with pytest.raises(ModelError, match="newer blurmeter"):
        CalibrationModel.load(path)
    with pytest.raises(ModelError, match="does not exist"):
        CalibrationModel.load(tmp_path / "absent.json")


def test_model_load_names_missing_keys(model, tmp_path):
    doc = model.to_dict()
    del doc["model"]["coefficients"]
    del doc["model"]["maq_range_px"]
    del doc["pipeline"]
    path = tmp_path / "m.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ModelError) as info:
        CalibrationModel.load(path)
    msg = str(info.value)
    assert "pipeline" in msg and "model.coefficients" in msg and "model.maq_range_px" in msg


def test_model_load_rejects_inconsistent_degree(model, tmp_path):
    doc = model.to_dict()
    doc["model"]["coefficients"] = [0.1, 0.2]
    path = tmp_path / "m.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ModelError, match="needs 3 finite coefficients"):
        CalibrationModel.load(path)


def test_check_compatible_accepts_equal_settings(model):
    same = json.loads(json.dumps(PIPELINE))  # lists instead of tuples, as on disk
    model.check_compatible(same)
    opts = dict(PIPELINE["options"], windows_pct=(100, 25), theta=60.0)
    model.check_compatible({"preset": "reference", "options": opts})


def test_check_compatible_names_every_differing_key(model):
    other = {"preset": "paper-text",
             "options": dict(PIPELINE["options"], preset="paper-text", theta=30, crop_size=400,
                             new_flag=True)}
    with pytest.raises(ModelMismatchError) as info:
        model.check_compatible(other)
    keys = [k for k, _, _ in info.value.differences]
    assert keys == ["preset", "options.new_flag", "options.theta", "crop.crop_size"]
    msg = str(info.value)
    assert 'preset: model "reference", given "paper-text"' in msg
    assert "options.theta: model 60, given 30" in msg
    assert "crop.crop_size: model 401, given 400" in msg
    assert "options.new_flag: model (not set), given true" in msg


def test_crop_spec_takes_crop_options_only():
    assert crop_spec({"crop_center": [450, 720], "crop_size": 401, "theta": 60}) == \
        {"crop_center": [450, 720], "crop_size": 401}
    assert crop_spec({"crop": {"mode": "auto", "size": 401}}) == {"mode": "auto", "size": 401}


def test_estimate_in_range_and_uncertainty(model):
    est = model.estimate(30.0)
    expected = np.polynomial.polynomial.polyval(30.0, model.coefficients)
    assert est.velocity_mps == pytest.approx(expected)
    assert est.in_range and est.reason is None
    assert math.isfinite(est.uncertainty_mps) and est.uncertainty_mps > 0
    assert est.uncertainty_mps == pytest.approx(model.cv_rmse_mps)


def test_estimate_propagates_image_maq_scatter(model):
    base = model.estimate(30.0)
    noisy = model.estimate(30.0, maq_se_px=3.0)
    slope = np.polynomial.polynomial.polyval(30.0, np.polynomial.polynomial.polyder(model.coefficients))
    assert noisy.uncertainty_mps == pytest.approx(math.hypot(base.uncertainty_mps, slope * 3.0))
    assert noisy.velocity_mps == base.velocity_mps


def test_estimate_out_of_range_and_nan(model):
    lo, hi = model.maq_range_px
    many = model.estimate_many([lo - 0.5, lo, hi, hi + 10, math.nan])
    assert list(many.in_range) == [False, True, True, False, False]
    assert "outside the calibrated span" in many[0].reason
    assert math.isfinite(many[3].velocity_mps)  # extrapolated, but flagged
    nan_est = many[4]
    assert math.isnan(nan_est.velocity_mps) and math.isnan(nan_est.uncertainty_mps)
    assert "no valid MAQ" in nan_est.reason
    assert len(many) == 5 and [e.maq_px for e in many][1] == lo


def test_uncertainty_falls_back_without_cv(model):
    m = CalibrationModel(model.coefficients, model.maq_range_px, model.velocity_range_mps, PIPELINE,
                         residual_sd_mps=0.02)
    assert m.estimate(20.0).uncertainty_mps == pytest.approx(0.02)


def test_truncated_model_file_says_it_ends_early(model, tmp_path):
    path = model.save(tmp_path / "m.json")
    text = path.read_text()
    for cut in (len(text) // 3, len(text) - 3):
        path.write_text(text[:cut])
        with pytest.raises(ModelError, match=r"the file ends early .*truncated at line \d+"):
            CalibrationModel.load(path)


def test_reversed_or_non_finite_ranges_are_refused(model, tmp_path):
    path = tmp_path / "m.json"
    for key, value in (("maq_range_px", [55.5, 3.0]), ("velocity_range_mps", [0.7, 0.0]),
                       ("maq_range_px", [3.0, float("inf")])):
        doc = model.to_dict()
        doc["model"][key] = value
        path.write_text(json.dumps(doc))
        with pytest.raises(ModelError, match=f"model.{key} must be \\[low, high\\]"):
            CalibrationModel.load(path)


@pytest.mark.parametrize("section, key, value, says", [
    ("model", "fit_maq_px", "x", "model.fit_maq_px must list at least"),
    ("model", "fit_maq_px", [3.0, 10.0], "model.fit_maq_px must list at least 3"),
    ("model", "residual_sd_mps", "0.04", "model.residual_sd_mps must be a number"),
    ("model", "cv_rmse_mps", [1], "model.cv_rmse_mps must be a number"),
    ("model", "n_levels", "x", "model.n_levels must be a count"),
    ("model", "monotonic", "yes", "model.monotonic must be true or false"),
    (None, "training", "x", "training must be an object"),
    ("training", "valid_maq_span", [0.3], "training.valid_maq_span must be [low, high]"),
    ("training", "valid_maq_span", [0.4, 0.2], "training.valid_maq_span must be [low, high]"),
    ("training", "image_format", 5, "training.image_format must be a format name"),
])
def test_damaged_optional_records_are_refused_not_ignored(model, tmp_path, section, key, value, says):
    # Each feeds the ± or the measurability check: a wrong type ended in a traceback or,
    # for the validity span, silently turned the check off.
    doc = json.loads(json.dumps(model.to_dict()))
    doc.setdefault("training", {})
    (doc if section is None else doc[section])[key] = value
    path = tmp_path / "m.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ModelError, match=re.escape(says)):
        CalibrationModel.load(path)
    # Absent (older models) or, for a required number, null stays accepted.
    if section is not None:
        if key == "residual_sd_mps":
            doc[section][key] = None
        else:
            doc[section].pop(key)
        path.write_text(json.dumps(doc))
        CalibrationModel.load(path)


def _saturating_sweep():
    """A sweep whose MAQ flattens above 0.7 m/s, as on the rig: level means of the demo."""
    velocities = np.round(np.arange(11) * 0.1, 1)
    level_q = np.array([2.68, 3.74, 6.21, 11.58, 16.20, 21.52, 26.71, 31.64, 35.67, 40.06, 44.75])
    return images_around(level_q, velocities, offsets=(-1.5, -0.5, 0.5, 1.5))


def test_uncertainty_widens_outside_the_calibrated_span():
    v, q = _saturating_sweep()
    model = CalibrationModel.from_fit(fit_inverse(v, q, degree=2, max_velocity=0.7), PIPELINE)
    inside = model.estimate(16.2)
    outside = model.estimate(44.75)  # the 1.0 m/s level, extrapolated from a 0-0.7 m/s fit
    assert inside.in_range and not outside.in_range
    # Prediction interval: sqrt(cv_rmse^2 + residual_sd^2 * h(q)), h the leverage of the design.
    for est, q0 in ((inside, 16.2), (outside, 44.75)):
        h = float(model.leverage(q0)[0])
        assert est.uncertainty_mps == pytest.approx(math.hypot(model.cv_rmse_mps, model.residual_sd_mps
                                                               * math.sqrt(h)))
    assert float(model.leverage(44.75)[0]) > 5 * float(model.leverage(16.2)[0])
    assert outside.uncertainty_mps > 1.5 * inside.uncertainty_mps
    # The error made there (true 1.0 m/s) is within ~2 sigma instead of ~5 with a flat ±.
    assert abs(outside.velocity_mps - 1.0) < 2.5 * outside.uncertainty_mps


def test_leverage_matches_the_textbook_formula():
    v, q = _saturating_sweep()
    fit = fit_inverse(v, q, degree=2, max_velocity=0.7)
    model = CalibrationModel.from_fit(fit, PIPELINE)
    x = np.array([lv.maq_mean for lv in fit.levels])
    X = np.vander(x, 3, increasing=True)
    for q0 in (2.0, 20.0, 60.0):
        x0 = np.array([1.0, q0, q0 * q0])
        assert float(model.leverage(q0)[0]) == pytest.approx(x0 @ np.linalg.inv(X.T @ X) @ x0, rel=1e-6)


def test_exactly_determined_fit_gives_no_uncertainty():
    velocities = np.array([0.0, 0.3, 0.6])
    v, q = images_around(3 + 60 * velocities, velocities, offsets=(0.0,))  # one image per level
    fit = fit_inverse(v, q, degree=2)
    model = CalibrationModel.from_fit(fit, PIPELINE)
    assert model.residual_dof == 0 and math.isnan(model.calibration_sd_mps)
    est = model.estimate(20.0, maq_se_px=0.5)
    assert math.isfinite(est.velocity_mps) and math.isnan(est.uncertainty_mps)
    assert "exactly determined (3 levels for degree 2" in est.reason


def test_every_name_of_the_former_module_is_still_importable():
    import blurmeter
    import blurmeter.calibration as calibration

    for name in ("CalibrationError", "CalibrationModel", "CalibrationReport", "Estimate", "Estimates",
                 "FitReport", "ForwardFit", "LevelStat", "ModelError", "ModelMismatchError", "calibrate",
                 "crop_spec", "fit_forward", "fit_inverse", "fit_polynomial", "level_stats",
                 "MODEL_FORMAT", "MODEL_VERSION", "LEVEL_DECIMALS", "SUBSET_TOLERANCE", "_MISSING",
                 "_polyval", "_pipeline_dict", "_same", "_jsonable"):
        assert hasattr(calibration, name), name
    assert blurmeter.calibrate is calibration.calibrate
    assert calibration._polyval([1.0, 2.0], 3.0) == 7.0


# ---- fitting on a measured reference (docs/reference.md) ---------------------------------------

def test_quantisation_and_reference_uncertainty_by_hand():
    from blurmeter.calibration.reference import quantisation_u, reference_u, slot_arc_from_banner

    arc = 2 * math.pi * 0.5 / 20                                  # 157.08 mm
    # 1 mm/s rounding: 0.001/sqrt(12) = 0.2887 mm/s; 4 us timestamps at 1 m/s:
    # 1**2 / 0.15708 * 4e-6 / sqrt(6) = 10.40 um/s.
    assert quantisation_u(1.0) == pytest.approx(math.hypot(2.88675e-4, 1.03962e-5), rel=1e-5)
    assert quantisation_u(5.0) == pytest.approx(math.hypot(2.88675e-4, 25 / arc * 4e-6 / math.sqrt(6)))
    assert reference_u(0.5, 0.002) == pytest.approx(math.hypot(quantisation_u(0.5), 0.002))
    assert reference_u(0.5, math.nan) == quantisation_u(0.5)     # an unknown spread counts as 0
    assert slot_arc_from_banner("#BLURMETER,0.2.0,PROTO,2,SLOTS,10,RADIUS_MM,250") == \
        pytest.approx(2 * math.pi * 0.25 / 10)
    assert slot_arc_from_banner("") == pytest.approx(arc)


def test_a_reference_fit_groups_by_level_and_fits_the_mean_reference():
    # Two images per level, measured a little off the label and off each other.
    nominal = np.repeat([0.0, 0.2, 0.4, 0.6], 2)
    ref = nominal + np.array([0, 0, 0.004, 0.006, 0.003, 0.005, -0.002, 0.0])
    q = np.array([1.0, 1.2, 10.0, 10.4, 20.0, 20.2, 30.0, 31.0])
    u = np.full(8, 0.001)
    fit = fit_inverse(ref, q, 1, 0.4, level=nominal, velocity_u=u)
    # v <= 0.4 by the label: the 0.4 level measured at 0.404 stays in; the points are the means.
    assert [lv.nominal for lv in fit.levels] == [0.0, 0.2, 0.4]
    x = [1.1, 10.2, 20.1]
    y = [0.0, 0.205, 0.404]
    assert [lv.velocity for lv in fit.levels] == pytest.approx(y)
    assert fit.coefficients == pytest.approx(np.polynomial.polynomial.polyfit(x, y, 1))
    assert fit.reference_u == pytest.approx(0.001)
    # Leave-one-image-out: image 2 (q 10.0, ref 0.204) against a refit without it, whose
    # 0.2 level is then (10.4, 0.206).
    c = np.polynomial.polynomial.polyfit([1.1, 10.4, 20.1], [0.0, 0.206, 0.404], 1)
    assert fit.cv_predicted[2] == pytest.approx(c[0] + c[1] * 10.0)
    assert fit.cv_true[2] == pytest.approx(0.204)
    # Labels as velocities: grouped by them, the paper's fit, whatever the references were.
    plain = fit_inverse(nominal, q, 1, 0.4)
    assert [lv.velocity for lv in plain.levels] == [0.0, 0.2, 0.4] and plain.reference_u == 0.0


def test_the_reference_uncertainty_widens_the_estimate_in_quadrature():
    nominal = np.repeat([0.0, 0.2, 0.4, 0.6, 0.8], 3)
    q = nominal * 50 + np.tile([-0.5, 0.0, 0.6], 5) + 1.0
    u = np.repeat([0.001, 0.001, 0.002, 0.003, 0.004], 3)
    fit = fit_inverse(nominal * 1.01, q, 1, None, level=nominal, velocity_u=u)
    ref_model = CalibrationModel.from_fit(fit, PIPELINE, velocity_source="reference")
    plain = CalibrationModel.from_fit(fit, PIPELINE)       # the same fit, without the reference's u
    plain.metrics["fit_reference_u_mps"] = [0.0] * 5
    assert ref_model.velocity_source == "reference" and plain.velocity_source == "nominal"
    assert ref_model.metrics["reference_u_mps"] == pytest.approx(math.sqrt(np.mean(
        np.array([0.001, 0.001, 0.002, 0.003, 0.004]) ** 2)))
    # At the 0.4 level's mean MAQ: plain sigma**2 + 0.002**2; half-way to the next level the
    # reference uncertainty is interpolated (0.0025).
    at = fit.levels[2].maq_mean
    assert ref_model.estimate(at).uncertainty_mps == pytest.approx(
        math.sqrt(plain.estimate(at).uncertainty_mps ** 2 + 0.002 ** 2), rel=1e-12)
    mid = (fit.levels[2].maq_mean + fit.levels[3].maq_mean) / 2
    assert ref_model.reference_u(mid)[0] == pytest.approx(0.0025)
    assert ref_model.estimate(mid).uncertainty_mps == pytest.approx(
        math.sqrt(plain.estimate(mid).uncertainty_mps ** 2 + 0.0025 ** 2), rel=1e-12)


def test_a_model_without_a_velocity_source_is_nominal_and_a_damaged_one_is_refused(tmp_path):
    nominal = np.repeat([0.0, 0.2, 0.4, 0.6], 2)
    q = nominal * 50 + np.tile([0.0, 0.5], 4)
    fit = fit_inverse(nominal, q, 1, None, level=nominal, velocity_u=np.full(8, 0.001))
    doc = CalibrationModel.from_fit(fit, PIPELINE, velocity_source="reference").to_dict()
    old = json.loads(json.dumps(doc))
    for key in ("velocity_source", "reference_u_mps", "fit_reference_u_mps"):
        del old["model"][key]
    legacy = CalibrationModel.from_dict(old)
    assert legacy.velocity_source == "nominal" and legacy.reference_u(10.0)[0] == 0.0
    bad = json.loads(json.dumps(doc))
    bad["model"]["fit_reference_u_mps"] = [0.001]                 # one per level, not one
    with pytest.raises(ModelError, match="fit_reference_u_mps"):
        CalibrationModel.from_dict(bad)
    bad = json.loads(json.dumps(doc))
    bad["model"]["velocity_source"] = "label"
    with pytest.raises(ModelError, match="velocity_source"):
        CalibrationModel.from_dict(bad)


def test_loio_cv_is_the_refit_without_each_image():
    # The CV reuses the level means an image does not belong to; every prediction must equal
    # the plain refit without that image (same floats), with a level of one image dropped.
    from blurmeter.calibration._poly import polyval
    from blurmeter.calibration.fitting import fit_inverse, fit_polynomial

    rng = np.random.default_rng(5)
    v = np.repeat(np.round(np.arange(0.0, 0.71, 0.1), 1), [3, 1, 4, 2, 3, 5, 1, 2])
    q = 8.0 + 45.0 * v + 6.0 * v ** 2 + rng.normal(0.0, 1.5, v.size)
    q[4] = np.nan
    for level in (None, v):
        vel = v if level is None else v + rng.normal(0.0, 0.004, v.size)
        fit = fit_inverse(vel, q, 2, level=level)
        keep = np.isfinite(q)
        vi, qi, keys = vel[keep], q[keep], v[keep]
        for i in range(vi.size):
            others = np.arange(vi.size) != i
            lv = [k for k in np.unique(keys) if np.any(others & (keys == k))]
            xs = [float(np.mean(qi[others & (keys == k)])) for k in lv]
            ys = [float(k) if level is None else float(np.mean(vi[others & (keys == k)])) for k in lv]
            assert fit.cv_predicted[i] == float(polyval(fit_polynomial(xs, ys, 2), qi[i]))
