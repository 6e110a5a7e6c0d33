"""The window never shows an impossible speed, for any estimator (issue 15 item 6): its
presenter judges as `blurmeter estimate` does (tests/cli/test_estimate_impossible.py)."""

import pytest

from blurmeter.estimators import ESTIMATORS
from blurmeter.pipeline import resolve_options

from .._impossible_models import CASES, frame_and_values, impossible_model


@pytest.fixture(scope="module")
def frame():
    return frame_and_values()


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_the_window_refuses_an_impossible_speed(name, case, frame):
    from blurmeter.gui.presenters.analysis import measure_image

    image, values = frame
    model = impossible_model(name, values[name], case)
    _result, reading, estimate, note = measure_image(image, resolve_options("reference"), name, model)
    assert reading.measurable and reading.value == pytest.approx(values[name])   # the value is shown
    assert estimate is None                                                       # the speed is not
    assert note.startswith("not measurable: ") and CASES[case] in note, note
