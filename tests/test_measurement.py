"""One measure() and one estimate_with_model() for every entry point (issue 15, items 4-6).

The scenes are the project's simulated dot composited into what real rigs put around it
(tests/_outside_scene.py): a card on a dark wall, the rod, a shadow, an LCD module below.
"""

import json
import math

import numpy as np
import pytest

from blurmeter import estimate_with_model, measure
from blurmeter.batch import ImageRecord, judge_records, model_from_records, summarize
from blurmeter.calibration import CalibrationModel, calibrate
from blurmeter.estimators import ESTIMATORS
from blurmeter.measurement import Measurement
from blurmeter.pipeline import MeasurabilityOptions, find_marker, resolve_options
from ._outside_scene import _sim, card_frame

BIG_CARD = (330, 340)   # half-size px: the card fills the paper's 401 px crop


# -- item 5: a marker finder that finds the marker --------------------------------------------

@pytest.mark.parametrize("velocity", [0.0, 0.5, 1.0])
@pytest.mark.parametrize("shift", [(0, 0), (20, -8), (-13, 20)])
def test_the_finder_finds_the_dot_on_a_card_against_a_dark_wall_not_the_lcd(velocity, shift):
    # The first finder took the darkest compact blob below half the frame's median: here the
    # wall is the median, and it returned the LCD's bezel 480 px below the dot.
    image, (x, y) = card_frame(velocity, seed=3, shift=shift)
    fx, fy = find_marker(image)
    assert math.hypot(fx - 1 - x, fy - 1 - y) <= 3.0


def test_auto_crop_follows_the_dot_on_a_dark_wall():
    opts = resolve_options("reference", crop_center="auto")
    boxes = []
    for dx, dy in ((0, 0), (20, -8), (-20, 8)):
        m = measure(card_frame(0.4, seed=5, shift=(dx, dy), card_half=BIG_CARD)[0], opts)
        assert m.measurable, m.reason
        boxes.append((m.analysis.crop.left - dx, m.analysis.crop.top - dy))
    # The crop moves with the frame (today it moved ~480 px down, onto the LCD).
    assert max(abs(a - b) for box in boxes for a, b in zip(box, boxes[0])) <= 1


def test_a_crop_without_a_round_dark_marker_is_not_measurable_for_every_estimator():
    # The fixed crop lands on the LCD module (the frame 330 px off): a dark rectangle with
    # enough contrast, that the first finder took for a compact blob.
    image, _ = card_frame(0.6, seed=3, shift=(0, -330))
    for name in ESTIMATORS:
        m = measure(image, None, name)
        assert not m.measurable, name
        assert "finds no marker" in m.reason or not math.isfinite(m.value), (name, m.reason)
    m = measure(image, None, "maq")
    assert math.isfinite(m.maq) and "finds no marker in the crop" in m.reason


def test_batch_refuses_the_crop_without_a_marker(tmp_path):
    opts = resolve_options("reference")
    # Frames the other tests rendered (the scenes are cached): four speeds, the LCD crop at 0.6.
    good = [ImageRecord.of_measurement(measure(card_frame(v, seed=s, card_half=BIG_CARD)[0], opts),
                                       f"{v}.png", v)
            for v, s in ((0.0, 4), (0.3, 4), (0.4, 5), (0.6, 4))]
    lcd = ImageRecord.of_measurement(measure(card_frame(0.6, seed=3, shift=(0, -330))[0], opts),
                                     "lcd.png", 0.6)
    judge_records(good + [lcd])
    assert all(r.measurable for r in good)
    assert lcd.measurable is False and "finds no marker" in lcd.reason


def test_analyze_json_says_not_measurable_for_the_lcd_crop(tmp_path, capsys):
    import cv2

    from blurmeter.cli import main

    path = tmp_path / "lcd.png"
    cv2.imwrite(str(path), card_frame(0.6, seed=3, shift=(0, -330))[0][:, :, ::-1])
    assert main(["analyze", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (entry,) = doc["images"]
    assert entry["measurable"] is False and "finds no marker" in entry["measurability"]


# -- item 4: the marker alone ------------------------------------------------------------------

@pytest.mark.parametrize("velocity", [0.0, 0.3, 0.6])
def test_maq_says_no_where_the_crop_holds_the_card_edges_and_yes_on_a_large_card(velocity):
    small = measure(card_frame(velocity, seed=4)[0])
    big = measure(card_frame(velocity, seed=4, card_half=BIG_CARD)[0])
    plain = measure(_sim(velocity, 4).image)
    assert not small.measurable
    if math.isfinite(small.maq):             # the pipeline gives a number that is not the marker's
        assert "holds more than the marker" in small.reason
    assert small.facts.marker_clutter > 0.1
    assert big.measurable and plain.measurable
    assert big.facts.marker_clutter == pytest.approx(0.0, abs=0.005)
    # An estimator that does not need the marker alone is not refused for it.
    assert measure(card_frame(velocity, seed=4)[0], None, "blur-length").reason.find(
        "holds more than the marker") < 0


def test_the_clutter_check_is_an_option():
    image = card_frame(0.0, seed=4)[0]
    off = MeasurabilityOptions(max_clutter=math.inf)
    assert measure(image, measurability=off).measurable
    assert not measure(image).measurable


# -- item 6: guards that know the speed --------------------------------------------------------

def _sweep_model(opts):
    """A maq model of a simulated sweep, made as batch + calibrate make it."""
    records = []
    for v in np.round(np.arange(0.0, 0.71, 0.1), 1):
        m = measure(_sim(float(v), 4).image, opts)
        records.append(ImageRecord.of_measurement(m, f"{v}.png", float(v)))
    judge_records(records)
    fit = calibrate([r.velocity for r in records], [r.reading if r.usable else math.nan for r in records],
                    degree=2, valid=[r.valid_maq for r in records]).full
    return model_from_records(fit, opts, records, source="test"), opts


@pytest.fixture(scope="module")
def sweep_model():
    return _sweep_model(resolve_options("reference"))


@pytest.fixture(scope="module")
def trailing_sweep_model():
    """The offset measured at the smear's trailing end (``crop_auto="trailing-end"``), which
    moves with the blur on the fixed crop."""
    return _sweep_model(resolve_options("reference", crop_auto="trailing-end"))


@pytest.mark.parametrize("which", ["sweep_model", "trailing_sweep_model"])
def test_a_resting_dot_shifted_20_px_is_refused_or_read_as_rest(which, request):
    model, opts = request.getfixturevalue(which)
    frame = _sim(0.0, 3).image
    for dx in (20, -20):
        m = measure(np.roll(frame, dx, axis=1), opts, model=model)
        judged = estimate_with_model(m, model)
        # The pooled span (every speed's offsets) let it through as ~0.36 m/s.
        assert (not judged.measurable) or judged.estimate.velocity_mps < 0.05, judged
    # Unshifted it is measured (the guard is not what refuses the shifted ones' speed).
    judged = estimate_with_model(measure(frame, opts, model=model), model)
    assert judged.measurable, judged.reason


def test_the_offset_reference_follows_the_speed(sweep_model, trailing_sweep_model):
    # The dot's centre at mid-exposure (the default anchor) stays where the trigger put it at
    # every speed: one narrow band whatever the speed.
    centred = sweep_model[0].offset_trend()
    assert centred is not None and abs(centred.slope_px_per_mps) < 2
    assert max(abs(x) for x in sweep_model[0].offset_band(0.0) + sweep_model[0].offset_band(0.7)) < 3
    model, _ = trailing_sweep_model
    trend = model.offset_trend()
    assert trend is not None and trend.slope_px_per_mps > 5   # the trailing end moves with the blur
    lo0, hi0 = model.offset_band(0.0)
    lo7, hi7 = model.offset_band(0.7)
    assert hi0 < lo7                     # the bands of rest and of 0.7 m/s do not overlap
    saved = CalibrationModel.from_dict(json.loads(json.dumps(model.to_dict())))
    assert saved.offset_band(0.35) == pytest.approx(model.offset_band(0.35))


def _score_model(name):
    cls = ESTIMATORS[name]
    # v = 0.8 - 0.02 q, calibrated 10..40 <-> 0.6..0 m/s (a score that falls with the blur).
    # 8 lies 7 % of the span beyond it (given, flagged); 0 lies 33 % beyond it (refused);
    # 40.5 reads -0.01 m/s, inside its 95 % interval; 60 reads -0.4 m/s.
    return CalibrationModel([0.8, -0.02], (10.0, 40.0), (0.0, 0.6), resolve_options("reference"),
                            residual_sd_mps=0.01, cv_rmse_mps=0.01,
                            metrics={"n_levels": 7, "fit_maq_px": [10, 15, 20, 25, 30, 35, 40]},
                            estimator={"name": name, "unit": cls.unit, "revision": cls.revision})


@pytest.mark.parametrize("name", list(ESTIMATORS))
@pytest.mark.parametrize("value, given", [(25.0, True), (8.0, True), (0.0, False), (600.0, False),
                                          (-5.0, False), (40.5, True), (60.0, False)])
def test_an_impossible_speed_is_not_measurable_for_every_estimator(name, value, given):
    model = _score_model(name)
    m = Measurement(name, model.estimator["unit"], value=value, measurable=True)
    judged = estimate_with_model(m, model)
    assert judged.measurable is given, judged.reason
    if given:
        assert math.isfinite(judged.estimate.velocity_mps)
    else:
        assert judged.estimate is None and "not measurable" in judged.reason


def test_below_zero_by_more_than_its_interval_is_refused():
    model = _score_model("laplacian")
    # 41 -> -0.02 m/s (inside 2 sigma of 0.01: given); 42.5 -> -0.05 m/s (refused)
    near = estimate_with_model(Measurement("laplacian", "score", value=41.0, measurable=True), model)
    far = estimate_with_model(Measurement("laplacian", "score", value=42.5, measurable=True), model)
    assert near.measurable and near.estimate.velocity_mps < 0
    assert not far.measurable and "below zero" in far.reason


def test_refusals_are_counted_as_results_csv_shows_them():
    # An estimator's own refusal is a NaN value with measurable=no: it was counted nowhere.
    recs = [ImageRecord(path=f"{i}.png", velocity=0.1 * (i % 5), estimator="cepstrum",
                        value=(10.0 + i % 5) if i % 3 else math.nan, marker_contrast=150.0,
                        reason="" if i % 3 else "not measurable: no cepstral peak")
            for i in range(15)]
    summary = summarize(recs, degree=1)
    flagged = sum(1 for r in recs if r.measurable is False)
    assert flagged == 5
    assert summary["not_measurable"] == 5 and summary["refused"] == 5
    assert summary["refusals"]["cepstrum"] == {"images": 15, "measurable": 10, "refused": 5,
                                               "failed": 0, "no_maq": 0, "not_measurable": 5}


# -- the project's varied rig (blurmeter.sim.VARIED_SCENE) ----------------------------------

@pytest.mark.parametrize("velocity, seed", [(0.3, 2), (0.8, 7), (1.0, 8)])
def test_the_finder_finds_the_dot_of_the_varied_rig(velocity, seed):
    from blurmeter.sim import render_frame
    from blurmeter.sim.varied import VARIED_SCENE

    frame = render_frame(velocity, seed=seed, scene=VARIED_SCENE)
    fx, fy = find_marker(frame.image)
    assert math.hypot(fx - 1 - frame.marker_xy[0], fy - 1 - frame.marker_xy[1]) <= 3.0
    m = measure(frame.image)
    if m.facts.marker_clutter > 0.02:
        # This draw's card is small: its edges are in the crop, and maq says so.
        assert not m.measurable and "holds more than the marker" in m.reason
    else:
        assert "holds more than the marker" not in m.reason
