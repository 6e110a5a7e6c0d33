"""The accuracy study's estimator specs: one sweep compares variants of an estimator."""

import pytest

from blurmeter.estimators import EstimatorError
from blurmeter.evaluation import estimator_from_spec


def test_a_spec_names_an_estimator_and_its_parameters():
    est = estimator_from_spec("blur-length:flicker_hz=0, margin_px=8,tone_curve=linear")
    assert est.name == "blur-length"
    p = est.params()
    assert p["flicker_hz"] == 0.0 and p["margin_px"] == 8 and p["tone_curve"] == "linear"
    assert estimator_from_spec("maq").name == "maq"
    assert estimator_from_spec("blur-length:flicker_hz=100/120").params()["flicker_hz"] == [100.0, 120.0]


def test_a_malformed_or_unknown_spec_is_refused():
    with pytest.raises(ValueError, match="'flicker_hz' is not key=value"):
        estimator_from_spec("blur-length:flicker_hz")
    with pytest.raises(EstimatorError, match="unknown estimator 'blur-lenght'"):
        estimator_from_spec("blur-lenght")
    with pytest.raises(EstimatorError, match="has no parameter 'flicker'; it takes tone_curve, gamma"):
        estimator_from_spec("blur-length:flicker=0")
