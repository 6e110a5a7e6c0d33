"""--estimator in analyze, batch, calibrate and estimate; the model refuses another estimator's values."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from blurmeter.calibration import CalibrationModel, EstimatorMismatchError, fit_inverse
from blurmeter.cli import main
from blurmeter.estimators import get_estimator, estimator_names
from blurmeter.imageio import read_image
from blurmeter.sim import write_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("est") / "ds"
    write_dataset(root, [0.0, 0.2, 0.4, 0.6, 0.8], 2, seed=7)
    return root


@pytest.fixture(scope="module")
def batch_all(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("all")
    assert main(["batch", str(dataset), "--out", str(out), "--workers", "2", "--estimator", "all",
                 "--quiet"]) in (0, 1)
    return out


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_model_records_the_estimator_and_refuses_another_ones_values():
    v = np.repeat([0.0, 0.3, 0.6, 0.9], 2)
    x = np.repeat([0.0, 21.0, 42.0, 63.0], 2) + np.tile([-0.3, 0.3], 4)
    est = {"name": "blur-length", "unit": "px", "revision": 2, "params": {"tone_curve": "srgb"}}
    model = CalibrationModel.from_fit(fit_inverse(v, x, 1), {"preset": "reference", "options": {}}, estimator=est)
    again = CalibrationModel.from_dict(model.to_dict())
    assert again.estimator == est
    assert again.estimate(42.0, estimator="blur-length").velocity_mps == pytest.approx(0.6, abs=1e-9)
    with pytest.raises(EstimatorMismatchError, match="calibrated on 'blur-length' values, not 'maq'"):
        again.estimate(42.0, estimator="maq")
    with pytest.raises(EstimatorMismatchError):
        again.estimate_many([1.0, 2.0], estimator="cepstrum")
    legacy = model.to_dict()
    del legacy["estimator"]
    assert CalibrationModel.from_dict(legacy).estimator["name"] == "maq"      # files from before estimators


def test_batch_with_one_estimator_writes_its_values(dataset, tmp_path, capsys):
    out = tmp_path / "bl"
    assert main(["batch", str(dataset), "--out", str(out), "--workers", "1", "--estimator", "blur-length",
                 "--json", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["estimator"]["name"] == "blur-length" and summary["estimator"]["unit"] == "px"
    rows = _rows(out / "results.csv")
    assert {r["estimator"] for r in rows} == {"blur-length"} and all(r["maq"] == "" for r in rows)
    first = rows[0]
    direct = get_estimator("blur-length").measure(read_image(first["path"])).value
    assert float(first["value"]) == pytest.approx(direct, abs=1e-9)
    level = next(lv for lv in summary["levels"] if lv["velocity"] == 0.4)
    mean = np.mean([float(r["value"]) for r in rows if float(r["velocity"]) == 0.4])
    assert level["maq_mean"] == pytest.approx(mean)
    assert summary["calibration"]["full"]["cv_rmse"] < 0.02


def test_batch_all_writes_one_results_file_per_estimator_and_one_summary(batch_all):
    summary = json.loads((batch_all / "summary.json").read_text())
    assert list(summary["estimators"]) == estimator_names()
    assert summary["estimator"]["name"] == "maq" and summary["levels"] == summary["estimators"]["maq"]["levels"]
    for name in estimator_names():
        rows = _rows(batch_all / f"results-{name}.csv")
        assert len(rows) == 10 and {r["estimator"] for r in rows} == {name}
    maq_rows = _rows(batch_all / "results-maq.csv")
    assert all(r["value"] == r["maq"] for r in maq_rows)
    lap = _rows(batch_all / "results-laplacian.csv")
    sharp, blurred = (np.mean([float(r["value"]) for r in lap if float(r["velocity"]) == v]) for v in (0.0, 0.8))
    assert sharp > blurred                  # a sharpness score falls with blur


def test_calibrate_and_estimate_with_a_blur_length_model(dataset, batch_all, tmp_path, capsys):
    results = batch_all / "results-blur-length.csv"
    model_path = tmp_path / "bl.json"
    assert main(["calibrate", str(results), "--out", str(model_path), "--full-range", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["model"]["estimator"]["name"] == "blur-length"
    # The revision and params recorded for results-blur-length.csv under summary.json's estimators.
    recorded = json.loads((batch_all / "summary.json").read_text())["estimators"]["blur-length"]["estimator"]
    assert doc["model"]["estimator"] == recorded and recorded["revision"] == 8
    assert main(["calibrate", str(results), "--out", str(tmp_path / "x.json"), "--estimator", "maq"]) == 2
    assert "holds blur-length values, not maq values" in capsys.readouterr().err

    image = sorted((dataset / "0.6").glob("*.jpg"))[0]
    assert main(["estimate", str(image), "--model", str(model_path), "--json", "-q"]) == 0
    e = json.loads(capsys.readouterr().out)["estimates"][0]
    assert e["estimator"] == "blur-length" and e["unit"] == "px" and e["measurable"]
    assert e["velocity_mps"] == pytest.approx(0.6, abs=0.03)
    assert math.isnan(e["maq_px"] if e["maq_px"] is not None else math.nan)
    assert main(["estimate", str(image), "--model", str(model_path), "--estimator", "maq", "-q"]) == 2
    assert "not 'maq' values" in capsys.readouterr().err


def test_analyze_adds_the_chosen_estimators(dataset, capsys):
    image = sorted((dataset / "0.4").glob("*.jpg"))[0]
    assert main(["analyze", str(image), "--estimator", "blur-length", "--json"]) == 0
    entry = json.loads(capsys.readouterr().out)["images"][0]
    assert set(entry["estimates"]) == {"blur-length"} and entry["maq_px"] is not None
    direct = get_estimator("blur-length").measure(read_image(image)).value
    assert entry["estimates"]["blur-length"]["value"] == pytest.approx(direct)
    assert main(["analyze", str(image), "--estimator", "sharpness"]) == 2


def test_calibrate_tables_name_the_estimator_not_maq(batch_all, tmp_path, capsys):
    results = batch_all / "results-blur-length.csv"
    assert main(["calibrate", str(results), "--out", str(tmp_path / "bl.json"), "--full-range"]) == 0
    out = capsys.readouterr().out
    assert "blur-length mean [px]" in out and "blur-length sd [px]" in out
    assert "c1*blur-length" in out and "calibrated blur-length span" in out
    assert "MAQ span" not in out and "MAQ mean" not in out and "without a valid MAQ" not in out
    # A maq model keeps the paper's wording.
    assert main(["calibrate", str(batch_all / "results-maq.csv"), "--out", str(tmp_path / "m.json")]) == 0
    out = capsys.readouterr().out
    assert "MAQ mean [px]" in out and "calibrated MAQ span" in out
