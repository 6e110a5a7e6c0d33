"""--estimator NAME[:key=value,...]: the parameters travel from batch (and its workers) through
calibrate into the model, estimate measures with them, and a differing spec or another estimator
revision is refused."""

import csv
import json
from pathlib import Path

import pytest

from blurmeter.calibration import CalibrationModel, EstimatorRevisionError
from blurmeter.cli import main
from blurmeter.estimators import estimator_from_spec
from blurmeter.imageio import read_image
from blurmeter.sim import DEFAULT_SCENE, write_dataset

#: A lab whose camera exposes 1/50 s under 10 % light flicker at 120 Hz: 2.4 periods per exposure.
#: blur-length's default 1/60 s fits 1.67 or 2.0 (100 or 120 Hz); exposure_s=0.02 fits 2.0 or 2.4.
SCENE = DEFAULT_SCENE.replace(flicker_depth=0.10, flicker_hz=120.0, exposure_s=0.02)
SPEC = "blur-length:exposure_s=0.02"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("spec") / "ds"
    write_dataset(root, [0.0, 0.3, 0.6, 0.9], 1, seed=11, scene=SCENE)
    return root


@pytest.fixture(scope="module")
def batch(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("batch") / "out"
    # Two workers: the parameters must reach the worker processes, not only this one.
    assert main(["batch", str(dataset), "--out", str(out), "--workers", "2", "--estimator", SPEC,
                 "--degree", "1", "--quiet", "--no-figure"]) == 0
    return out


@pytest.fixture(scope="module")
def model(batch, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("model") / "bl.json"
    assert main(["calibrate", str(batch / "results.csv"), "--out", str(path), "--degree", "1",
                 "--full-range"]) == 0
    return path


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_batch_workers_measure_with_the_spec_and_summary_records_it(batch):
    summary = json.loads((batch / "summary.json").read_text())
    est = summary["estimator"]
    assert est["name"] == "blur-length" and est["revision"] == 8
    assert est["params"]["exposure_s"] == 0.02 and est["params"]["flicker_hz"] == [100.0, 120.0]
    with_spec, default = estimator_from_spec(SPEC), estimator_from_spec("blur-length")
    for row in _rows(batch / "results.csv"):
        if float(row["velocity"]) == 0.0:
            continue
        image = read_image(row["path"])
        value = float(row["value"])
        assert value == pytest.approx(with_spec.measure(image).value, abs=1e-9)
        # The default 1/60 s fits another flicker pattern: a different length.
        assert abs(value - default.measure(image).value) > 0.02


def test_calibrate_records_the_measured_params_and_refuses_other_ones(batch, model, tmp_path, capsys):
    doc = json.loads(model.read_text())
    assert doc["estimator"]["revision"] == 8 and doc["estimator"]["params"]["exposure_s"] == 0.02
    # Restating the recorded parameters is fine; the model is the same.
    again = tmp_path / "again.json"
    assert main(["calibrate", str(batch / "results.csv"), "--out", str(again), "--degree", "1",
                 "--full-range", "--estimator", SPEC + ",flicker_hz=100/120"]) == 0
    assert json.loads(again.read_text())["estimator"] == doc["estimator"]
    capsys.readouterr()
    bad = tmp_path / "bad.json"
    assert main(["calibrate", str(batch / "results.csv"), "--out", str(bad), "--degree", "1",
                 "--full-range", "--estimator", "blur-length:exposure_s=0.01"]) == 2
    err = capsys.readouterr().err
    assert "blur-length parameters given differ from those its values were measured with" in err
    assert "exposure_s: recorded 0.02, given 0.01" in err and "Traceback" not in err
    assert not bad.exists()
    assert main(["calibrate", str(batch / "results.csv"), "--out", str(bad), "--estimator",
                 "blur-length:exposure=0.01"]) == 2
    assert "has no parameter 'exposure'" in capsys.readouterr().err


def test_calibrate_without_a_record_needs_the_params_stated(batch, tmp_path, capsys):
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "results.csv").write_bytes((batch / "results.csv").read_bytes())
    (alone / "pipeline.json").write_bytes((batch / "pipeline.json").read_bytes())
    out = tmp_path / "m.json"
    assert main(["calibrate", str(alone / "results.csv"), "--out", str(out), "--degree", "1",
                 "--full-range"]) == 2
    assert "no summary.json beside" in capsys.readouterr().err
    assert main(["calibrate", str(alone / "results.csv"), "--out", str(out), "--degree", "1",
                 "--full-range", "--estimator", SPEC, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["model"]["estimator"]["params"]["exposure_s"] == 0.02


def test_calibrate_refuses_values_of_an_older_revision(batch, tmp_path, capsys):
    old = tmp_path / "old"
    old.mkdir()
    for name in ("results.csv", "pipeline.json"):
        (old / name).write_bytes((batch / name).read_bytes())
    summary = json.loads((batch / "summary.json").read_text())
    del summary["estimator"]["revision"]                    # a batch from before revisions
    (old / "summary.json").write_text(json.dumps(summary))
    assert main(["calibrate", str(old / "results.csv"), "--out", str(tmp_path / "m.json"), "--full-range"]) == 2
    err = capsys.readouterr().err
    assert "measured with blur-length revision 1" in err and "is revision 8" in err


def test_estimate_measures_with_the_model_params_and_refuses_a_differing_spec(dataset, model, capsys):
    image = dataset / "0.6" / "1.jpg"
    assert main(["estimate", str(image), "--model", str(model), "--json", "-q"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["estimator"]["params"]["exposure_s"] == 0.02
    e = doc["estimates"][0]
    assert e["value"] == pytest.approx(estimator_from_spec(SPEC).measure(read_image(image)).value, abs=1e-9)
    assert e["velocity_mps"] == pytest.approx(0.6, abs=0.03)
    assert main(["estimate", str(image), "--model", str(model), "--estimator", SPEC, "-q"]) == 0
    capsys.readouterr()
    assert main(["estimate", str(image), "--model", str(model), "-q",
                 "--estimator", "blur-length:exposure_s=0.01,flicker_hz=120"]) == 2
    err = capsys.readouterr().err
    assert "the blur-length parameters differ from the ones the model's values were measured with" in err
    assert "exposure_s: model 0.02, given 0.01" in err and "flicker_hz: model [100.0, 120.0], given 120.0" in err
    assert main(["estimate", str(image), "--model", str(model), "-q", "--estimator", "blur-length:"]) == 2
    assert "nothing after ':'" in capsys.readouterr().err


def test_a_model_of_blur_length_revision_1_is_refused(dataset, model, tmp_path, capsys):
    doc = json.loads(model.read_text())
    del doc["estimator"]["revision"]                          # made before revisions: revision 1
    old = tmp_path / "old.json"
    old.write_text(json.dumps(doc))
    assert main(["estimate", str(dataset / "0.3" / "1.jpg"), "--model", str(old), "-q"]) == 2
    err = capsys.readouterr().err
    assert "the model was made with blur-length revision 1; this blurmeter's blur-length is revision 8" in err
    assert "re-run 'blurmeter batch' and 'blurmeter calibrate'" in err and "Traceback" not in err
    with pytest.raises(EstimatorRevisionError):
        CalibrationModel.load(old)
    assert CalibrationModel.load(old, check_revision=False).estimator["revision"] == 1


def test_a_maq_model_without_a_revision_still_works(dataset, tmp_path, capsys):
    out = tmp_path / "maq"
    assert main(["batch", str(dataset), "--out", str(out), "--workers", "1", "--degree", "1", "--quiet",
                 "--no-figure"]) == 0
    path = tmp_path / "maq.json"
    assert main(["calibrate", str(out / "results.csv"), "--out", str(path), "--degree", "1",
                 "--full-range"]) == 0
    doc = json.loads(path.read_text())
    assert doc["estimator"]["revision"] == 1
    del doc["estimator"]["revision"]
    path.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["estimate", str(dataset / "0.6" / "1.jpg"), "--model", str(path), "--json", "-q"]) == 0
    e = json.loads(capsys.readouterr().out)["estimates"][0]
    assert e["estimator"] == "maq" and e["velocity_mps"] == pytest.approx(0.6, abs=0.1)
    legacy = dict(doc)
    del legacy["estimator"]                                   # from before estimators existed
    path.write_text(json.dumps(legacy))
    assert CalibrationModel.load(path).estimator == {"name": "maq", "unit": "px", "revision": 1, "params": {}}


def test_analyze_measures_with_the_spec_and_bad_specs_are_one_line_errors(dataset, capsys):
    image = dataset / "0.9" / "1.jpg"
    assert main(["analyze", str(image), "--estimator", SPEC, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["estimators"]["blur-length"]["params"]["exposure_s"] == 0.02
    assert doc["images"][0]["estimates"]["blur-length"]["value"] == pytest.approx(
        estimator_from_spec(SPEC).measure(read_image(image)).value, abs=1e-9)
    assert main(["analyze", str(image), "--estimator", "maq,blur-length"]) == 2
    assert "give one estimator, NAME[:key=value,...], or all" in capsys.readouterr().err
    for command in (["analyze", str(image)], ["batch", str(dataset), "--out", "/nonexistent/never"]):
        assert main(command + ["--estimator", "blur-length:exposure_s=fast"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "exposure_s must be a number >= 0, got 'fast'" in err
