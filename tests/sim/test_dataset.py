import csv

import cv2
import numpy as np
import pytest

from blurmeter.sim import (MANIFEST_COLUMNS, SimulationError, SceneConfig, check_output_dir, image_seed,
                           level_folder_names, parse_levels, read_manifest, write_dataset)

# Rendering cost is per frame, so the dataset tests keep frames few.
FAST = SceneConfig(lcd=False)


def test_parse_range_is_exact_and_inclusive():
    levels = parse_levels("0:1:0.1")
    assert levels == [round(0.1 * i, 1) for i in range(11)]
    assert levels[3] == 0.3  # not 0.30000000000000004
    assert parse_levels("0.2:0.5:0.1") == [0.2, 0.3, 0.4, 0.5]
    assert parse_levels("0:0.95:0.1")[-1] == 0.9
    assert parse_levels(" 0:0.5:0.25 ") == [0.0, 0.25, 0.5]


def test_parse_lists_and_single_values():
    assert parse_levels("0,0.5,1") == [0.0, 0.5, 1.0]
    assert parse_levels("0.3") == [0.3]
    assert parse_levels("1, 0.2") == [1.0, 0.2]


@pytest.mark.parametrize("spec, fragment", [
    ("", "empty"),
    ("1:0:0.1", "below start"),
    ("0:1:0", "step must be > 0"),
    ("0:1:-0.1", "step must be > 0"),
    ("0:1", "start:stop:step"),
    ("a:b:c", "not a number"),
    ("0,x", "not a number"),
    ("-0.1,0.5", ">= 0"),
    ("0.5,0.50", "duplicate"),
    ("0:100000:1", "at most"),
    ("nan", "finite"),
])
def test_parse_rejects_bad_specs(spec, fragment):
    with pytest.raises(SimulationError, match=fragment):
        parse_levels(spec)


def test_folder_names_use_the_decimals_the_step_needs():
    assert level_folder_names([0.0, 0.1, 1.0]) == ["0.0", "0.1", "1.0"]
    assert level_folder_names([0.0, 0.25, 0.5]) == ["0.00", "0.25", "0.50"]
    assert level_folder_names([1, 2]) == ["1.0", "2.0"]
    assert level_folder_names([0.005, 0.01]) == ["0.005", "0.010"]


def test_image_seeds_depend_on_all_three_indices():
    seeds = {image_seed(s, li, n) for s in (0, 1) for li in (0, 1) for n in (1, 2)}
    assert len(seeds) == 8
    assert image_seed(3, 2, 5) == image_seed(3, 2, 5)


def _files(root):
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


def test_layout_and_manifest(tmp_path):
    calls = []
    out = tmp_path / "ds"
    manifest = write_dataset(out, [0.0, 0.5, 1.0], 2, seed=4, scene=FAST, progress=lambda: calls.append(1))
    assert manifest == out / "manifest.csv"
    assert len(calls) == 6
    images = [f for f in _files(out) if f.endswith(".jpg")]
    assert images == ["0.0/1.jpg", "0.0/2.jpg", "0.5/1.jpg", "0.5/2.jpg", "1.0/1.jpg", "1.0/2.jpg"]
    # Nothing half-written is left behind.
    assert not [f for f in _files(out) if ".tmp" in f]

    with open(manifest, newline="") as fh:
        reader = csv.reader(fh)
        assert tuple(next(reader)) == MANIFEST_COLUMNS
    rows = read_manifest(manifest)
    assert [r["path"] for r in rows] == images
    for r in rows:
        level_index = ["0.0", "0.5", "1.0"].index(r["velocity"])
        n = int(r["path"].split("/")[1].split(".")[0])
        assert r["path"].startswith(r["velocity"] + "/")
        assert int(r["seed"]) == image_seed(4, level_index, n)
        v, va, blur = float(r["velocity"]), float(r["velocity_actual"]), float(r["blur_px"])
        assert abs(va - v) <= 0.01 + 1e-9
        assert blur == pytest.approx(va * FAST.exposure_s * FAST.px_per_m, abs=1e-3)
        if v == 0.0:
            assert va == 0.0 and blur == 0.0
    img = cv2.imread(str(out / "0.5" / "1.jpg"), cv2.IMREAD_COLOR)
    assert img.shape == (1600, 900, 3)
    # The image is the frame its manifest seed renders.
    from blurmeter.sim import render_frame
    frame = render_frame(0.5, seed=int(rows[2]["seed"]), scene=FAST)
    assert np.abs(img[:, :, ::-1].astype(int) - frame.image).mean() < 2.0


def test_output_does_not_depend_on_workers(tmp_path):
    write_dataset(tmp_path / "a", [0.2, 0.8], 2, seed=9, scene=FAST, workers=1)
    write_dataset(tmp_path / "b", [0.2, 0.8], 2, seed=9, scene=FAST, workers=2)
    files = _files(tmp_path / "a")
    assert files == _files(tmp_path / "b")
    for f in files:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_refuses_a_foreign_directory_and_changes_nothing(tmp_path):
    (tmp_path / "notes.txt").write_text("precious")
    with pytest.raises(SimulationError, match="not a blurmeter dataset"):
        write_dataset(tmp_path, [0.1], 1, seed=0, scene=FAST)
    assert _files(tmp_path) == ["notes.txt"]
    assert (tmp_path / "notes.txt").read_text() == "precious"
    # A CSV that merely has the name is not enough.
    (tmp_path / "manifest.csv").write_text("a,b\n1,2\n")
    with pytest.raises(SimulationError, match="not a blurmeter dataset"):
        check_output_dir(tmp_path)
    afile = tmp_path / "file"
    afile.write_text("x")
    with pytest.raises(SimulationError, match="not a directory"):
        write_dataset(afile, [0.1], 1, seed=0)


def test_rewrites_an_earlier_dataset_and_drops_its_stale_images(tmp_path):
    out = tmp_path / "ds"
    write_dataset(out, [0.1, 0.3], 2, seed=1, scene=FAST)
    (out / "README.txt").write_text("mine")
    write_dataset(out, [0.1], 1, seed=2, scene=FAST)
    assert _files(out) == [".blurmeter-dataset", "0.1/1.jpg", "README.txt", "manifest.csv"]
    assert [r["path"] for r in read_manifest(out / "manifest.csv")] == ["0.1/1.jpg"]


def test_interrupted_dataset_is_still_recognised(tmp_path):
    out = tmp_path / "ds"
    write_dataset(out, [0.1], 1, seed=1, scene=FAST)
    (out / "manifest.csv").unlink()  # as if the run died before writing it
    assert check_output_dir(out) == []
    write_dataset(out, [0.1], 1, seed=1, scene=FAST)
    assert (out / "manifest.csv").is_file()


@pytest.mark.parametrize("kwargs, fragment", [
    ({"levels": [0.1], "per_level": 0}, "per_level"),
    ({"levels": [0.1], "per_level": 1, "workers": 0}, "workers"),
    ({"levels": [0.1], "per_level": 1, "quality": 0}, "quality"),
    ({"levels": [0.1], "per_level": 1, "seed": -1}, "seed"),
    ({"levels": [-0.2], "per_level": 1}, ">= 0"),
    ({"levels": [0.1, 0.1], "per_level": 1}, "duplicate"),
    ({"levels": [], "per_level": 1}, "no speed levels"),
    ({"levels": ["fast"], "per_level": 1}, "numbers"),
])
def test_bad_arguments_are_rejected_before_writing(tmp_path, kwargs, fragment):
    kwargs.setdefault("seed", 0)
    out = tmp_path / "ds"
    with pytest.raises(SimulationError, match=fragment):
        write_dataset(out, **kwargs)
    assert not out.exists()


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failed_write_leaves_no_partial_files(tmp_path, monkeypatch, workers):
    import blurmeter.sim.dataset as ds

    real_replace = ds.os.replace

    def flaky_replace(src, dst):
        if str(dst).endswith("0.2/2.jpg"):
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(ds.os, "replace", flaky_replace)
    out = tmp_path / "ds"
    with pytest.raises(OSError, match="No space"):
        write_dataset(out, [0.1, 0.2], 3, seed=1, scene=FAST, workers=workers)
    files = _files(out)
    assert not [f for f in files if ".tmp" in f]   # the temp file of the failed image is gone
    assert "manifest.csv" not in files             # no manifest claims images that are missing
    monkeypatch.setattr(ds.os, "replace", real_replace)
    write_dataset(out, [0.1, 0.2], 3, seed=1, scene=FAST, workers=workers)
    assert len(read_manifest(out / "manifest.csv")) == 6
