"""`blurmeter robustness`, `sensitivity` and `report` end to end on a small simulated dataset."""

import base64
import json
import re
from pathlib import Path

import pytest

from blurmeter.cli import main
from blurmeter.sim import write_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sim") / "ds"
    write_dataset(root, [0.0, 0.3, 0.6, 0.9], 2, seed=3)
    return root


@pytest.fixture(scope="module")
def robustness_dir(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rb")
    code = main(["robustness", str(dataset), "--out", str(out), "--ladders", "offset,noise",
                 "--estimators", "maq,blur-length", "--repeats", "1", "--quiet"])
    assert code == 0
    return out


def test_robustness_writes_the_study(robustness_dir):
    doc = json.loads((robustness_dir / "robustness.json").read_text())
    assert doc["kind"] == "robustness" and doc["estimators"] == ["maq", "blur-length"]
    assert len(doc["images"]) == 4                           # one image per level by default
    offset = {s["step"]: s["estimators"] for s in doc["ladders"]["offset"]["steps"]}
    assert set(offset) == {0, -40, -30, -20, -10, 10, 20, 30, 40}
    assert offset[30]["blur-length"]["drift"] < 0.5 < offset[30]["maq"]["drift"]
    noise = doc["ladders"]["noise"]["steps"]
    assert [s["step"] for s in noise][:3] == [0.0, 0.005, 0.01] and len(noise) == 15
    assert noise[-1]["metrics"]["psnr_db"] < noise[1]["metrics"]["psnr_db"]
    assert [r["stage"] for r in doc["stage_statistics"]["pooled"]] == ["mape", "rope", "maq"]
    assert doc["cnr"][0]["before"] == "rgb" and doc["cnr"][0]["after"] == "inverted"


def test_robustness_refuses_bad_arguments(dataset, capsys):
    assert main(["robustness", str(dataset), "--ladders", "wobble", "--quiet"]) == 2
    assert "unknown ladder(s) wobble" in capsys.readouterr().err
    assert main(["robustness", str(dataset), "--estimators", "sharpness", "--quiet"]) == 2
    assert "choose from maq, blur-length" in capsys.readouterr().err
    assert main(["robustness", str(dataset), "--cnr", "rgb", "--quiet"]) == 2


def test_sensitivity_identity_factor_matches_the_baseline(dataset, tmp_path, capsys):
    code = main(["sensitivity", str(dataset), "--out", str(tmp_path), "--factors", "1", "--pairs", "none",
                 "--json", "--quiet"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    base, *rest = doc["variants"]
    assert base["label"] == "baseline" and len(rest) == 6
    assert all(r["valid"] == base["valid"] and r["calibration_rmse_mps"] == base["calibration_rmse_mps"]
               for r in rest)
    assert (tmp_path / "sensitivity.json").exists()
    assert main(["sensitivity", str(dataset), "--pairs", "alpha:alpha", "--quiet"]) == 2


def test_report_is_self_contained_with_every_figure(dataset, robustness_dir, tmp_path, capsys):
    batch = tmp_path / "batch"
    assert main(["batch", str(dataset), "--out", str(batch), "--workers", "1", "--quiet"]) == 0
    (batch / "robustness.json").write_bytes((robustness_dir / "robustness.json").read_bytes())
    assert main(["sensitivity", str(dataset), "--out", str(batch), "--factors", "0.5", "--pairs", "none",
                 "--quiet"]) == 0
    capsys.readouterr()
    assert main(["report", str(batch), "--quiet", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    page = Path(doc["report"]).read_text()
    assert set(doc["inputs"]) == {"batch", "robustness", "sensitivity"}
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    # batch: curves, detection rates, LOIO errors, 3 overlays; robustness: 2 ladders + noise validity;
    # sensitivity: one figure.
    assert len(images) >= 10
    assert all(base64.b64decode(b)[:8] == b"\x89PNG\r\n\x1a\n" for b in images)
    assert "<script" not in page and not re.search(r'(src|href)="(http|//)', page)
    assert "Stage statistics" in page and "CNR quality loss" in page
    assert "<td>tau x0.5</td>" in page and "<td>theta x0.5</td>" in page


def test_report_of_an_empty_folder_says_what_it_expects(tmp_path, capsys):
    assert main(["report", str(tmp_path), "--quiet"]) == 2
    assert "nothing to report" in capsys.readouterr().err


def test_report_of_an_accuracy_study_and_a_batch_of_every_estimator(dataset, tmp_path, capsys):
    from blurmeter.evaluation.report_data import write_accuracy

    out = tmp_path / "all"
    assert main(["batch", str(dataset), "--out", str(out), "--workers", "1", "--estimator", "all",
                 "--quiet"]) in (0, 1)
    rows = [{"setting": s, "seed": seed, "estimator": e, "cv_rmse_mps": x}
            for s, seed, e, x in (("default", 1, "blur-length", 0.0068), ("default", 2, "blur-length", 0.0071),
                                  ("harsh", 1, "blur-length", 0.0095), ("harsh", 2, "blur-length", 0.0079),
                                  ("default", 1, "maq", 0.04), ("default", 2, "maq", 0.05),
                                  ("harsh", 1, "maq", 0.045), ("harsh", 2, "maq", 0.047))]
    write_accuracy(out / "accuracy.json", rows, target_mps=0.008, per_level=10)
    capsys.readouterr()
    assert main(["report", str(out), "--quiet", "--json"]) == 0
    page = Path(json.loads(capsys.readouterr().out)["report"]).read_text()
    # The accuracy table: seeds as columns, the worst seed decides the verdict.
    default_row = re.search(r"<tr><td>default:[^<]*</td><td>0.0068</td><td>0.0071</td><td>meets</td></tr>", page)
    harsh_row = re.search(r"<tr><td>harsh:[^<]*</td><td>0.0095</td><td>0.0079</td><td><b>misses</b></td></tr>", page)
    assert default_row and harsh_row
    assert "Estimator comparison on this batch" in page
    for name in ("maq", "blur-length", "cepstrum", "laplacian", "blur-effect"):
        assert f"Batch: {name}" in page


def test_robustness_without_ladders_gives_the_stage_statistics_of_every_image(dataset, tmp_path, capsys):
    assert main(["robustness", str(dataset), "--out", str(tmp_path), "--ladders", "none", "--per-level", "2",
                 "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ladders"] == {} and len(doc["images"]) == 8
    levels = doc["stage_statistics"]["levels"]
    assert [lv["velocity_mps"] for lv in levels] == [0.0, 0.3, 0.6, 0.9]
    assert all(st["n_images"] == 2 for lv in levels for st in lv["stages"])
