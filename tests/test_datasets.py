import math
from pathlib import Path

import pytest

from blurmeter.datasets import DatasetError, load_dataset, velocity_from_name

# Loading never decodes pixels, so a few bytes stand in for an image file.
FAKE_JPEG = b"\xff\xd8\xff\xe0fake\xff\xd9"


def touch(path: Path, data: bytes = FAKE_JPEG) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("stem, expected", [
    ("0.2", 0.2), ("1.0_a", 1.0), ("10", 10.0), ("0.35mps", 0.35), ("1.", 1.0),
])
def test_velocity_from_name_parses_leading_number(stem, expected):
    assert velocity_from_name(stem) == expected


@pytest.mark.parametrize("stem", ["x", "", ".", "0.2.3", "v0.2", "_0.1"])
def test_velocity_from_name_unparsable_is_nan(stem):
    assert math.isnan(velocity_from_name(stem))


def test_speed_folder_layout(tmp_path):
    for v in ("1.0", "0.0", "0.5", "0.10"):
        for name in ("10.jpg", "2.jpg", "1.JPG"):
            touch(tmp_path / v / name)
    touch(tmp_path / "0.5" / "notes.txt", b"not an image")
    ds = load_dataset(tmp_path)
    assert ds.layout == "speed-folders" and ds.root == tmp_path
    assert len(ds) == 12
    assert [it.velocity for it in ds][::3] == [0.0, 0.1, 0.5, 1.0]
    # Natural order inside a level: 1, 2, 10 (not 1, 10, 2).
    assert [it.path.name for it in ds.items[:3]] == ["1.JPG", "2.jpg", "10.jpg"]
    assert [(p.name, "not a supported image file (.txt" in r) for p, r in ds.problems] == [("notes.txt", True)]
    assert ds.velocities == [0.0, 0.1, 0.5, 1.0]


def test_speed_folders_report_stray_images_and_non_velocity_folders(tmp_path):
    touch(tmp_path / "0.2" / "a.jpg")
    touch(tmp_path / "0.4mps" / "a.jpg")
    touch(tmp_path / "stray.jpg")
    touch(tmp_path / "calib" / "b.png")
    ds = load_dataset(tmp_path)
    assert ds.layout == "speed-folders"
    assert [it.velocity for it in ds] == [0.2, 0.4]
    reasons = {p.name: r for p, r in ds.problems}
    assert "outside any velocity folder" in reasons["stray.jpg"]
    assert "not a velocity" in reasons["calib"]


def test_velocity_file_layout_with_unparsable_name(tmp_path):
    for name in ("0.2.jpg", "1.0_a.jpg", "0.0.png", "x.jpg", "0.10.JPEG"):
        touch(tmp_path / name)
    touch(tmp_path / "readme.md", b"text")
    ds = load_dataset(tmp_path)
    assert ds.layout == "velocity-files"
    assert [it.path.name for it in ds] == ["0.0.png", "0.10.JPEG", "0.2.jpg", "1.0_a.jpg", "x.jpg"]
    assert [it.velocity for it in ds][:4] == [0.0, 0.1, 0.2, 1.0]
    assert math.isnan(ds.items[-1].velocity)
    assert [p.name for p, _ in ds.problems] == ["x.jpg", "readme.md"]
    path, reason = ds.problems[0]
    assert path.name == "x.jpg" and "cannot parse a velocity" in reason
    assert "not a supported image file (.md" in ds.problems[1].reason


def test_manifest_layout_resolves_relative_paths_and_keeps_extra(tmp_path):
    touch(tmp_path / "imgs" / "a.jpg")
    touch(tmp_path / "imgs" / "b.jpg")
    absolute = touch(tmp_path / "elsewhere" / "c.png")
    (tmp_path / "manifest.csv").write_text(
        "path,velocity,angle,note\n"
        "imgs/b.jpg,0.5,0,second\n"
        f"{absolute},0.25,90,\n"
        "imgs/a.jpg,0.5,0,first\n")
    ds = load_dataset(tmp_path)
    assert ds.layout == "manifest" and ds.manifest == tmp_path / "manifest.csv"
    assert [(it.path.name, it.velocity) for it in ds] == [("c.png", 0.25), ("a.jpg", 0.5), ("b.jpg", 0.5)]
    assert ds.items[0].path == absolute
    assert ds.items[1].path == tmp_path / "imgs" / "a.jpg"
    assert ds.items[1].extra == {"angle": "0", "note": "first"}


def test_manifest_takes_precedence_over_folders(tmp_path):
    touch(tmp_path / "0.1" / "a.jpg")
    touch(tmp_path / "0.2" / "b.jpg")
    (tmp_path / "manifest.csv").write_text("path,velocity\n0.1/a.jpg,0.7\n")
    ds = load_dataset(tmp_path)
    assert ds.layout == "manifest"
    assert [(it.path.name, it.velocity) for it in ds] == [("a.jpg", 0.7)]


def test_csv_path_given_directly_is_a_manifest(tmp_path):
    touch(tmp_path / "a.jpg")
    csv_path = tmp_path / "runs.csv"
    csv_path.write_text("Velocity,Path\n0.3,a.jpg\n")
    ds = load_dataset(csv_path)
    assert ds.layout == "manifest" and [it.velocity for it in ds] == [0.3]


def test_manifest_missing_files_are_items_that_fail_later(tmp_path):
    touch(tmp_path / "a.jpg")
    (tmp_path / "manifest.csv").write_text(
        "path,velocity\na.jpg,0.1\ngone.jpg,0.2\nnotes.txt,0.3\na.jpg,0.1\n")
    ds = load_dataset(tmp_path)
    # Missing and non-image rows stay items, so the batch reports them as error rows.
    assert [(it.path.name, it.velocity) for it in ds] == [("a.jpg", 0.1), ("gone.jpg", 0.2),
                                                          ("notes.txt", 0.3)]
    assert [(p.name, "line 5" in r and "duplicate" in r) for p, r in ds.problems] == [("a.jpg", True)]


def test_manifest_missing_columns_are_named(tmp_path):
    (tmp_path / "manifest.csv").write_text("file,speed\na.jpg,0.1\n")
    with pytest.raises(DatasetError, match=r"path, velocity"):
        load_dataset(tmp_path)
    (tmp_path / "manifest.csv").write_text("path,speed\na.jpg,0.1\n")
    with pytest.raises(DatasetError, match=r"lacks required column\(s\) velocity \(found: path, speed\)"):
        load_dataset(tmp_path)


def test_manifest_non_numeric_velocity_gives_line(tmp_path):
    touch(tmp_path / "a.jpg")
    touch(tmp_path / "b.jpg")
    (tmp_path / "manifest.csv").write_text("path,velocity\na.jpg,0.1\nb.jpg,fast\n")
    with pytest.raises(DatasetError, match=r"line 3: velocity 'fast' is not a number"):
        load_dataset(tmp_path)


def test_manifest_negative_velocity_is_refused(tmp_path):
    touch(tmp_path / "a.jpg")
    touch(tmp_path / "b.jpg")
    (tmp_path / "manifest.csv").write_text("path,velocity\na.jpg,0.5\nb.jpg,-0.5\n")
    with pytest.raises(DatasetError, match=r"line 3: velocity '-0.5' is negative; write the marker's speed"):
        load_dataset(tmp_path)
    (tmp_path / "manifest.csv").write_text("path,velocity\na.jpg,0.5\nb.jpg,-0.0\n")
    assert [it.velocity for it in load_dataset(tmp_path)] == [0.0, 0.5]


def test_manifest_nan_velocity_is_allowed(tmp_path):
    touch(tmp_path / "a.jpg")
    (tmp_path / "manifest.csv").write_text("path,velocity\na.jpg,nan\n")
    assert math.isnan(load_dataset(tmp_path).items[0].velocity)


def test_missing_path(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        load_dataset(tmp_path / "nowhere")


def test_no_images(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(DatasetError, match="no images found"):
        load_dataset(tmp_path)


def test_non_velocity_subfolders_hint_to_pass_one(tmp_path):
    # The authors' script layout: direction folders holding velocity-named files.
    touch(tmp_path / "circle_128px_0_180" / "0.1.jpg")
    with pytest.raises(DatasetError, match="circle_128px_0_180"):
        load_dataset(tmp_path)
    ds = load_dataset(tmp_path / "circle_128px_0_180")
    assert ds.layout == "velocity-files" and ds.items[0].velocity == 0.1


def test_image_file_is_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match="manifest"):
        load_dataset(touch(tmp_path / "a.jpg"))


def test_manifest_with_no_usable_rows(tmp_path):
    (tmp_path / "manifest.csv").write_text("path,velocity\ngone.jpg,0.1\n")
    with pytest.raises(DatasetError, match="no images found in manifest.*gone.jpg"):
        load_dataset(tmp_path)


def test_hidden_files_are_skipped(tmp_path):
    touch(tmp_path / "0.1" / "a.jpg")
    touch(tmp_path / "0.1" / "._a.jpg", b"\x00\x05\x16\x07 resource fork")
    touch(tmp_path / ".thumbs" / "b.jpg")
    ds = load_dataset(tmp_path)
    assert [it.path.name for it in ds] == ["a.jpg"] and ds.problems == []


@pytest.mark.parametrize("stem, velocity, ambiguous", [
    ("0.2", 0.2, None), ("1.0_a", 1.0, None), ("1.0_2", 1.0, None), ("10", 10.0, None),
    ("0.35mps", 0.35, None), ("0.35 m_s_3", 0.35, None), ("1_a", 1.0, None),
    ("0,3", math.nan, "decimal comma: write 0.3"),
    ("0_6", math.nan, "0_6 could be 0.6 m/s or image 6 of 0 m/s: write 0.6 or 0.0_6"),
    ("1-5", math.nan, "1-5 could be 1.5 m/s or image 5 of 1 m/s: write 1.5 or 1.0-5"),
    ("1.0a", math.nan, None), ("0.2.3", math.nan, None),
    # A tag that is another unit: the number is not in m/s.
    ("0.5 mm", math.nan, "unit mm, not m/s: name it by the speed in m/s, e.g. 0.3 or 0.3mps"),
    ("50_mmps", math.nan, "unit mmps, not m/s: name it by the speed in m/s, e.g. 0.3 or 0.3mps"),
    ("0.5 RPM_2", math.nan, "unit RPM, not m/s: name it by the speed in m/s, e.g. 0.3 or 0.3mps"),
    ("0.3_left", 0.3, None), ("0.5-2", 0.5, None),
])
def test_parse_velocity_name_is_strict(stem, velocity, ambiguous):
    from blurmeter.datasets import parse_velocity_name

    got = parse_velocity_name(stem)
    assert (got.velocity == velocity or (math.isnan(got.velocity) and math.isnan(velocity)))
    assert got.ambiguous == ambiguous


def test_ambiguous_file_names_refuse_the_dataset(tmp_path):
    for name in ("0.0.jpg", "0.3.jpg", "0,3.jpg", "0_6.jpg"):
        touch(tmp_path / name)
    with pytest.raises(DatasetError) as info:
        load_dataset(tmp_path)
    msg = str(info.value)
    assert "0,3.jpg (decimal comma: write 0.3)" in msg and "0_6.jpg (0_6 could be 0.6 m/s" in msg
    assert "manifest.csv" in msg


def test_a_speed_in_other_units_refuses_the_dataset(tmp_path):
    for name in ("0.0 mmps.jpg", "300 mmps.jpg", "600 mmps.jpg"):
        touch(tmp_path / "set" / name)
    with pytest.raises(DatasetError, match=r"300 mmps\.jpg \(unit mmps, not m/s"):
        load_dataset(tmp_path / "set")


def test_ambiguous_folder_names_are_refused_like_files(tmp_path):
    touch(tmp_path / "0.0" / "1.jpg")
    touch(tmp_path / "0,5" / "1.jpg")
    with pytest.raises(DatasetError, match=r"0,5 \(decimal comma: write 0\.5\)"):
        load_dataset(tmp_path)


def test_speed_named_folder_of_integer_images_is_refused(tmp_path):
    level = tmp_path / "DATASET" / "0.3"
    for k in range(1, 11):
        touch(level / f"{k}.jpg")
    with pytest.raises(DatasetError) as info:
        load_dataset(level)
    msg = str(info.value)
    assert "named like a speed folder (0.3 m/s)" in msg and "1.jpg, 2.jpg, 3.jpg, ..." in msg
    assert str(tmp_path / "DATASET") in msg and "manifest.csv" in msg
    # The parent is the speed-folder sweep it belongs to.
    assert [it.velocity for it in load_dataset(tmp_path / "DATASET")] == [0.3] * 10


def test_unsupported_files_and_nested_folders_are_listed_as_skipped(tmp_path):
    touch(tmp_path / "0.1" / "1.jpg")
    touch(tmp_path / "0.1" / "2.webp", b"RIFF\x00\x00\x00\x00WEBPVP8 ")
    touch(tmp_path / "0.1" / "retakes" / "3.jpg")
    ds = load_dataset(tmp_path)
    assert [it.path.name for it in ds] == ["1.jpg"]
    reasons = {p.name: r for p, r in ds.problems}
    assert set(reasons) == {"2.webp", "retakes"}
    assert "not a supported image file (.webp" in reasons["2.webp"]
    assert "folder inside a speed folder" in reasons["retakes"]
