"""`blurmeter estimate` end to end: model from a tiny results.csv, a rendered blurred disc."""

import json
import math

import cv2
import numpy as np
import pytest

import blurmeter.cli as cli
from blurmeter.calibration import CalibrationModel

HEADER = "path,velocity,maq,valid_mape,valid_rope,valid_maq,error"


@pytest.fixture
def main():
    return cli.main


def pipeline():
    from blurmeter.pipeline import analyze, resolve_options

    return analyze, resolve_options


def blurred_disc(blur_px: int, seed: int = 0, width: int = 600, height: int = 1000) -> np.ndarray:
    """Dark disc (d = 128 px, grey 30) on white (230) at the rig crop centre (W/2, 720),
    box-blurred horizontally, with sensor noise of sd 2 (spec §7); RGB uint8."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width]
    img = np.where((xx - width / 2) ** 2 + (yy - 719) ** 2 <= 64 ** 2, 30.0, 230.0)
    if blur_px > 1:
        img = cv2.blur(img, (blur_px, 1), borderType=cv2.BORDER_REFLECT)
    img = np.clip(np.round(img + rng.normal(0, 2.0, img.shape)), 0, 255).astype(np.uint8)
    return np.dstack([img] * 3)


@pytest.fixture
def model_path(tmp_path):
    _, resolve_options = pipeline()
    options = resolve_options("reference")
    rows = [HEADER]
    for k in range(7):
        v = k / 10
        for off in (-1.0, 0.0, 1.0):
            rows.append(f"{v:.1f}_{off}.jpg,{v},{2.0 + 50.0 * v + off},0.8,0.97,0.3,")
    (tmp_path / "results.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "pipeline.json").write_text(json.dumps({"preset": options.preset,
                                                        "options": options.to_dict()}))
    out = tmp_path / "model.json"
    return tmp_path, out


def _calibrated(main, model_path):
    folder, out = model_path
    assert main(["calibrate", str(folder / "results.csv"), "--out", str(out), "--degree", "1",
                 "--max-velocity", "0.6"]) == 0
    return out


def test_estimate_blurred_disc_json(main, model_path, tmp_path, capsys):
    analyze, resolve_options = pipeline()
    out = _calibrated(main, model_path)
    capsys.readouterr()
    image = tmp_path / "disc.png"
    cv2.imwrite(str(image), blurred_disc(40)[:, :, ::-1])
    broken = tmp_path / "broken.jpg"
    broken.write_bytes(b"\xff\xd8\xff\xe0 cut off")

    code = main(["estimate", str(image), str(broken), "--model", str(out), "--json", "-q"])
    captured = capsys.readouterr()
    assert code == 1  # one image failed, the other was still estimated
    doc = json.loads(captured.out)
    assert doc["kind"] == "velocity-estimates"
    good, bad = doc["estimates"]
    assert set(good) >= {"path", "maq_px", "velocity_mps", "uncertainty_mps", "in_range", "error"}

    # The CLI must analyse with the model's settings: same MAQ as a direct call.
    direct = analyze(blurred_disc(40), options=resolve_options("reference"))
    assert math.isfinite(direct.maq) and direct.maq > 0
    assert good["maq_px"] == pytest.approx(direct.maq)
    model = CalibrationModel.load(out)
    assert good["velocity_mps"] == pytest.approx(float(model.predict(direct.maq)))
    lo, hi = model.maq_range_px
    assert good["in_range"] == (lo <= direct.maq <= hi)
    assert good["uncertainty_mps"] > 0 and good["error"] is None

    assert bad["error"] and "truncated" in bad["error"] and bad["velocity_mps"] is None
    assert "broken.jpg" in captured.err


def test_estimate_table(main, model_path, tmp_path, capsys):
    pipeline()
    out = _calibrated(main, model_path)
    image = tmp_path / "still.png"
    cv2.imwrite(str(image), blurred_disc(1, seed=2)[:, :, ::-1])
    capsys.readouterr()
    assert main(["estimate", str(image), "--model", str(out)]) == 0
    text = capsys.readouterr().out
    assert "v [m/s]" in text and "still.png" in text


def test_override_that_differs_from_model_is_refused(main, model_path, tmp_path, capsys):
    pipeline()
    out = _calibrated(main, model_path)
    image = tmp_path / "disc.png"
    cv2.imwrite(str(image), blurred_disc(20)[:, :, ::-1])
    capsys.readouterr()
    code = main(["estimate", str(image), "--model", str(out), "-o", "theta=30", "--preset", "paper-text"])
    assert code == 2
    err = capsys.readouterr().err
    assert "preset" in err and "options.theta: model 60" in err


def test_override_equal_to_model_is_accepted(main, model_path, tmp_path, capsys):
    pipeline()
    out = _calibrated(main, model_path)
    image = tmp_path / "disc.png"
    cv2.imwrite(str(image), blurred_disc(20)[:, :, ::-1])
    assert main(["estimate", str(image), "--model", str(out), "-o", "theta=60", "--json"]) == 0


def test_missing_model(main, tmp_path, capsys):
    assert main(["estimate", str(tmp_path / "a.png"), "--model", str(tmp_path / "none.json")]) == 2
    assert "none.json" in capsys.readouterr().err


def test_not_a_model(main, tmp_path, capsys):
    bogus = tmp_path / "results.json"
    bogus.write_text(json.dumps({"format": "something", "version": 1}))
    assert main(["estimate", str(tmp_path / "a.png"), "--model", str(bogus)]) == 2
    assert "not a blurmeter calibration model" in capsys.readouterr().err


def test_model_missing_a_pipeline_option_is_refused_not_defaulted(main, model_path, tmp_path, capsys):
    out = _calibrated(main, model_path)
    doc = json.loads(out.read_text())
    del doc["pipeline"]["options"]["theta"]
    out.write_text(json.dumps(doc))
    img = tmp_path / "f.png"
    cv2.imwrite(str(img), blurred_disc(20))
    capsys.readouterr()
    assert main(["estimate", str(img), "--model", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "missing pipeline option(s): theta" in err and "Traceback" not in err


def _rig_model(tmp_path, marker_offsets=None):
    """A model as 'blurmeter calibrate' writes it for the simulated rig (reference pipeline);
    without ``marker_offsets`` it is a model from before the offset check."""
    from blurmeter.calibration import fit_inverse
    from blurmeter.pipeline import resolve_options

    velocities = np.round(np.arange(8) * 0.1, 1)
    level_q = np.array([2.68, 3.74, 6.21, 11.58, 16.20, 21.52, 26.71, 31.64])
    v = np.repeat(velocities, 3)
    q = np.repeat(level_q, 3) + np.tile([-1.0, 0.0, 1.0], 8)
    options = resolve_options("reference")
    model = CalibrationModel.from_fit(fit_inverse(v, q, 2), {"preset": "reference", "options": options.to_dict()},
                                      valid_span=(0.289, 0.317), image_format="PNG",
                                      marker_offsets=marker_offsets)
    return model.save(tmp_path / "rig-model.json")


def test_noise_and_a_missed_marker_are_not_measurable_not_a_speed(main, tmp_path, capsys):
    from blurmeter.sim import render_frame

    model = _rig_model(tmp_path)
    noise = tmp_path / "noise.png"
    cv2.imwrite(str(noise), np.random.default_rng(0).integers(0, 256, (1600, 900, 3), dtype=np.uint8))
    # CLASSIC_SCENE (no flicker/rolling-shutter/exposure/focus effects): with them, this rolled frame
    # (the LCD in the crop instead of the marker) has a MAQ validity of 0.34, inside the model's
    # 0.14-0.48 band, and is judged measurable; the frame this test was written for has 0.52.
    from blurmeter.sim import CLASSIC_SCENE

    frame = render_frame(0.5, seed=2, scene=CLASSIC_SCENE).image
    missed = tmp_path / "missed.png"
    cv2.imwrite(str(missed), np.roll(frame, -450, axis=0)[:, :, ::-1])  # the marker left the crop
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), frame[:, :, ::-1])
    assert main(["estimate", str(noise), str(missed), str(good), "--model", str(model), "--json", "-q"]) == 0
    e_noise, e_missed, e_good = json.loads(capsys.readouterr().out)["estimates"]
    for e in (e_noise, e_missed):
        assert e["maq_px"] is not None and e["maq_px"] > 0      # the pipeline still returns a MAQ
        assert e["velocity_mps"] is None and e["uncertainty_mps"] is None and e["in_range"] is False
        assert e["measurable"] is False and e["reason"].startswith("not measurable: ")
    assert "no marker in the crop" in e_noise["reason"]
    assert e_good["measurable"] is True and e_good["reason"] is None
    assert abs(e_good["velocity_mps"] - 0.5) < 0.1
    # The table says so too.
    assert main(["estimate", str(noise), "--model", str(model), "-q"]) == 0
    assert "not measurable: no marker in the crop" in capsys.readouterr().out


def test_validity_unlike_the_training_is_not_measurable(main, tmp_path, capsys):
    from blurmeter.sim import render_frame

    model = _rig_model(tmp_path)
    doc = json.loads(model.read_text())
    doc["training"]["valid_maq_span"] = [0.6, 0.7]  # as if trained on frames keeping 60-70 % of rows
    model.write_text(json.dumps(doc))
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), render_frame(0.5, seed=2).image[:, :, ::-1])
    assert main(["estimate", str(good), "--model", str(model), "--json", "-q"]) == 0
    e = json.loads(capsys.readouterr().out)["estimates"][0]
    assert e["velocity_mps"] is None and "is below the reference 0.300-1.050" in e["reason"]
    assert main(["estimate", str(good), "--model", str(model), "--json", "-q", "--valid-band", "0,inf"]) == 0
    assert json.loads(capsys.readouterr().out)["estimates"][0]["velocity_mps"] is not None


def test_model_records_its_image_format_and_estimate_warns_on_another(main, tmp_path, capsys):
    from blurmeter.sim import render_frame

    model = _rig_model(tmp_path)  # trained on PNG
    assert CalibrationModel.load(model).training["image_format"] == "PNG"
    frame = render_frame(0.4, seed=1).image[:, :, ::-1]
    cv2.imwrite(str(tmp_path / "f.png"), frame)
    cv2.imwrite(str(tmp_path / "f.jpg"), frame)
    assert main(["estimate", str(tmp_path / "f.png"), str(tmp_path / "f.jpg"), "--model", str(model),
                 "--json", "-q"]) == 0
    captured = capsys.readouterr()
    png, jpg = json.loads(captured.out)["estimates"]
    assert "warning" not in png
    assert jpg["warning"].startswith("the model was trained on PNG images, this is JPEG")
    assert "f.jpg: the model was trained on PNG images" in captured.err and "f.png:" not in captured.err


def test_calibrate_records_the_training_format(main, model_path):
    out = _calibrated(main, model_path)  # results.csv rows name .jpg files
    assert CalibrationModel.load(out).training["image_format"] == "JPEG"


def _centred_offsets():
    """Marker offsets of centred simulated rig frames, 0-0.7 m/s: what a calibration sees."""
    from blurmeter.pipeline import analyze
    from blurmeter.sim import render_frame

    return [analyze(render_frame(v, seed=s).image).marker_offset_px
            for v in np.round(np.arange(8) * 0.1, 1) for s in range(2)]


def test_marker_off_its_place_is_not_measurable(main, tmp_path, capsys):
    from blurmeter.sim import render_frame

    offsets = _centred_offsets()
    model = _rig_model(tmp_path, offsets)
    lo, hi = CalibrationModel.load(model).offset_span()
    assert (lo, hi) == (pytest.approx(min(offsets)), pytest.approx(max(offsets)))
    frame = render_frame(0.6, seed=4).image[:, :, ::-1]
    cv2.imwrite(str(tmp_path / "centred.png"), frame)
    # 40 px along the motion axis, against the motion: contrast and validity pass (0.18 of
    # the rows, band 0.14-0.48) and the MAQ falls from ~27 to ~19 px.
    cv2.imwrite(str(tmp_path / "shifted.png"), np.roll(frame, 40, axis=1))
    args = ["estimate", str(tmp_path / "centred.png"), str(tmp_path / "shifted.png"),
            "--model", str(model), "--json", "-q"]
    assert main(args) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    centred, shifted = doc["estimates"]
    assert doc["marker_offset_reference_px"] == [pytest.approx(lo), pytest.approx(hi)]
    assert centred["measurable"] is True and abs(centred["velocity_mps"] - 0.6) < 0.06
    assert lo <= centred["marker_offset_px"] <= hi + 6
    # The shifted frame still passes contrast and validity, and once read as a wrong speed.
    assert shifted["marker_offset_px"] == pytest.approx(centred["marker_offset_px"] + 40, abs=0.5)
    assert shifted["velocity_mps"] is None and shifted["measurable"] is False
    away = shifted["marker_offset_px"] - hi
    assert shifted["reason"] == (
        f"not measurable: marker offset {shifted['marker_offset_px']:.1f} px is {away:.1f} px from "
        f"where the calibration's images had it ({lo:.1f} to {hi:.1f} px), tolerance 6 px: the MAQ "
        "depends on where the marker sits in the crop")
    assert "records no marker offsets" not in captured.err
    # The tolerance option changes the verdict; the table gives the reason too.
    assert main(args + ["--max-marker-offset", "50"]) == 0
    wide = json.loads(capsys.readouterr().out)["estimates"][1]
    assert wide["measurable"] is True and wide["velocity_mps"] is not None
    assert abs(wide["velocity_mps"] - 0.6) > 0.06          # the wrong number the check withholds
    assert main(args[:-2] + ["-q"]) == 0
    assert "not measurable: marker offset" in capsys.readouterr().out
    assert main(args + ["--max-marker-offset", "-1"]) == 2
    assert "max_marker_offset_px must be a number >= 0" in capsys.readouterr().err


def test_old_model_without_offsets_loads_and_skips_the_offset_check(main, tmp_path, capsys):
    from blurmeter.sim import render_frame

    model = _rig_model(tmp_path)  # written before the offset check
    assert "marker_offset_px" not in json.loads(model.read_text())["training"]
    assert CalibrationModel.load(model).offset_span() is None
    frame = render_frame(0.6, seed=4).image[:, :, ::-1]
    cv2.imwrite(str(tmp_path / "a.png"), np.roll(frame, 40, axis=1))
    cv2.imwrite(str(tmp_path / "b.png"), frame)
    assert main(["estimate", str(tmp_path / "a.png"), str(tmp_path / "b.png"), "--model", str(model),
                 "--json", "-q"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["marker_offset_reference_px"] is None
    assert all(e["velocity_mps"] is not None for e in doc["estimates"])
    assert captured.err.count("records no marker offsets") == 1  # said once, not per image


def test_damaged_offset_record_is_refused(main, tmp_path, capsys):
    model = _rig_model(tmp_path, [1.0, 5.0, 9.0])
    doc = json.loads(model.read_text())
    assert doc["training"]["marker_offset_px"] == {"min": 1.0, "median": 5.0, "max": 9.0, "n": 3}
    doc["training"]["marker_offset_px"] = {"min": 9.0, "median": 5.0, "max": 1.0}
    model.write_text(json.dumps(doc))
    img = tmp_path / "f.png"
    cv2.imwrite(str(img), blurred_disc(20))
    assert main(["estimate", str(img), "--model", str(model), "-q"]) == 2
    err = capsys.readouterr().err
    assert "training.marker_offset_px must be" in err and "Traceback" not in err


@pytest.mark.parametrize("with_offsets", [True, False], ids=["model", "old-model"])
def test_a_crop_of_the_lcd_is_not_measurable_with_any_model(main, tmp_path, capsys, with_offsets):
    """Rolled 450 rows the crop holds the LCD panel: contrast passes on its dark pixels, the
    validity often lands in the band, and the ~1 px MAQ read as ~0.004 m/s ("extrapolated").
    The marker finder finds no dot there; the check needs no recorded offsets."""
    from blurmeter.sim import render_frame

    model = _rig_model(tmp_path, _centred_offsets() if with_offsets else None)
    paths = []
    for seed, gain in ((1, 0.8), (3, 1.0), (4, 1.0), (5, 1.0), (6, 1.2)):
        frame = np.clip(render_frame(0.5, seed=seed).image * gain, 0, 255).astype(np.uint8)
        paths.append(tmp_path / f"lcd-{seed}.png")
        cv2.imwrite(str(paths[-1]), np.roll(frame, -450, axis=0)[:, :, ::-1])
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), render_frame(0.5, seed=3).image[:, :, ::-1])
    assert main(["estimate", *map(str, paths), str(good), "--model", str(model), "--json", "-q"]) == 0
    captured = capsys.readouterr()
    *lcd, e_good = json.loads(captured.out)["estimates"]
    for e in lcd:
        assert e["maq_px"] is not None and e["marker_offset_px"] is None
        assert e["velocity_mps"] is None and e["measurable"] is False
        assert e["reason"].startswith("not measurable: the marker finder finds no marker in the crop")
    assert e_good["measurable"] is True and abs(e_good["velocity_mps"] - 0.5) < 0.1
    assert ("records no marker offsets" in captured.err) is not with_offsets
    # --max-marker-offset inf turns the check off with the offset check: the wrong number is back.
    assert main(["estimate", str(paths[1]), "--model", str(model), "--json", "-q",
                 "--max-marker-offset", "inf"]) == 0
    e = json.loads(capsys.readouterr().out)["estimates"][0]
    assert e["measurable"] is True and 0 <= e["velocity_mps"] < 0.05
