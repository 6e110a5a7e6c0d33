"""`blurmeter calibrate` end to end, from a hand-written results.csv and pipeline.json."""

import json
import math

import numpy as np
import pytest

import blurmeter.cli as cli
from blurmeter.calibration import CalibrationModel

HEADER = "path,velocity,maq,valid_mape,valid_rope,valid_maq,error"
OPTIONS = {"preset": "reference", "crop_center": "rig", "crop_size": 401, "theta": 60.0,
           "rope_rule": "script"}


@pytest.fixture
def main():
    return cli.main


def resolve_options():
    from blurmeter.pipeline import resolve_options

    return resolve_options


def level_maq(v):
    return 3.0 + 60.0 * v - 10.0 * v * v


@pytest.fixture
def batch_dir(tmp_path):
    rows = [HEADER]
    for k in range(11):
        v = k / 10
        for i, off in enumerate((-1.5, 0.0, 1.5)):
            rows.append(f"imgs/{v:.1f}/{i}.jpg,{v},{level_maq(v) + off!r},0.8,0.97,0.12,")
    rows.append("imgs/0.3/bad.jpg,0.3,,,,,truncated JPEG: premature end of data")
    rows.append("imgs/0.5/none.jpg,0.5,,0.8,0.9,0.0,")
    (tmp_path / "results.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "pipeline.json").write_text(json.dumps({"preset": "reference", "options": OPTIONS}))
    return tmp_path


def test_table_and_model_file(main, batch_dir, capsys):
    out = batch_dir / "model.json"
    assert main(["calibrate", str(batch_dir / "results.csv"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "35 rows, 34 used, 33 in the fit (1 with errors skipped" in text
    assert "1 without a valid MAQ, 0 not measurable" in text
    assert "v <= 0.70" in text and "full range" in text
    # The level with the NaN-MAQ row shows 3 valid of 4 images.
    line = next(l for l in text.splitlines() if l.strip().startswith("0.500"))
    assert line.split()[1:3] == ["3", "4"]
    model = CalibrationModel.load(out)
    assert model.pipeline["preset"] == "reference"
    assert model.pipeline["options"]["theta"] == 60.0
    assert model.pipeline["crop"] == {"crop_center": "rig", "crop_size": 401}
    assert model.velocity_range_mps == (0.0, pytest.approx(0.7))
    assert model.maq_range_px == (pytest.approx(3.0), pytest.approx(level_maq(0.7)))
    # The restricted quadratic through smooth data predicts the training levels.
    v = model.predict([level_maq(0.2), level_maq(0.6)])
    np.testing.assert_allclose(v, [0.2, 0.6], atol=0.01)
    assert len(model.to_dict()["training"]["levels"]) == 8


def test_full_range_and_json(main, batch_dir, capsys):
    out = batch_dir / "full.json"
    code = main(["calibrate", str(batch_dir / "results.csv"), "--out", str(out), "--full-range",
                 "--degree", "3", "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "calibration" and doc["fit_subset"] == "full"
    assert doc["skipped"] == {"error": 1, "no_velocity": 0, "no_maq": 1, "not_measurable": 0}
    full = doc["calibration"]["full"]
    assert {"max_velocity", "degree", "coefficients", "r2", "rmse", "mae", "cv_mae", "max_error",
            "p95_error"} <= set(full)
    assert full["degree"] == 3 and len(full["coefficients"]) == 4 and full["max_velocity"] is None
    assert doc["calibration"]["restricted"]["max_velocity"] == 0.7
    assert doc["model"]["model"]["velocity_range_mps"] == [0.0, 1.0]
    assert CalibrationModel.load(out).coefficients.tolist() == full["coefficients"]


def test_missing_pipeline_json_requires_preset(main, batch_dir, capsys):
    (batch_dir / "pipeline.json").unlink()
    code = main(["calibrate", str(batch_dir / "results.csv"), "--out", str(batch_dir / "m.json")])
    assert code == 2
    err = capsys.readouterr().err
    assert "pipeline.json" in err and "--preset" in err
    assert not (batch_dir / "m.json").exists()


def test_missing_pipeline_json_with_preset(main, batch_dir, capsys):
    resolve_options()
    (batch_dir / "pipeline.json").unlink()
    out = batch_dir / "m.json"
    code = main(["calibrate", str(batch_dir / "results.csv"), "--out", str(out),
                 "--preset", "reference", "-o", "theta=30"])
    assert code == 0, capsys.readouterr().err
    model = CalibrationModel.load(out)
    assert model.pipeline["preset"] == "reference" and model.pipeline["options"]["theta"] == 30


def test_conflicting_option_with_pipeline_json_is_refused(main, batch_dir, capsys):
    opts = resolve_options()("reference")
    (batch_dir / "pipeline.json").write_text(json.dumps({"preset": "reference", "options": opts.to_dict()}))
    code = main(["calibrate", str(batch_dir / "results.csv"), "--out", str(batch_dir / "m.json"),
                 "-o", "theta=30"])
    assert code == 2
    err = capsys.readouterr().err
    assert "options.theta" in err and "60" in err and "30" in err


def test_missing_results_file(main, tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "m.json")]) == 2
    assert "nope.csv" in capsys.readouterr().err


def test_results_missing_column_is_named(main, batch_dir, capsys):
    (batch_dir / "results.csv").write_text("path,velocity\na.jpg,0.1\n")
    assert main(["calibrate", str(batch_dir / "results.csv"), "--out", str(batch_dir / "m.json")]) == 2
    assert "maq" in capsys.readouterr().err


def test_single_level_cannot_be_calibrated(main, batch_dir, capsys):
    (batch_dir / "results.csv").write_text(HEADER + "\na.jpg,0.3,10,,,0.1,\nb.jpg,0.3,12,,,0.1,\n")
    assert main(["calibrate", str(batch_dir / "results.csv"), "--out", str(batch_dir / "m.json")]) == 2
    err = capsys.readouterr().err
    assert "cannot calibrate" in err and "1 velocity level" in err


def test_restricted_range_too_small_suggests_full_range(main, batch_dir, capsys):
    rows = [HEADER] + [f"{v}.jpg,{v},{level_maq(v)},,,0.1," for v in (0.1, 0.8, 0.9, 1.0)]
    (batch_dir / "results.csv").write_text("\n".join(rows) + "\n")
    path = str(batch_dir / "results.csv")
    assert main(["calibrate", path, "--out", str(batch_dir / "m.json")]) == 2
    assert "--full-range" in capsys.readouterr().err
    assert main(["calibrate", path, "--out", str(batch_dir / "m.json"), "--full-range"]) == 0
    assert math.isclose(CalibrationModel.load(batch_dir / "m.json").velocity_range_mps[1], 1.0)


def test_bad_degree(main, batch_dir, capsys):
    assert main(["calibrate", str(batch_dir / "results.csv"), "--out", str(batch_dir / "m.json"),
                 "--degree", "0"]) == 2
    assert "--degree" in capsys.readouterr().err


def test_full_range_failure_does_not_suggest_full_range(main, batch_dir, capsys):
    rows = [HEADER] + [f"{v}_{k}.jpg,{v},{level_maq(v) + k},,,0.3," for v in (0.1, 0.2) for k in (0, 1)]
    (batch_dir / "results.csv").write_text("\n".join(rows) + "\n")
    assert main(["calibrate", str(batch_dir / "results.csv"), "--out", str(batch_dir / "m.json")]) == 2
    err = capsys.readouterr().err
    assert "the full range has 2 velocity level(s)" in err and "--full-range" not in err
    assert "lower --degree" in err


def test_restricted_failure_names_the_range_and_the_fix(main, batch_dir, capsys):
    rows = [HEADER] + [f"{v}_{k}.jpg,{v},{level_maq(v) + k},,,0.3," for v in (0.0, 0.5, 1.0) for k in (0, 1)]
    (batch_dir / "results.csv").write_text("\n".join(rows) + "\n")
    path = str(batch_dir / "results.csv")
    assert main(["calibrate", path, "--out", str(batch_dir / "m.json")]) == 2
    err = capsys.readouterr().err
    assert "cannot calibrate the restricted range: v <= 0.7 m/s has 2 velocity level(s)" in err
    assert "add --full-range" in err
    assert main(["calibrate", path, "--out", str(batch_dir / "m.json"), "--full-range"]) == 0
    assert "restricted range not fitted: v <= 0.7 m/s has 2" in capsys.readouterr().out


def test_exactly_determined_fit_warns_and_prints_no_sigma(main, batch_dir, capsys):
    rows = [HEADER] + [f"{v}.jpg,{v},{level_maq(v)},,,0.3," for v in (0.0, 0.3, 0.6)]
    (batch_dir / "results.csv").write_text("\n".join(rows) + "\n")
    assert main(["calibrate", str(batch_dir / "results.csv"), "--out", str(batch_dir / "m.json")]) == 0
    captured = capsys.readouterr()
    assert "no 1-sigma (no residual degrees of freedom)" in captured.out
    assert "1-sigma 0.0000" not in captured.out
    assert "warning: the fit is exactly determined (3 levels for degree 2)" in captured.err


def test_marker_offsets_are_judged_and_recorded_in_the_model(main, batch_dir, capsys):
    """A results.csv with marker_offset_px: an image far off the batch's offset trend is left
    out, and the model keeps the fitted images' offsets (estimate's reference)."""
    rows = [HEADER + ",reason,marker_contrast,measurable,marker_offset_px"]
    for k in range(11):
        v = k / 10
        for i, off in enumerate((-1.5, 0.0, 1.5)):
            # The trailing end moves ~19 px from 0 to 1 m/s on the fixed crop: not an outlier.
            offset = 19.0 * v + (-1.0, 0.0, 1.0)[i]
            if (k, i) == (5, 1):
                offset += 40.0  # this one frame sits 40 px off
            rows.append(f"imgs/{v:.1f}/{i}.jpg,{v},{level_maq(v) + off!r},0.8,0.97,0.12,,,150,,"
                        f"{offset!r}")
    (batch_dir / "results.csv").write_text("\n".join(rows) + "\n")
    out = batch_dir / "model.json"
    assert main(["calibrate", str(batch_dir / "results.csv"), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "33 rows, 33 used, 32 in the fit" in captured.out and "1 not measurable" in captured.out
    import re

    found = re.search(r"imgs/0\.5/1\.jpg: left out of the fit: not measurable: marker offset 49\.5 px "
                      r"is ([\d.]+) px from where the batch's images at 0\.5 m/s had it "
                      r"\(([\d.]+) to ([\d.]+) px\), tolerance 6 px", captured.err)
    assert found, captured.err
    # Their trend says ~9.5 px at 0.5 m/s (a robust line, so the 49.5 does not pull it), give or
    # take the ±1 px the images scatter by.
    lo, hi = float(found.group(2)), float(found.group(3))
    assert lo == pytest.approx(8.5, abs=1.0) and hi == pytest.approx(10.5, abs=1.0)
    assert float(found.group(1)) == pytest.approx(49.5 - hi, abs=0.051)
    assert captured.err.count("left out of the fit") == 1
    rec = CalibrationModel.load(out).training["marker_offset_px"]
    # The fitted levels are 0-0.7 m/s, without the left-out frame.
    assert rec == {"min": -1.0, "median": pytest.approx(np.median(
        [19.0 * k / 10 + d for k in range(8) for d in (-1.0, 0.0, 1.0) if (k, d) != (5, 0.0)])),
        "max": pytest.approx(19.0 * 0.7 + 1.0), "n": 23}
    assert "records none" not in captured.err


def test_results_without_offsets_give_a_model_without_them_and_say_so(main, batch_dir, capsys):
    out = batch_dir / "model.json"
    assert main(["calibrate", str(batch_dir / "results.csv"), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.count("has no marker offsets") == 1 and "re-run 'blurmeter batch'" in err
    model = CalibrationModel.load(out)
    assert "marker_offset_px" not in model.training and model.offset_span() is None
