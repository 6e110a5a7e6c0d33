"""Batch runner: records, streaming results.csv, summary.json, failures kept apart."""

import csv
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from blurmeter.batch import RESULTS_COLUMNS, ImageRecord, read_results, run_batch, write_batch
from blurmeter.datasets import load_dataset
from blurmeter.pipeline import resolve_options


def blurred_disc_frame(blur_px: int, seed: int, width=900, height=1600) -> np.ndarray:
    """A dark disc at (W/2, 720) on white paper, box-blurred horizontally, with sensor noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width]
    img = np.where((xx - width / 2) ** 2 + (yy - 720) ** 2 <= 64 ** 2, 30.0, 230.0)
    if blur_px > 1:
        img = cv2.blur(img, (blur_px, 1), borderType=cv2.BORDER_REFLECT)
    img = img + rng.normal(0, 2.0, img.shape)
    grey = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return np.dstack([grey] * 3)


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ds")
    for level, blur in ((0.0, 1), (0.2, 15), (0.4, 30), (0.6, 45)):
        folder = root / f"{level:.1f}"
        folder.mkdir()
        for n in range(2):
            cv2.imwrite(str(folder / f"{n + 1}.jpg"), blurred_disc_frame(blur, seed=n)[:, :, ::-1])
    (root / "0.6" / "3.jpg").write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    return root


@pytest.fixture(scope="module")
def options():
    return resolve_options("reference")


def test_records_keep_dataset_order_and_report_corrupt_file(dataset_root, options):
    ds = load_dataset(dataset_root)
    records = list(run_batch(ds.items, options, workers=1))
    assert [r.path for r in records] == [str(i.path) for i in ds.items]
    bad = [r for r in records if not r.ok]
    assert len(bad) == 1 and bad[0].path.endswith("3.jpg") and bad[0].error
    assert math.isnan(bad[0].maq)
    good = [r for r in records if r.ok]
    assert len(good) == 8
    assert all(0.0 <= r.valid_mape <= 1.0 and 0.0 <= r.valid_maq <= 1.0 for r in good)
    # More blur gives a larger mean MAQ at the top level than at the still level.
    by_v = {}
    for r in good:
        by_v.setdefault(r.velocity, []).append(r.maq)
    assert np.nanmean(by_v[0.6]) > np.nanmean(by_v[0.0])


def test_two_workers_give_identical_records(dataset_root, options):
    ds = load_dataset(dataset_root)
    one = list(run_batch(ds.items, options, workers=1))
    two = list(run_batch(ds.items, options, workers=2))
    assert [r.csv_row() for r in one] == [r.csv_row() for r in two]


def test_write_batch_files_and_summary(dataset_root, options, tmp_path):
    ds = load_dataset(dataset_root)
    summary = write_batch(run_batch(ds.items, options), tmp_path, options=options,
                          degree=2, max_velocity=0.4)
    with open(tmp_path / "results.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == RESULTS_COLUMNS
    assert len(rows) == 1 + len(ds.items)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["images"] == 9 and on_disk["failed"] == 1
    assert [lv["velocity"] for lv in on_disk["levels"]] == [0.0, 0.2, 0.4, 0.6]
    assert {lv["n"] for lv in on_disk["levels"]} <= {0, 1, 2}
    cal = on_disk["calibration"]
    assert cal["restricted"]["max_velocity"] == 0.4 and cal["restricted"]["degree"] == 2
    assert len(cal["restricted"]["coefficients"]) == 3
    for key in ("r2", "rmse", "mae", "cv_mae", "max_error", "p95_error"):
        assert key in cal["full"]
    assert on_disk["units"]["velocity"] == "m/s"
    pipeline = json.loads((tmp_path / "pipeline.json").read_text())
    assert pipeline["preset"] == "reference" and pipeline["options"] == options.to_dict()
    assert summary["failed"] == 1


def test_results_csv_survives_a_crash_mid_run(tmp_path, options):
    def records():
        yield ImageRecord(path="a.jpg", velocity=0.1, maq=3.0, valid_mape=0.8, valid_rope=0.9,
                          valid_maq=0.1)
        yield ImageRecord(path="b.jpg", velocity=0.2, error="corrupt")
        raise RuntimeError("power cut")

    with pytest.raises(RuntimeError):
        write_batch(records(), tmp_path, options=options)
    back = read_results(tmp_path / "results.csv")
    assert [r.path for r in back] == ["a.jpg", "b.jpg"]
    assert back[0].maq == 3.0 and back[1].error == "corrupt" and math.isnan(back[1].maq)


def test_summary_without_enough_levels_reports_calibration_error(tmp_path, options):
    recs = [ImageRecord(path=f"{i}.jpg", velocity=0.1, maq=2.0 + i, valid_mape=1, valid_rope=1,
                        valid_maq=0.1) for i in range(3)]
    summary = write_batch(iter(recs), tmp_path, options=options)
    assert summary["calibration"] is None
    assert summary["calibration_error"]


def test_read_results_rejects_bad_files(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("path,maq\nx.jpg,1\n")
    with pytest.raises(ValueError, match="velocity"):
        read_results(p)
    p.write_text("path,velocity,maq\nx.jpg,fast,1\n")
    with pytest.raises(ValueError, match="row 2"):
        read_results(p)


def test_results_csv_is_utf8_and_reads_back_after_a_spreadsheet(tmp_path, options):
    reason = "no row survived the adaptive filter and the θ = 60 px test; 401×401 … crop"
    recs = [ImageRecord(path="é.jpg", velocity=0.1, maq=math.nan, valid_mape=1, valid_rope=1,
                        valid_maq=0.0, reason=reason)]
    write_batch(iter(recs), tmp_path, options=options)
    raw = (tmp_path / "results.csv").read_bytes()
    assert reason.encode("utf-8") in raw  # whatever the locale's encoding
    # Saved again by a spreadsheet as "CSV UTF-8": a byte-order mark before 'path'.
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + raw)
    back = read_results(tmp_path / "bom.csv")
    assert back[0].path == "é.jpg" and back[0].reason == reason
    # Not UTF-8 at all: a ValueError naming the file, never a UnicodeDecodeError.
    (tmp_path / "latin.csv").write_bytes("path,velocity,maq\né.jpg,0.1,2\n".encode("latin-1"))
    with pytest.raises(ValueError, match=r"latin.csv: not a results.csv \(not UTF-8"):
        read_results(tmp_path / "latin.csv")


def test_pool_does_not_hang_after_parent_used_opencv_threads(dataset_root):
    """A forked worker can inherit a held OpenCV/OpenMP lock; the pool must not use plain fork."""
    import subprocess
    import sys

    script = f"""
import cv2, numpy as np
cv2.setNumThreads(2)
big = np.random.default_rng(0).integers(0, 255, (2000, 2000), dtype=np.uint8)
for _ in range(5):
    cv2.GaussianBlur(cv2.resize(big, (3000, 3000)), (31, 31), 0)
from blurmeter.batch import run_batch
from blurmeter.datasets import load_dataset
from blurmeter.pipeline import resolve_options
recs = list(run_batch(load_dataset({str(dataset_root)!r}).items, resolve_options(), workers=2))
print(len(recs))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "9"


def test_summary_keeps_the_full_range_when_only_the_restricted_fit_fails():
    from blurmeter.batch import ImageRecord, summarize

    records = [ImageRecord(f"{v}_{k}.jpg", v, maq=2.0 + 45 * v + k) for v in (0.0, 0.5, 1.0)
               for k in (-1.0, 0.0, 1.0)]
    summary = summarize(records, degree=2, max_velocity=0.7)
    cal = summary["calibration"]
    assert cal is not None and "calibration_error" not in summary
    assert cal["restricted"] is None and cal["full"]["n_levels"] == 3
    assert "v <= 0.7 m/s has 2 velocity level(s)" in cal["errors"]["restricted"]
    np.testing.assert_allclose(np.polynomial.polynomial.polyval([2.0, 24.5, 47.0], cal["full"]["coefficients"]),
                               [0.0, 0.5, 1.0], atol=1e-9)


def test_batch_leaves_out_a_frame_whose_marker_sits_off_its_place(tmp_path, options):
    """A disc 40 px off the centre of a sweep of centred discs: flagged with the reason,
    left out of its level's mean; results.csv carries every offset (appended column)."""
    from blurmeter.datasets import load_dataset as load

    root = tmp_path / "ds"
    for level, blur in ((0.0, 1), (0.2, 15), (0.4, 30)):
        (root / f"{level:.1f}").mkdir(parents=True)
        for n in range(3):
            frame = blurred_disc_frame(blur, seed=n)
            if (level, n) == (0.2, 2):
                frame = np.roll(frame, 40, axis=1)
            cv2.imwrite(str(root / f"{level:.1f}" / f"{n + 1}.png"), frame[:, :, ::-1])
    out = tmp_path / "out"
    summary = write_batch(run_batch(load(root).items, options), out, options=options, degree=1,
                          max_velocity=0.4)
    # Appended after the earlier columns (the estimator branch appends value, estimator after it).
    assert RESULTS_COLUMNS[10:13] == ("marker_offset_px", "value", "estimator")
    back = {Path(r.path).relative_to(root).as_posix(): r for r in read_results(out / "results.csv")}
    shifted = back["0.2/3.png"]
    centred = [r for k, r in back.items() if k != "0.2/3.png"]
    assert all(r.measurable for r in centred)
    assert all(abs(r.marker_offset_px) < 20 for r in centred)  # the trailing end: up to L/2
    assert shifted.marker_offset_px == pytest.approx(back["0.2/1.png"].marker_offset_px + 40, abs=1.5)
    assert shifted.measurable is False and math.isfinite(shifted.maq)
    assert shifted.reason.startswith(f"not measurable: marker offset {shifted.marker_offset_px:.1f} px is")
    assert "from where the batch's images at 0.2 m/s had it" in shifted.reason
    assert "tolerance 6 px" in shifted.reason
    level = next(lv for lv in summary["levels"] if lv["velocity"] == 0.2)
    assert (level["n"], level["n_total"]) == (2, 3)
    assert summary["measurability"]["max_marker_offset_px"] == 6.0


def test_a_batch_image_whose_marker_the_finder_misses_is_not_measurable():
    from blurmeter.batch import judge_records

    def rec(name, v, offset):
        return ImageRecord(path=name, velocity=v, maq=10.0 + 20 * v, valid_maq=0.3,
                           marker_contrast=150.0, marker_offset_px=offset)

    records = [rec(f"{i}.png", 0.1 * i, 5.0) for i in range(6)] + [rec("lcd.png", 0.5, math.nan)]
    judge_records(records)
    assert [r.measurable for r in records] == [True] * 6 + [False]
    assert records[-1].reason.startswith("not measurable: the marker finder finds no marker")
    # A results.csv from before the offset column has no offsets at all: NaN says nothing there.
    old = [rec(f"{i}.png", 0.1 * i, math.nan) for i in range(7)]
    judge_records(old)
    assert all(r.measurable for r in old) and not any(r.reason for r in old)


def test_a_spec_reaches_the_workers_and_its_params_the_summary(dataset_root, options, tmp_path):
    from blurmeter.estimators import estimator_from_spec
    from blurmeter.imageio import read_image

    items = [i for i in load_dataset(dataset_root).items if i.velocity in (0.0, 0.2)]
    spec = "blur-length:exposure_s=0.02,flicker_hz=120"
    summary = write_batch(run_batch(items, options, workers=2, estimator=spec), tmp_path, options=options,
                          degree=1, figure=False)
    # No estimator_params given: the records carry what they were measured with.
    assert summary["estimator"]["params"]["exposure_s"] == 0.02 and summary["estimator"]["params"]["flicker_hz"] == 120.0
    assert json.loads((tmp_path / "summary.json").read_text())["estimator"] == summary["estimator"]
    est, default = estimator_from_spec(spec), estimator_from_spec("blur-length")
    rows = [r for r in read_results(tmp_path / "results.csv") if r.velocity == 0.2]
    assert len(rows) == 2
    for r in rows:
        image = read_image(r.path)
        assert r.value == pytest.approx(est.measure(image).value, abs=1e-9)
        assert abs(r.value - default.measure(image).value) > 0.3      # 15.1-15.3 px against 15.9


# ---- the manifest's measured reference velocity (docs/reference.md) ------------------------------

def _manifest(root: Path, folder: Path, columns: dict) -> Path:
    """A manifest.csv over the dataset's readable images, with extra per-image columns."""
    images = sorted(p for p in root.rglob("*.jpg") if p.name != "3.jpg")
    folder.mkdir(parents=True, exist_ok=True)
    names = list(columns)
    lines = [",".join(["path", "velocity"] + names)]
    for k, p in enumerate(images):
        lines.append(",".join([str(p), p.parent.name] + [columns[n](k, float(p.parent.name)) for n in names]))
    (folder / "manifest.csv").write_text("\n".join(lines) + "\n")
    return folder / "manifest.csv"


@pytest.mark.parametrize("column", ["actual_velocity", "reference_velocity"])
def test_batch_fits_on_a_manifests_measured_velocity(dataset_root, options, tmp_path, column):
    actual = lambda k, v: repr(round(v * 1.05 + 0.001 * (k % 2), 6))   # noqa: E731
    manifest = _manifest(dataset_root, tmp_path / "m", {column: actual,
                                                        "reference_uncertainty": lambda k, v: "0.002"})
    ds = load_dataset(manifest)
    summary = write_batch(run_batch(ds.items, options), tmp_path / "out", options=options, degree=1,
                          max_velocity=0.4)
    rows = list(csv.DictReader(open(tmp_path / "out" / "results.csv", newline="")))
    expected = [float(actual(k, float(Path(r["path"]).parent.name))) for k, r in enumerate(rows)]
    assert [float(r["reference_velocity"]) for r in rows] == pytest.approx(expected)
    assert {r["reference_uncertainty"] for r in rows} == {"0.002"}
    assert summary["velocity_source"] == "reference" and "velocity_note" not in summary
    by_level = {}
    for r, e in zip(rows, expected):
        by_level.setdefault(float(r["velocity"]), []).append(e)
    levels = summary["levels"]
    assert [lv["nominal"] for lv in levels] == [0.0, 0.2, 0.4, 0.6]
    assert [lv["velocity"] for lv in levels] == pytest.approx([np.mean(by_level[v]) for v in (0, 0.2, 0.4, 0.6)])
    assert [lv["velocity_u"] for lv in levels] == pytest.approx([0.002] * 4)
    # v <= 0.4 by the label, although the 0.4 level was measured at 0.42.
    assert summary["calibration"]["restricted"]["n_levels"] == 3
    assert summary["calibration"]["restricted"]["reference_u"] == pytest.approx(0.002)


def test_batch_without_a_measured_column_fits_on_the_nominal_and_says_so(dataset_root, options, tmp_path):
    manifest = _manifest(dataset_root, tmp_path / "m", {"direction": lambda k, v: "CW"})
    summary = write_batch(run_batch(load_dataset(manifest).items, options), tmp_path / "out",
                          options=options, degree=1, max_velocity=0.4)
    assert summary["velocity_source"] == "nominal"
    assert "no measured reference velocity" in summary["velocity_note"]
    assert [lv["velocity"] for lv in summary["levels"]] == [0.0, 0.2, 0.4, 0.6]


def test_an_old_results_csv_without_reference_columns_still_reads_and_calibrates(tmp_path, capsys):
    from blurmeter.cli import main

    old = ["path,velocity,maq,valid_mape,valid_rope,valid_maq,error"]
    old += [f"{v}_{k}.jpg,{v},{5 + 40 * v + k * 0.3},0.9,0.9,0.3," for v in (0.0, 0.2, 0.4, 0.6) for k in range(2)]
    (tmp_path / "results.csv").write_text("\n".join(old) + "\n")
    recs = read_results(tmp_path / "results.csv")
    assert len(recs) == 8 and all(math.isnan(r.reference_velocity) for r in recs)
    args = [str(tmp_path / "results.csv"), "--out", str(tmp_path / "m.json"), "--preset", "reference",
            "--degree", "1", "--max-velocity", "0.6"]
    assert main(["calibrate", *args]) == 0
    out = capsys.readouterr()
    assert "fitted on the nominal level velocities" in out.out and "no measured reference" in out.out
    # Asking for the reference where there is none is refused, naming the fix.
    assert main(["calibrate", *args, "--velocity", "reference"]) == 2
    assert "--velocity nominal" in capsys.readouterr().err
