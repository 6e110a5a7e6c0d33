import json

import cv2
import pytest

from blurmeter.cli import main
from blurmeter.sim import read_manifest


def test_dataset_end_to_end(tmp_path, capsys):
    out = tmp_path / "ds"
    rc = main(["simulate", "dataset", str(out), "--levels", "0:0.2:0.1", "--per-level", "2",
               "--seed", "3", "--no-lcd"])
    assert rc == 0
    captured = capsys.readouterr()
    assert "wrote 6 images (3 levels x 2)" in captured.out
    assert str(out / "manifest.csv") in captured.out
    assert "simulate: 6/6" in captured.err  # progress summary on stderr (not a TTY)
    rows = read_manifest(out / "manifest.csv")
    assert [r["velocity"] for r in rows] == ["0.0", "0.0", "0.1", "0.1", "0.2", "0.2"]
    assert cv2.imread(str(out / "0.2" / "2.jpg")).shape == (1600, 900, 3)


def test_dataset_json_summary(tmp_path, capsys):
    out = tmp_path / "ds"
    rc = main(["simulate", "dataset", str(out), "--levels", "0.5", "--per-level", "1", "--seed", "1",
               "--json", "--quiet"])
    assert rc == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["kind"] == "simulate-dataset" and doc["schema"] == 1
    assert doc["images"] == 1 and doc["levels_mps"] == [0.5]
    assert doc["px_per_m"] == pytest.approx(4200.0)
    assert doc["blur_px_per_mps"] == pytest.approx(70.0)
    assert "units" in doc and doc["manifest"].endswith("manifest.csv")
    assert captured.err == ""


def test_dataset_refuses_foreign_folder_before_starting(tmp_path, capsys):
    (tmp_path / "thesis.tex").write_text("x")
    rc = main(["simulate", "dataset", str(tmp_path), "--per-level", "1"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "blurmeter: error: refusing to write into" in err
    assert "simulate:" not in err  # no progress line for work that never started
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis.tex"]


@pytest.mark.parametrize("argv, fragment", [
    (["--levels", "1:0:0.1"], "below start"),
    (["--levels", "0,0"], "duplicate"),
    (["--per-level", "0"], "--per-level"),
    (["--quality", "0"], "--quality"),
])
def test_dataset_bad_arguments(tmp_path, capsys, argv, fragment):
    rc = main(["simulate", "dataset", str(tmp_path / "ds")] + argv)
    assert rc == 2
    assert fragment in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()


def test_frame_jpeg_and_png(tmp_path, capsys):
    jpg = tmp_path / "f.jpg"
    assert main(["simulate", "frame", str(jpg), "--velocity", "0.5", "--seed", "2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "simulate-frame"
    assert abs(doc["velocity_mps"] - 0.5) <= 0.01
    assert doc["blur_px"] == pytest.approx(doc["velocity_mps"] * 70.0)
    assert cv2.imread(str(jpg)).shape == (1600, 900, 3)
    png = tmp_path / "f.png"
    assert main(["simulate", "frame", str(png), "--velocity", "0", "--seed", "2"]) == 0
    assert "blur = 0.00 px" in capsys.readouterr().out
    assert cv2.imread(str(png)).shape == (1600, 900, 3)


@pytest.mark.parametrize("name, extra, fragment", [
    ("f.bmp", ["--velocity", "0.5"], "unsupported image type"),
    ("f.jpg", ["--velocity", "-1"], "--velocity"),
    ("missing/f.jpg", ["--velocity", "0.5"], "does not exist"),
])
def test_frame_errors(tmp_path, capsys, name, extra, fragment):
    rc = main(["simulate", "frame", str(tmp_path / name)] + extra)
    assert rc == 2
    assert fragment in capsys.readouterr().err


def test_trajectory_figure_and_image(tmp_path, capsys):
    fig, img = tmp_path / "fig.png", tmp_path / "img.png"
    rc = main(["simulate", "trajectory", "--out", str(fig), "--image", str(img), "--components", "3",
               "--seed", "1", "--samples", "1500", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "simulate-trajectory" and len(doc["components"]) == 3
    figure = cv2.imread(str(fig))
    assert figure.shape == (2 * 440 + 40, 3 * 520, 3)
    accumulated = cv2.imread(str(img), cv2.IMREAD_GRAYSCALE)
    assert list(accumulated.shape) == doc["image_shape"]
    assert accumulated.min() == 0 and accumulated.max() == 255


def test_trajectory_component_spec_and_errors(tmp_path, capsys):
    fig = tmp_path / "fig.png"
    assert main(["simulate", "trajectory", "--out", str(fig), "--components", "20:1,5:4:1"]) == 0
    assert fig.is_file()
    capsys.readouterr()
    assert main(["simulate", "trajectory", "--out", str(fig), "--components", "20"]) == 0
    assert main(["simulate", "trajectory", "--out", str(tmp_path / "fig.jpg")]) == 2
    assert "use a .png name" in capsys.readouterr().err
    assert main(["simulate", "trajectory", "--out", str(fig), "--components", "a:b"]) == 2
    assert "bad component" in capsys.readouterr().err
    assert main(["simulate", "trajectory", "--out", str(fig), "--sigma", "0"]) == 2


def test_dataset_of_the_varied_rig_draws_a_rig_per_image_and_refuses_fixed_scene_flags(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["simulate", "dataset", str(out), "--levels", "0.5", "--per-level", "2", "--seed", "4",
                 "--scene", "varied", "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["scene"] == "varied" and doc["quality"] is None
    rows = read_manifest(out / "manifest.csv")
    params = [json.loads(r["params"]) for r in rows]
    assert params[0]["card_width_m"] != params[1]["card_width_m"]
    assert all(70 <= int(r["jpeg_quality"]) <= 95 for r in rows)
    assert main(["simulate", "dataset", str(tmp_path / "q"), "--levels", "0.5", "--per-level", "1",
                 "--scene", "varied", "--quality", "81", "--quiet"]) == 0
    assert read_manifest(tmp_path / "q" / "manifest.csv")[0]["jpeg_quality"] == "81"
    capsys.readouterr()
    assert main(["simulate", "frame", str(tmp_path / "f.jpg"), "--velocity", "0.3", "--scene", "varied",
                 "--rod"]) == 2
    assert "--rod cannot be combined with --scene varied" in capsys.readouterr().err
    assert not (tmp_path / "f.jpg").exists()
