"""The estimator chooser: values with their unit per frame, models of another estimator, sessions."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from blurmeter.batch import estimator_record
from blurmeter.calibration import CalibrationModel, calibrate
from blurmeter.estimators import get_estimator
from blurmeter.imageio import read_image
from blurmeter.pipeline import PRESETS
from blurmeter.session import open_session

from .conftest import WAIT_MS
from .test_analysis_panels import _model_from, _open
from .test_session_panel import SESSION_WAIT_MS, _last_log, _ready


def _choose(qtbot, win, name):
    combo = win.pipeline_panel.estimator
    with qtbot.waitSignal(win.analysis.estimator_changed, timeout=WAIT_MS):
        combo.setCurrentIndex(combo.findData(name))
    assert win.analysis.estimator == name


def _blur_length_model(frames):
    est = get_estimator("blur-length")
    v, q = [], []
    for speed, paths in frames.items():
        for p in paths:
            v.append(speed)
            q.append(est.measure(read_image(p)).value)
    fit = calibrate(v, q, degree=2, max_velocity=None).full
    return CalibrationModel.from_fit(fit, PRESETS["reference"],
                                     estimator=estimator_record("blur-length")), v, q


def test_blur_length_chosen_in_the_pipeline_panel_shows_its_value_in_px_and_persists(
        make_window, qtbot, frames, settings):
    win = make_window()
    path = frames[0.4][0]
    fr = _open(qtbot, win, path)
    assert fr.reading.estimator == "maq" and not win.camera_panel.value.isVisible()
    _choose(qtbot, win, "blur-length")
    qtbot.waitUntil(lambda: win.camera_panel.shown.reading.estimator == "blur-length", timeout=WAIT_MS)
    fr = win.camera_panel.shown
    expected = get_estimator("blur-length").measure(read_image(path))
    assert fr.reading.unit == "px" and fr.reading.value == pytest.approx(expected.value, abs=1e-9)
    assert fr.reading.value == pytest.approx(0.4 * 70, abs=2.5)     # 70 px per m/s on the sim rig
    panel = win.camera_panel
    assert panel.value.isVisible() and panel.value.text() == f"blur-length {expected.value:.2f} px"
    assert f"MAQ {fr.result.maq:.2f}" in panel.maq.text()            # the MAQ overlay stays
    # The session panel's plan editor shows the same choice, and a plan takes it.
    form = win.session_panel.estimator
    assert form.currentData() == "blur-length"
    assert win.session_panel.plan().estimator == "blur-length"
    win.close()
    win2 = make_window(settings=settings)
    assert win2.analysis.estimator == "blur-length"
    assert win2.pipeline_panel.estimator.currentData() == "blur-length"


def test_a_frame_blur_length_cannot_measure_says_so_with_the_reason(make_window, qtbot, frames, tmp_path):
    win = make_window()
    _choose(qtbot, win, "blur-length")
    flat = tmp_path / "flat.png"
    cv2.imwrite(str(flat), np.full((1000, 1000, 3), 200, np.uint8))
    fr = _open(qtbot, win, flat)
    assert not fr.reading.measurable
    assert win.camera_panel.value.text() == "blur-length NOT MEASURABLE"
    assert f"blur-length: not measurable: {fr.reading.reason}" in win.camera_panel.note.text()


def test_a_model_of_another_estimator_gives_a_note_never_a_number(make_window, qtbot, frames, tmp_path):
    win = make_window()
    _choose(qtbot, win, "blur-length")
    maq_model, _, _ = _model_from(frames)
    # Loading a maq model switches the chooser to maq (and says so)...
    with qtbot.waitSignal(win.analysis.model_changed, timeout=WAIT_MS):
        win.analysis.load_model(maq_model.save(tmp_path / "maq.json"))
    assert win.analysis.estimator == "maq" and win.pipeline_panel.estimator.currentData() == "maq"
    win.log_panel.refresh()
    assert win.log_panel.count(contains="estimator switched from blur-length to maq") == 1
    fr = _open(qtbot, win, frames[0.6][0])
    assert fr.estimate is not None and fr.estimate.velocity_mps == pytest.approx(0.6, abs=0.08)
    # ... and choosing blur-length afterwards gives the reason, not a speed.
    _choose(qtbot, win, "blur-length")
    qtbot.waitUntil(lambda: win.camera_panel.shown.reading.estimator == "blur-length", timeout=WAIT_MS)
    panel = win.camera_panel
    assert panel.shown.estimate is None
    assert panel.range_flag.text() == "MISMATCH" and "m/s" not in panel.velocity.text()
    assert "calibrated on maq values, not blur-length values" in panel.note.text()
    assert not win.calibration_panel.estimate_files([frames[0.4][0]])
    assert "calibrated on maq values" in win.calibration_panel.message.text()

    # A blur-length model estimates from blur-length values, with its unit on the plot.
    bl_model, v, q = _blur_length_model(frames)
    with qtbot.waitSignal(win.analysis.model_changed, timeout=WAIT_MS):
        win.analysis.load_model(bl_model.save(tmp_path / "bl.json"))
    fr = _open(qtbot, win, frames[0.6][1])
    assert fr.estimate is not None and fr.estimate.velocity_mps == pytest.approx(0.6, abs=0.03)
    assert panel.range_flag.text() == "IN RANGE"
    assert "blur-length" in win.calibration_panel.model_label.text()
    assert win.calibration_panel.plot.getAxis("left").labelText == "blur-length"
    assert win.calibration_panel.plot.getAxis("left").labelUnits == "px"


def test_calibration_panel_fits_and_saves_another_estimators_values(make_window, qtbot, frames, tmp_path):
    win = make_window()
    panel = win.calibration_panel
    _, v, q = _blur_length_model(frames)
    rec = estimator_record("laplacian")   # a score: the axis says so
    with qtbot.waitSignal(panel.fitted, timeout=WAIT_MS):
        panel.set_data(v, q, None, pipeline=PRESETS["reference"], source="test",
                       estimator=estimator_record("blur-length"))
    assert panel.plot.getAxis("left").labelText == "blur-length"
    qtbot.waitUntil(lambda: panel.table.rowCount() == 4, timeout=WAIT_MS)
    panel.table.selectRow(2)
    saved = CalibrationModel.load(panel.save_model(tmp_path / "m.json", use=False))
    assert saved.estimator["name"] == "blur-length" and saved.estimator["unit"] == "px"
    assert saved.maq_range_px[1] == pytest.approx(max(q), abs=1.0)
    panel.set_data(v, q, None, estimator=rec)
    assert panel.plot.getAxis("left").labelUnits == "score"


def test_a_blur_length_session_from_the_window_fits_its_values(make_window, qtbot, tmp_path):
    plan = ('name = "gui-bl"\nlevels = [0.3, 0.6]\nper_level = 1\ndegree = 1\nestimator = "blur-length"\n'
            "[rig]\nfocus_ms = 50\nrelease_ms = 20\n")
    win = make_window()
    _ready(qtbot, win, tmp_path, plan_text=plan)
    assert win.analysis.estimator == "blur-length"      # the loaded plan chose it
    assert win.session_panel.run()
    qtbot.waitUntil(lambda: win.session.current_state in ("finished", "failed"), timeout=SESSION_WAIT_MS)
    assert win.session.current_state == "finished", _last_log(win)
    with open_session(win.session.folder) as view:
        caps = view.captures()
        assert view.model().estimator["name"] == "blur-length"
    assert [c.estimator for c in caps] == ["blur-length"] * 2
    table = win.session_panel.table
    qtbot.waitUntil(lambda: table.rowCount() == 2, timeout=WAIT_MS)
    assert not table.isColumnHidden(6) and table.horizontalHeaderItem(6).text() == "blur-length px"
    assert [table.item(r, 6).text() for r in range(2)] == [f"{c.value:.2f}" for c in caps]
    cal = win.calibration_panel
    qtbot.waitUntil(lambda: cal.fits is not None and len(cal.fits.maq) == 2, timeout=WAIT_MS)
    assert list(cal.fits.maq) == pytest.approx([c.value for c in caps])
    assert cal.plot.getAxis("left").labelText == "blur-length"


def test_a_loaded_plans_estimator_and_its_params_are_the_windows_until_changed(make_window, qtbot, frames,
                                                                                tmp_path):
    win = make_window()
    plan = tmp_path / "plan.toml"
    plan.write_text('estimator = "blur-length"\n[estimator_params]\nmax_frequency = 0.2\n', encoding="utf-8")
    assert win.session_panel.load_plan(plan)
    assert win.analysis.estimator == "blur-length" and win.analysis.estimator_params == {"max_frequency": 0.2}
    assert win.pipeline_panel.estimator.currentData() == "blur-length"
    path = frames[0.6][0]
    fr = _open(qtbot, win, path)
    own = get_estimator("blur-length", max_frequency=0.2).measure(read_image(path)).value
    default = get_estimator("blur-length").measure(read_image(path)).value
    assert own != default and fr.reading.value == pytest.approx(own, abs=1e-9)
    assert win.session_panel.plan().estimator_params == {"max_frequency": 0.2}
    # Another estimator chosen: the params belonged to blur-length and go with it.
    _choose(qtbot, win, "cepstrum")
    assert win.session_panel.plan().estimator == "cepstrum" and win.session_panel.plan().estimator_params == {}


def test_a_model_of_an_older_estimator_revision_is_refused_with_the_message(make_window, qtbot, tmp_path):
    from blurmeter.calibration import fit_inverse

    v = np.repeat([0.0, 0.3, 0.6, 0.9], 2)
    x = np.repeat([0.0, 21.0, 42.0, 63.0], 2) + np.tile([-0.3, 0.3], 4)
    est = {"name": "blur-length", "unit": "px", "params": get_estimator("blur-length").params()}  # no revision: 1
    path = CalibrationModel.from_fit(fit_inverse(v, x, 1), PRESETS["reference"], estimator=est).save(
        tmp_path / "old.json")
    win = make_window()
    with qtbot.waitSignal(win.analysis.error, timeout=WAIT_MS) as blocker:
        assert win.analysis.load_model(path) is None
    assert "made with blur-length revision 1; this blurmeter's blur-length is revision 8" in blocker.args[0]
    assert win.analysis.model is None
    assert "revision 1" in win.statusBar().currentMessage()
