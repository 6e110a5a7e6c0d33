"""`blurmeter batch` end to end."""

import json
from pathlib import Path

import cv2
import pytest

from blurmeter.cli import main
from tests.test_batch import blurred_disc_frame


@pytest.fixture(scope="module")
def velocity_files(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("vf")
    for v, blur in ((0.0, 1), (0.1, 10), (0.2, 20), (0.3, 30)):
        cv2.imwrite(str(root / f"{v:.1f}.jpg"), blurred_disc_frame(blur, seed=3)[:, :, ::-1])
    return root


def test_batch_json_and_files(velocity_files, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["batch", str(velocity_files), "--out", str(out), "--workers", "1", "--json",
                 "--degree", "1", "--max-velocity", "0.2"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "batch-summary" and doc["images"] == 4 and doc["failed"] == 0
    assert doc["calibration"]["restricted"]["degree"] == 1
    assert (out / "results.csv").exists() and (out / "summary.json").exists()


def test_batch_table_and_failure_exit_code(velocity_files, tmp_path, capsys):
    (velocity_files / "0.4.jpg").write_bytes(b"")
    try:
        code = main(["batch", str(velocity_files), "--out", str(tmp_path), "--workers", "2",
                     "--degree", "1"])
    finally:
        (velocity_files / "0.4.jpg").unlink()
    captured = capsys.readouterr()
    assert code == 1
    assert "v [m/s]" in captured.out and "Calibration" in captured.out
    assert "0.4.jpg" in captured.err


def test_batch_missing_dataset_is_a_clear_error(tmp_path, capsys):
    assert main(["batch", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "nope" in capsys.readouterr().err


def test_batch_unknown_option_is_a_clear_error(velocity_files, tmp_path, capsys):
    assert main(["batch", str(velocity_files), "--out", str(tmp_path), "-o", "no_such_option=1"]) == 2
    assert "no_such_option" in capsys.readouterr().err


@pytest.mark.parametrize("make_out", [
    lambda tmp: (tmp / "afile").write_text("x") and tmp / "afile",
    lambda tmp: (tmp / "afile").write_text("x") and tmp / "afile" / "sub",
])
def test_batch_out_that_cannot_be_a_folder_is_a_usage_error(velocity_files, tmp_path, capsys, make_out):
    out = make_out(tmp_path)
    assert main(["batch", str(velocity_files), "--out", str(out), "-q", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "is a file" in err and str(tmp_path / "afile") in err


def test_batch_refuses_a_foreign_non_empty_folder_without_force(velocity_files, tmp_path, capsys):
    out = tmp_path / "notes"
    out.mkdir()
    (out / "thesis.txt").write_text("keep me")
    assert main(["batch", str(velocity_files), "--out", str(out), "-q", "--workers", "1"]) == 2
    assert "--force" in capsys.readouterr().err and not (out / "results.csv").exists()
    assert main(["batch", str(velocity_files), "--out", str(out), "-q", "--workers", "1",
                 "--force", "--degree", "1"]) == 0
    assert (out / "thesis.txt").read_text() == "keep me" and (out / "results.csv").is_file()
    # An earlier batch output is rewritten without --force.
    assert main(["batch", str(velocity_files), "--out", str(out), "-q", "--workers", "1",
                 "--degree", "1"]) == 0


def test_batch_degree_range_matches_calibrate(velocity_files, tmp_path, capsys):
    for command in (["batch", str(velocity_files), "--out", str(tmp_path / "o")],
                    ["calibrate", str(tmp_path / "r.csv"), "--out", str(tmp_path / "m.json")]):
        assert main([*command, "--degree", "7"]) == 2
        assert "--degree must be between 1 and 5, got 7" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_workers_means_the_same_in_batch_and_simulate():
    from blurmeter.cli import build_parser

    parser = build_parser()
    batch = parser.parse_args(["batch", "x"])
    sim = parser.parse_args(["simulate", "dataset", "x"])
    assert batch.workers is None and sim.workers is None  # both: default every core
    helps = {}
    for name, sub in parser._subparsers._group_actions[0].choices.items():
        target = sub._subparsers._group_actions[0].choices["dataset"] if name == "simulate" else sub
        for action in target._actions:
            if "--workers" in action.option_strings:
                helps[name] = action.help
    assert set(helps) == {"batch", "simulate"} and helps["batch"] == helps["simulate"]


def test_degree_3_table_lines_up_and_says_where_it_wrote(velocity_files, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["batch", str(velocity_files), "--out", str(out), "--workers", "1", "-q",
                 "--degree", "3", "--max-velocity", "0.3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith(" range"))
    header, rows = lines[head], lines[head + 1:head + 3]
    for row in rows:
        assert len(row) == len(header)
        for column in ("R2", "RMSE", "p95 err"):  # every number ends under its header
            end = header.index(column) + len(column)
            assert row[end - 1] != " " and (end == len(row) or row[end] == " ")
    assert "Wrote results.csv, summary.json, pipeline.json" in lines[-1] and str(out) in lines[-1]


def test_one_image_is_singular(tmp_path, capsys):
    root = tmp_path / "one"
    root.mkdir()
    cv2.imwrite(str(root / "0.2.jpg"), blurred_disc_frame(20, seed=3)[:, :, ::-1])
    main(["batch", str(root), "--out", str(tmp_path / "o"), "--workers", "1", "-q"])
    out = capsys.readouterr().out
    assert "(velocity-files, 1 image)" in out and "Analysed 1 image," in out


def test_rows_without_maq_carry_their_reason_and_are_listed(tmp_path, capsys):
    import csv

    root = tmp_path / "vf"
    root.mkdir()
    for v, blur in ((0.0, 1), (0.1, 10), (0.2, 20)):
        cv2.imwrite(str(root / f"{v:.1f}.jpg"), blurred_disc_frame(blur, seed=3)[:, :, ::-1])
    small = root / "small"
    for k in range(22):  # 22 frames too small for the crop, as 0.3 m/s
        (root / f"0.3_{k:02d}.png").write_bytes(cv2.imencode(".png", blurred_disc_frame(1, 3)[:200, :300])[1])
    out = tmp_path / "o"
    assert main(["batch", str(root), "--out", str(out), "--workers", "1", "-q", "--degree", "1"]) == 0
    err = capsys.readouterr().err
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[:8] == ["path", "velocity", "maq", "valid_mape", "valid_rope", "valid_maq",
                                 "error", "reason"]
    no_maq = [r for r in rows if r["maq"] == ""]
    assert len(no_maq) == 22
    assert {r["reason"] for r in no_maq} == {"image 300×200 is smaller than the 401×401 crop"}
    assert all(r["reason"] == "" for r in rows if r["maq"] != "")
    listed = [line for line in err.splitlines() if ": no MAQ: image 300×200" in line]
    assert len(listed) == 20 and "... and 2 more with no MAQ" in err
    assert not small.exists()


def test_manifest_row_with_a_missing_file_is_an_error_row(velocity_files, tmp_path, capsys):
    import csv

    (tmp_path / "manifest.csv").write_text(
        "path,velocity\n" + "".join(f"{velocity_files / f'{v}.jpg'},{v}\n" for v in ("0.0", "0.1", "0.2"))
        + "gone.jpg,0.3\n")
    out = tmp_path / "o"
    assert main(["batch", str(tmp_path / "manifest.csv"), "--out", str(out), "-q", "--workers", "1",
                 "--degree", "1"]) == 1
    with open(out / "results.csv", newline="") as fh:
        rows = {Path(r["path"]).name: r for r in csv.DictReader(fh)}
    assert rows["gone.jpg"]["error"] == "no such file" and rows["gone.jpg"]["velocity"] == "0.3"
    assert json.loads((out / "summary.json").read_text())["failed"] == 1
    assert "gone.jpg: error: no such file" in capsys.readouterr().err


def test_speed_folder_given_alone_is_refused_with_the_fix(tmp_path, capsys):
    level = tmp_path / "DATASET" / "0.3"
    level.mkdir(parents=True)
    for k in range(1, 11):
        cv2.imwrite(str(level / f"{k}.jpg"), blurred_disc_frame(5, seed=k)[:, :, ::-1])
    (level / "11.webp").write_bytes(b"RIFF\x00\x00\x00\x00WEBPVP8 ")
    assert main(["batch", str(level), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "named like a speed folder (0.3 m/s)" in err and str(tmp_path / "DATASET") in err
    out = tmp_path / "o2"
    assert main(["batch", str(tmp_path / "DATASET"), "--out", str(out), "-q", "--workers", "1",
                 "--json"]) == 0  # one level: no calibration, but every file is written
    captured = capsys.readouterr()
    assert "11.webp: not a supported image file (.webp" in captured.err
    summary = json.loads((out / "summary.json").read_text())
    assert [Path(s["path"]).name for s in summary["skipped"]] == ["11.webp"]


def test_a_frame_without_marker_stays_out_of_its_level_mean(velocity_files, tmp_path, capsys):
    import csv
    import shutil

    import numpy as np

    root = tmp_path / "set"
    shutil.copytree(velocity_files, root)
    cv2.imwrite(str(root / "0.2_noise.png"),
                np.random.default_rng(0).integers(0, 256, (1600, 900, 3), dtype=np.uint8))
    out = tmp_path / "o"
    assert main(["batch", str(root), "--out", str(out), "--workers", "1", "-q", "--degree", "1",
                 "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    with open(out / "results.csv", newline="") as fh:
        rows = {Path(r["path"]).name: r for r in csv.DictReader(fh)}
    noise = rows["0.2_noise.png"]
    assert noise["maq"] != "" and noise["measurable"] == "no"
    assert noise["reason"].startswith("not measurable: no marker in the crop")
    assert float(noise["marker_contrast"]) < 2 and float(rows["0.2.jpg"]["marker_contrast"]) > 20
    level = next(lv for lv in summary["levels"] if lv["velocity"] == 0.2)
    assert (level["n"], level["n_total"]) == (1, 2)
    assert level["maq_mean"] == pytest.approx(float(rows["0.2.jpg"]["maq"]))
    assert summary["not_measurable"] == 1
    assert [Path(e["path"]).name for e in summary["excluded"]] == ["0.2_noise.png"]
    assert "0.2_noise.png: not measurable: no marker in the crop" in captured.err
    # calibrate honours the verdict: the noise frame is not in the fit.
    assert main(["calibrate", str(out / "results.csv"), "--out", str(tmp_path / "m.json"),
                 "--degree", "1", "--max-velocity", "0.3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["skipped"]["not_measurable"] == 1
    assert doc["calibration"]["restricted"]["n_images"] == 4


def test_batch_and_calibrate_write_the_calibration_figure(velocity_files, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["batch", str(velocity_files), "--out", str(out), "--workers", "1", "-q",
                 "--degree", "1"]) == 0
    figure = cv2.imread(str(out / "calibration.png"))
    assert figure is not None and figure.shape == (700, 800, 3)
    assert "calibration.png" in capsys.readouterr().out
    model = tmp_path / "model.json"
    assert main(["calibrate", str(out / "results.csv"), "--out", str(model), "--degree", "1",
                 "--max-velocity", "0.3"]) == 0
    assert f"Figure -> {tmp_path / 'model.png'}" in capsys.readouterr().out
    assert cv2.imread(str(tmp_path / "model.png")).shape == (700, 800, 3)


def test_an_exactly_determined_fit_is_warned_about(velocity_files, tmp_path, capsys):
    # 3 levels at or below 0.2 m/s for degree 2: R² 1 and RMSE 0 that mean nothing.
    code = main(["batch", str(velocity_files), "--out", str(tmp_path / "a"), "--workers", "1",
                 "--degree", "2", "--max-velocity", "0.2"])
    captured = capsys.readouterr()
    assert code == 0
    assert "the v <= 0.20 fit is exactly determined (3 levels for degree 2)" in captured.err
    assert "full range fit is exactly determined" not in captured.err
    code = main(["batch", str(velocity_files), "--out", str(tmp_path / "b"), "--workers", "1",
                 "--degree", "1", "--max-velocity", "0.2"])
    assert code == 0 and "exactly determined" not in capsys.readouterr().err


def test_the_printed_rate_is_the_analysis_and_the_json_splits_the_time(velocity_files, tmp_path, capsys):
    import re

    main(["batch", str(velocity_files), "--out", str(tmp_path / "t"), "--workers", "1", "-q"])
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("Analysed 4 images"))
    m = re.search(r"in ([\d.]+) s \(([\d.]+) images/s of analysis; start-up ([\d.]+) s, figure ([\d.]+) s\)", line)
    assert m, line
    total, startup, figure = float(m[1]), float(m[3]), float(m[4])
    # The analysis, the start-up and the figure are parts of the whole (rounded to 0.1 s).
    assert startup + figure + 4 / float(m[2]) <= total + 0.2
    main(["batch", str(velocity_files), "--out", str(tmp_path / "j"), "--workers", "2", "--json",
          "--no-figure"])
    doc = json.loads(capsys.readouterr().out)
    t = doc["timing"]
    assert set(t) == {"startup_s", "analysis_s", "figure_s", "images_per_s"}
    assert t["figure_s"] is None and t["startup_s"] >= 0 and t["analysis_s"] > 0
    assert t["startup_s"] + t["analysis_s"] <= doc["elapsed_s"]
    assert t["images_per_s"] == pytest.approx(4 / t["analysis_s"], rel=0.05)
