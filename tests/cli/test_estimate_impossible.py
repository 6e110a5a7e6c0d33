"""`blurmeter estimate` never gives an impossible speed, for any estimator (issue 15 item 6)."""

import json

import cv2
import pytest

import blurmeter.cli as cli
from blurmeter.estimators import ESTIMATORS

from .._impossible_models import CASES, frame_and_values, impossible_model


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    image, values = frame_and_values()
    path = tmp_path_factory.mktemp("impossible") / "frame.png"
    cv2.imwrite(str(path), image[:, :, ::-1])
    return path, values


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_estimate_refuses_an_impossible_speed(name, case, frame, tmp_path, capsys):
    path, values = frame
    model = impossible_model(name, values[name], case).save(tmp_path / "model.json")
    capsys.readouterr()
    assert cli.main(["estimate", str(path), "--model", str(model), "--json", "-q"]) == 0
    (e,) = json.loads(capsys.readouterr().out)["estimates"]
    assert e["measurable"] is False and e["velocity_mps"] is None and e["uncertainty_mps"] is None
    assert e["reason"].startswith("not measurable: ") and CASES[case] in e["reason"], e["reason"]
    # The table says it in words, never as a number in m/s.
    assert cli.main(["estimate", str(path), "--model", str(model), "-q"]) == 0
    out = capsys.readouterr().out
    assert "not measurable" in out and CASES[case] in out
