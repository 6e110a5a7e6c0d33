import math

import numpy as np
import pytest

from blurmeter import analyze
from blurmeter.estimators import (ESTIMATORS, Estimator, EstimatorError, estimator_names, get_estimator,
                                  register)
from blurmeter.sim import render_frame


def test_builtin_estimators_are_registered_with_units():
    assert estimator_names()[:5] == ["maq", "blur-length", "cepstrum", "laplacian", "blur-effect"]
    units = {name: ESTIMATORS[name].unit for name in estimator_names()}
    assert units == {"maq": "px", "blur-length": "px", "cepstrum": "px", "laplacian": "score",
                     "blur-effect": "score"}
    assert ESTIMATORS["laplacian"].increases_with_blur is False


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(EstimatorError, match="unknown estimator 'sharpness'; choose from maq, blur-length"):
        get_estimator("sharpness")
    with pytest.raises(EstimatorError, match="blur-length"):
        get_estimator("blur-length", wobble=3)


def test_a_plugin_registers_and_a_clash_is_refused():
    class Mean(Estimator):
        name = "test-mean-grey"
        unit = "score"

        def _measure(self, grey):
            return self.result(float(np.mean(grey)))

    try:
        register(Mean)
        r = get_estimator("test-mean-grey").measure(np.full((1600, 900), 40, np.uint8))
        assert r.value == 40.0 and r.measurable and r.unit == "score" and r.estimator == "test-mean-grey"

        class Other(Mean):
            pass

        with pytest.raises(EstimatorError, match="already registered"):
            register(Other)
    finally:
        ESTIMATORS.pop("test-mean-grey", None)


def test_maq_estimator_is_the_pipeline_unchanged():
    img = render_frame(0.4, seed=2).image
    r = get_estimator("maq").measure(img)
    assert r.value == analyze(img).maq and r.unit == "px" and r.measurable
    assert r.details["valid"] == analyze(img).valid


def test_every_estimator_refuses_an_image_the_crop_does_not_fit():
    small = np.full((100, 100, 3), 200, np.uint8)
    for name in estimator_names():
        r = get_estimator(name).measure(small)
        assert not r.measurable and math.isnan(r.value) and r.reason


def test_flat_image_is_not_measurable_by_the_scores():
    flat = np.full((1600, 900), 180, np.uint8)
    for name in ("laplacian", "blur-effect", "blur-length", "cepstrum"):
        r = get_estimator(name).measure(flat)
        assert not r.measurable, name
