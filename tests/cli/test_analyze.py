import json

import cv2
import numpy as np
import pytest

from blurmeter.cli import main
from tests.pipeline._frames import rig_frame


@pytest.fixture
def frames(tmp_path):
    paths = []
    for blur in (5, 30):
        p = tmp_path / f"blur{blur}.png"
        cv2.imwrite(str(p), cv2.cvtColor(rig_frame(blur, blur), cv2.COLOR_RGB2BGR))
        paths.append(p)
    return paths


def test_json_output_lists_every_image_with_units(frames, capsys):
    assert main(["analyze", *map(str, frames), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "analyze" and "maq_px" in doc["units"]
    images = doc["images"]
    assert [e["path"] for e in images] == [str(p) for p in frames]
    assert images[0]["maq_px"] < images[1]["maq_px"]    # more blur, larger MAQ
    assert images[0]["crop"] == {"left": 249, "top": 519, "width": 401, "height": 401}
    assert images[0]["preset"] == "reference" and "rows" not in images[0]


def test_table_output_and_corrupt_file_does_not_stop_the_others(frames, tmp_path, capsys):
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 truncated")
    code = main(["analyze", str(frames[0]), str(bad), str(frames[1])])
    out, err = capsys.readouterr()
    assert code == 1
    lines = out.splitlines()[1:]  # under the "valid (fraction of rows)" header line
    assert lines[0].startswith("IMAGE") and lines[4] == ""
    assert "error:" in lines[2] and "broken.jpg" in err
    assert "nan" not in lines[1] and "nan" not in lines[3]
    assert "analyze: 3/3" in err     # progress summary for several images


def test_options_and_crop_flags_reach_the_pipeline(frames, capsys):
    assert main(["analyze", str(frames[1]), "--json", "--rows", "--crop-size", "201",
                 "--crop-center", "auto", "--option", "theta=30", "--preset", "reference"]) == 0
    entry = json.loads(capsys.readouterr().out)["images"][0]
    assert entry["crop"]["width"] == 201 and entry["options"]["theta"] == 30.0
    assert abs(entry["crop"]["left"] + 100 - 450) <= 3  # the 30 px smear centred (the default registration)
    q = [v for v in entry["rows"]["q"] if v is not None]
    assert q and max(abs(v) for v in q) <= 30
    assert main(["analyze", str(frames[1]), "--json", "--crop-size", "201", "--crop-center", "auto",
                 "--option", "crop_auto=trailing-end"]) == 0
    entry = json.loads(capsys.readouterr().out)["images"][0]
    assert abs(entry["crop"]["left"] + 100 - (450 + 15)) <= 3  # the smear's trailing end registered


def test_unknown_option_is_a_user_error(frames, capsys):
    assert main(["analyze", str(frames[0]), "-o", "nope=1"]) == 2
    assert "unknown pipeline option" in capsys.readouterr().err


def test_small_image_reports_the_reason_without_failing(tmp_path, capsys):
    p = tmp_path / "small.png"
    cv2.imwrite(str(p), np.full((100, 100, 3), 128, dtype=np.uint8))
    assert main(["analyze", str(p), "--json"]) == 0
    entry = json.loads(capsys.readouterr().out)["images"][0]
    assert entry["maq_px"] is None and "smaller than the 401×401 crop" in entry["reason"]


def test_overlay_file_and_directory(frames, tmp_path, capsys):
    one = tmp_path / "one.png"
    assert main(["analyze", str(frames[0]), "--overlay", str(one)]) == 0
    assert cv2.imread(str(one)).shape[1] == 802
    outdir = tmp_path / "ov"
    assert main(["analyze", *map(str, frames), "--overlay", str(outdir)]) == 0
    assert sorted(p.name for p in outdir.iterdir()) == ["blur30_overlay.png", "blur5_overlay.png"]
    assert main(["analyze", *map(str, frames), "--overlay", str(one)]) == 2
    assert "pass a directory" in capsys.readouterr().err


def test_rows_without_json_is_an_error(frames, capsys):
    assert main(["analyze", str(frames[0]), "--rows"]) == 2
    assert "use it with --json" in capsys.readouterr().err


def test_overlay_with_an_image_suffix_is_a_file_never_a_folder(frames, tmp_path, capsys):
    assert main(["analyze", str(frames[0]), "--overlay", str(tmp_path / "ov.jpg")]) == 2
    assert "written as PNG" in capsys.readouterr().err and not (tmp_path / "ov.jpg").exists()
    target = tmp_path / "ov.PNG"
    assert main(["analyze", str(frames[0]), "--overlay", str(target)]) == 0
    assert target.is_file()
    assert f"-> {target}" in capsys.readouterr().out


def test_overlay_under_a_file_is_a_usage_error_before_any_analysis(frames, tmp_path, capsys):
    blocker = tmp_path / "afile"
    blocker.write_text("not a folder")
    assert main(["analyze", str(frames[0]), "--overlay", str(blocker / "ov.png")]) == 2
    captured = capsys.readouterr()
    assert "which is a file" in captured.err and captured.out == ""


def test_help_and_table_say_what_the_numbers_are(frames, capsys):
    with pytest.raises(SystemExit):
        main(["analyze", "--help"])
    help_text = capsys.readouterr().out
    for phrase in ("MAPE: the lag of the second autocorrelation peak", "ROPE: the column of the steepest",
                   "MAQ is a blur *measure*, not the blur length", "~2.7 px at rest", "~41 px"):
        assert phrase in help_text
    assert main(["analyze", str(frames[0])]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "valid (fraction of rows)" in out[0]
    # The validity header sits over the MAPE, ROPE and MAQ validity columns.
    start = out[0].index("valid")
    assert out[1][start:start + 19].split() == ["MAPE", "ROPE", "MAQ"]
    assert any(line.startswith("MAQ is a blur *measure*") for line in out)


def test_json_reports_where_the_marker_sits_in_the_crop(tmp_path, capsys):
    import json

    import cv2
    import numpy as np

    from blurmeter.cli import main
    from blurmeter.sim import render_frame

    frame = render_frame(0.3, seed=1).image[:, :, ::-1]
    cv2.imwrite(str(tmp_path / "c.png"), frame)
    cv2.imwrite(str(tmp_path / "s.png"), np.roll(frame, 25, axis=1))
    assert main(["analyze", str(tmp_path / "c.png"), str(tmp_path / "s.png"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    c, s = doc["images"]
    assert "marker_offset_px" in doc["units"]
    assert abs(c["marker_offset_px"]) < 10
    assert s["marker_offset_px"] == pytest.approx(c["marker_offset_px"] + 25, abs=0.5)


def test_a_crop_of_the_lcd_is_reported_not_measurable(tmp_path, capsys):
    from blurmeter.sim import render_frame

    frame = render_frame(0.5, seed=3).image[:, :, ::-1]
    cv2.imwrite(str(tmp_path / "lcd.png"), np.roll(frame, -450, axis=0))
    cv2.imwrite(str(tmp_path / "dot.png"), frame)
    assert main(["analyze", str(tmp_path / "lcd.png"), str(tmp_path / "dot.png"), "--json"]) == 0
    lcd, dot = json.loads(capsys.readouterr().out)["images"]
    assert lcd["maq_px"] > 0 and lcd["measurable"] is False
    assert lcd["measurability"].startswith("the marker finder finds no marker in the crop")
    assert dot["measurable"] is True and dot["measurability"] is None
