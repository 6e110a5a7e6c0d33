"""Estimator specs NAME[:key=value,...]: parsing, checking, formatting, revisions, records."""

import pytest

from blurmeter import evaluation
from blurmeter.estimators import (BlurLength, EstimatorError, MaqEstimator, estimator_from_spec,
                                  estimator_param_names, format_estimator_spec, get_estimator,
                                  param_differences, parse_estimator_spec, stated_params)


def test_a_spec_gives_numbers_lists_and_strings():
    name, params = parse_estimator_spec(" blur-length:exposure_s=0.01, flicker_hz=100/120,tone_curve=linear,"
                                        "margin_px=8,flicker_prior=1e-1")
    assert name == "blur-length"
    assert params == {"exposure_s": 0.01, "flicker_hz": (100, 120), "tone_curve": "linear", "margin_px": 8,
                      "flicker_prior": 0.1}
    assert isinstance(params["margin_px"], int) and isinstance(params["exposure_s"], float)
    assert parse_estimator_spec("maq") == ("maq", {})
    assert parse_estimator_spec("blur-effect:axis=none")[1] == {"axis": None}
    assert parse_estimator_spec("x:a=TRUE,b=false")[1] == {"a": True, "b": False}
    est = estimator_from_spec("blur-length:exposure_s=0.01,flicker_hz=120")
    assert est.exposure_s == 0.01 and est.flicker_hz == (120.0,) and est.flicker_cycles == (pytest.approx(1.2),)
    # An int where the estimator wants one (cv2 kernels refuse 3.0).
    assert estimator_from_spec("laplacian:ksize=3").params() == {"ksize": 3}


@pytest.mark.parametrize("spec, words", [
    ("blur-length:", "nothing after ':'"),
    (":exposure_s=1", "no estimator name before ':'"),
    ("blur-length:exposure_s", "'exposure_s' is not key=value"),
    ("blur-length:=3", "'=3' is not key=value"),
    ("blur-length:exposure_s=", "exposure_s has no value"),
    ("blur-length:exposure_s=0.01,exposure_s=0.02", "exposure_s is given twice"),
    ("blur-length:flicker_hz=100/mains", "flicker_hz: '100/mains' is not a list of numbers"),
])
def test_a_malformed_spec_names_the_problem(spec, words):
    with pytest.raises(EstimatorError) as err:
        parse_estimator_spec(spec)
    assert words in str(err.value) and repr(spec) in str(err.value)


@pytest.mark.parametrize("spec, words", [
    ("blur-lenght", "unknown estimator 'blur-lenght'; choose from maq, blur-length"),
    ("blur-length:exposure=0.01", "estimator 'blur-length' has no parameter 'exposure'; it takes tone_curve, "
                                  "gamma, margin_px"),
    ("maq:preset=fast", "estimator 'maq' has no parameter 'preset'; it takes no parameters"),
    ("blur-length:exposure_s=-0.01", "estimator 'blur-length': exposure_s must be a number >= 0, got -0.01"),
    ("blur-length:tone_curve=log", "estimator 'blur-length': tone_curve must be one of"),
    ("blur-length:flicker_hz=0/100", "0 (steady light) cannot be one of several candidates"),
    ("laplacian:ksize=4", "estimator 'laplacian': ksize must be 1, 3, 5 or 7, got 4"),
])
def test_an_unknown_name_key_or_bad_value_is_an_estimator_error(spec, words):
    with pytest.raises(EstimatorError) as err:
        estimator_from_spec(spec)
    assert words in str(err.value)


def test_evaluation_re_exports_the_same_parser():
    assert evaluation.estimator_from_spec is estimator_from_spec


def test_parameter_names_and_stated_params_compare_as_records_do():
    assert estimator_param_names("maq") == ()
    assert "exposure_s" in estimator_param_names("blur-length") and "options" not in estimator_param_names("blur-length")
    # What a spec states, as params() records it: a tuple is a list, a float margin an int.
    assert stated_params("blur-length", {"flicker_hz": (100, 120), "margin_px": 8.0}) == \
        {"flicker_hz": [100.0, 120.0], "margin_px": 8}
    recorded = get_estimator("blur-length", exposure_s=0.02).params()
    assert param_differences(recorded, {"exposure_s": 0.02, "flicker_hz": [100.0, 120.0]}, keys=["exposure_s", "flicker_hz"]) == []
    assert param_differences(recorded, {"exposure_s": 0.01}, keys=["exposure_s"]) == [("exposure_s", 0.02, 0.01)]
    spec = format_estimator_spec("blur-length", {"exposure_s": 0.02, "flicker_hz": [100.0, 120.0]})
    assert spec == "blur-length:exposure_s=0.02,flicker_hz=100/120"
    assert stated_params(*parse_estimator_spec(spec)) == {"exposure_s": 0.02, "flicker_hz": [100.0, 120.0]}


def test_records_carry_the_revision_and_the_params_as_measured():
    assert MaqEstimator.revision == 1 and BlurLength.revision == 8
    rec = estimator_from_spec("blur-length:exposure_s=0.02").record()
    assert rec["name"] == "blur-length" and rec["unit"] == "px" and rec["revision"] == 8
    assert rec["params"]["exposure_s"] == 0.02 and rec["params"]["flicker_hz"] == [100.0, 120.0]
    assert get_estimator("cepstrum").record()["revision"] == 1
