"""Camera, pipeline, calibration and log panels against real analyses of simulated frames."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PySide6 import QtCore

from blurmeter.calibration import CalibrationModel, calibrate
from blurmeter.imageio import read_image
from blurmeter.pipeline import PRESETS, analyze

from .conftest import WAIT_MS


def _open(qtbot, win, path):
    """Open an image and wait until the camera panel has drawn it."""
    with qtbot.waitSignal(win.analysis.analysed, timeout=WAIT_MS):
        win.analysis.open_image(path)
    qtbot.waitUntil(lambda: win.camera_panel.shown is not None
                    and win.camera_panel.shown.label == path.name, timeout=WAIT_MS)
    return win.camera_panel.shown


def test_frame_shows_crop_overlay_and_maq(make_window, qtbot, frames):
    win = make_window()
    path = frames[0.4][0]
    fr = _open(qtbot, win, path)
    expected = analyze(read_image(path))
    assert fr.result.maq == pytest.approx(expected.maq, rel=0, abs=1e-12)
    panel = win.camera_panel
    rect = panel.crop_rect.rect()
    box = expected.crop
    assert (rect.x(), rect.y(), rect.width(), rect.height()) == (box.left, box.top, box.width, box.height)
    assert panel.crop_rect.isVisible()
    # The overlay drawn is the crop (enlarged) plus legend, in colour, not the raw frame.
    shown = panel.overlay_item.image
    assert shown.shape[1] >= box.width and shown.ndim == 3
    assert np.any(shown[..., 1] > shown[..., 0] + 100)  # green MAQ segments are present
    assert f"MAQ {expected.maq:.2f}" in panel.maq.text()
    assert f"MAQ {expected.valid['maq']:.2f}" in panel.valid.text()
    assert "no calibration loaded" in panel.velocity.text()


def test_pipeline_option_change_reanalyses_and_reset(make_window, qtbot, frames):
    win = make_window()
    path = frames[0.6][0]
    before = _open(qtbot, win, path).result
    tree = win.pipeline_panel.params
    assert {p.name() for p in tree.children()} == set(PRESETS["reference"].to_dict())

    # theta 0.5 px: nearly every |q| is implausible, so fewer rows survive.
    with qtbot.waitSignal(win.analysis.analysed, timeout=WAIT_MS):
        tree.child("theta").setValue(0.5)
    qtbot.waitUntil(lambda: win.camera_panel.shown.result.options.theta == 0.5, timeout=WAIT_MS)
    after = win.camera_panel.shown.result
    ref = analyze(read_image(path), options=PRESETS["reference"].replace(theta=0.5))
    assert after.valid["maq"] == pytest.approx(ref.valid["maq"])
    assert after.valid["maq"] < before.valid["maq"]
    assert "theta" in win.pipeline_panel.status.text()

    # An invalid value is refused by name and changes nothing.
    tree.child("crop_size").setValue("abc")
    assert "crop_size" in win.pipeline_panel.status.text()
    assert win.analysis.options.theta == 0.5

    with qtbot.waitSignal(win.analysis.analysed, timeout=WAIT_MS):
        win.pipeline_panel.reset_button.click()
    assert win.analysis.options == PRESETS["reference"]
    assert tree.child("theta").value() == 60.0 and tree.child("crop_size").value() == "401"
    qtbot.waitUntil(lambda: win.camera_panel.shown.result.options.theta == 60.0, timeout=WAIT_MS)
    assert win.camera_panel.shown.result.maq == pytest.approx(before.maq, abs=1e-12)


def test_choosing_a_preset_applies_it(make_window, qtbot, frames):
    win = make_window()
    _open(qtbot, win, frames[0.4][0])
    with qtbot.waitSignal(win.analysis.analysed, timeout=WAIT_MS):
        win.pipeline_panel.params.child("preset").setValue("paper-text")
    assert win.analysis.options == PRESETS["paper-text"]
    assert win.pipeline_panel.params.child("theta").value() == 30.0


def _model_from(frames, options=PRESETS["reference"]):
    v, q = [], []
    for speed, paths in frames.items():
        for p in paths:
            v.append(speed)
            q.append(analyze(read_image(p), options=options).maq)
    fit = calibrate(v, q, degree=2, max_velocity=None).full
    return CalibrationModel.from_fit(fit, options), v, q


def test_model_gives_velocity_estimate_in_camera_panel(make_window, qtbot, frames, tmp_path):
    win = make_window()
    model, _, _ = _model_from(frames)
    path = model.save(tmp_path / "model.json")
    with qtbot.waitSignal(win.analysis.model_changed, timeout=WAIT_MS):
        win.analysis.load_model(path)
    fr = _open(qtbot, win, frames[0.6][1])
    assert fr.estimate is not None and fr.estimate.in_range
    assert fr.estimate.velocity_mps == pytest.approx(0.6, abs=0.08)
    assert f"v = {fr.estimate.velocity_mps:.3f}" in win.camera_panel.velocity.text()
    assert win.camera_panel.range_flag.text() == "IN RANGE"

    # Other pipeline settings than the model's: no number, the reason instead.
    with qtbot.waitSignal(win.analysis.analysed, timeout=WAIT_MS):
        win.pipeline_panel.params.child("theta").setValue(30.0)
    qtbot.waitUntil(lambda: win.camera_panel.shown.result.options.theta == 30.0, timeout=WAIT_MS)
    assert win.camera_panel.shown.estimate is None
    assert win.camera_panel.range_flag.text() == "MISMATCH"
    assert "theta" in win.camera_panel.note.text()


def _cli_estimate(capsys, path, model_path):
    import json

    from blurmeter.cli import main

    capsys.readouterr()
    assert main(["estimate", str(path), "--model", str(model_path), "--json", "-q"]) == 0
    return json.loads(capsys.readouterr().out)["estimates"][0]


def test_options_newer_than_a_model_take_its_value_as_in_estimate(make_window, qtbot, frames,
                                                                  tmp_path, capsys):
    # The auto crop's registration (crop_auto) exists since a later version and its default is
    # not its legacy value: `blurmeter estimate` measures with the model's recorded value, and the
    # window must too, instead of refusing until the operator changes the option.
    import json

    auto = PRESETS["reference"].replace(crop_center="auto")
    win = make_window()
    image = frames[0.6][1]
    cases = []
    # A model recorded with trailing-end, the window at centroid.
    model, _, _ = _model_from(frames, auto.replace(crop_auto="trailing-end"))
    cases.append((model.save(tmp_path / "trailing.json"), "centroid", "trailing-end"))
    # A model written before crop_auto existed: its legacy value (centroid), the window at today's
    # default (trailing-end).
    model, _, _ = _model_from(frames, auto.replace(crop_auto="centroid"))
    legacy = model.save(tmp_path / "legacy.json")
    doc = json.loads(legacy.read_text())
    del doc["pipeline"]["options"]["crop_auto"]
    doc["pipeline"].get("crop", {}).pop("crop_auto", None)
    legacy.write_text(json.dumps(doc))
    cases.append((legacy, "trailing-end", "centroid"))
    for model_path, window_value, model_value in cases:
        win.analysis.set_options(auto.replace(crop_auto=window_value))
        with qtbot.waitSignal(win.analysis.model_changed, timeout=WAIT_MS):
            win.analysis.load_model(model_path)
        said = win.log_panel.count(contains=f"model's crop_auto={model_value}")
        fr = _open(qtbot, win, image)
        cli = _cli_estimate(capsys, image, model_path)
        assert cli["error"] is None and math.isfinite(cli["velocity_mps"])
        assert fr.result.options.crop_auto == model_value and fr.adopted == {"crop_auto": model_value}
        assert fr.result.maq == pytest.approx(cli["maq_px"], rel=1e-12)
        assert fr.estimate is not None
        assert fr.estimate.velocity_mps == pytest.approx(cli["velocity_mps"], rel=1e-12)
        assert fr.estimate.uncertainty_mps == pytest.approx(cli["uncertainty_mps"], rel=1e-12)
        assert win.camera_panel.range_flag.text() in ("IN RANGE", "EXTRAPOLATED")
        assert f"model's crop_auto={model_value}" in win.camera_panel.note.text()
        assert win.analysis.options.crop_auto == window_value  # the operator's choice is kept
        # Said once in the log, not once per frame.
        fr = _open(qtbot, win, frames[0.4][0])
        assert fr.estimate is not None
        win.log_panel.refresh()
        assert win.log_panel.count(contains=f"model's crop_auto={model_value}") == said + 1

    # Any other difference still refuses, naming its key and not the adopted one.
    with qtbot.waitSignal(win.analysis.analysed, timeout=WAIT_MS):
        win.analysis.set_options(win.analysis.options.replace(theta=30.0))
    qtbot.waitUntil(lambda: win.camera_panel.shown.result.options.theta == 30.0, timeout=WAIT_MS)
    assert win.camera_panel.shown.estimate is None
    assert win.camera_panel.range_flag.text() == "MISMATCH"
    refusal = [line for line in win.camera_panel.note.text().splitlines() if "other pipeline" in line]
    assert refusal == ["model made with other pipeline settings (options.theta): no estimate"]


def test_a_frame_without_a_marker_gets_no_speed_in_the_window(make_window, qtbot, frames, tmp_path):
    # The window must refuse what `blurmeter estimate` refuses: pure noise has a MAQ (~20 px) that
    # the model would turn into a plausible speed.
    import cv2

    win = make_window()
    model, _, _ = _model_from(frames)
    with qtbot.waitSignal(win.analysis.model_changed, timeout=WAIT_MS):
        win.analysis.load_model(model.save(tmp_path / "model.json"))
    noise = tmp_path / "noise.png"
    cv2.imwrite(str(noise), np.random.default_rng(0).integers(0, 256, (1600, 900, 3), dtype=np.uint8))
    fr = _open(qtbot, win, noise)
    assert math.isfinite(fr.result.maq) and fr.result.maq > 5       # the pipeline still measures
    assert fr.estimate is None
    assert win.camera_panel.range_flag.text() == "NOT MEASURABLE"
    assert "not measurable: no marker in the crop" in win.camera_panel.note.text()
    assert "m/s" not in win.camera_panel.velocity.text()
    # A marked frame right after still gets its speed.
    fr = _open(qtbot, win, frames[0.4][0])
    assert fr.estimate is not None and fr.estimate.velocity_mps == pytest.approx(0.4, abs=0.08)
    assert win.camera_panel.range_flag.text() == "IN RANGE"


def test_calibration_panel_fits_saves_and_estimates(make_window, qtbot, frames, tmp_path):
    win = make_window()
    panel = win.calibration_panel
    _, v, q = _model_from(frames)
    with qtbot.waitSignal(panel.fitted, timeout=WAIT_MS):
        panel.set_data(v, q, None, pipeline=PRESETS["reference"], source="test")
    qtbot.waitUntil(lambda: panel.table.rowCount() == 4, timeout=WAIT_MS)
    expected = calibrate(v, q, degree=2, max_velocity=0.7)
    # Row 0 is degree 2 restricted to 0.7 m/s: 3 levels (0.2, 0.4, 0.6), values as calibrate() gives.
    assert panel.table.item(0, 1).text() == "3"
    # ... an exact fit (3 coefficients, 3 level means): R² and RMSE would be 1 and 0, not shown.
    assert panel.table.item(0, 3).text() == "exact" and panel.table.item(0, 4).text() == "—"
    assert panel.table.item(0, 6).text() == f"{expected.restricted.cv_rmse:.4f}"
    assert panel.table.item(2, 3).text() == f"{expected.full.r2:.4f}"  # 4 levels: a real fit
    xs, ys = panel.curves[(2, "full")].getData()
    assert np.allclose(xs, expected.full.predict(ys))
    mx, my = panel.means.getData()
    assert sorted(np.round(mx, 6)) == [0.2, 0.4, 0.6, 0.8]
    # Degree 3 on 3 restricted levels cannot be fitted: the row says why instead of numbers.
    assert panel.table.item(1, 1).text() == "—"

    panel.table.selectRow(2)  # degree 2, full range
    out = panel.save_model(tmp_path / "m.json")
    assert out is not None and win.analysis.model is not None
    saved = CalibrationModel.load(out)
    assert np.allclose(saved.coefficients, expected.full.coefficients)

    assert panel.estimate_files([frames[0.4][0], tmp_path / "missing.png"])
    qtbot.waitUntil(lambda: panel.estimates.rowCount() == 2, timeout=WAIT_MS)
    assert float(panel.estimates.item(0, 2).text()) == pytest.approx(0.4, abs=0.08)
    assert "cannot read" in panel.estimates.item(1, 4).text()


def test_log_highlights_faults(make_window, qtbot):
    win = make_window()
    log = win.log_panel
    log.add("rig", "info", "connected")
    log.add("rig", "fault", "rig fault STALL")
    qtbot.waitUntil(lambda: log.table.topLevelItemCount() == 2, timeout=WAIT_MS)
    fault = log.table.topLevelItem(1)
    assert fault.text(2) == "FAULT" and fault.text(3) == "rig fault STALL"
    assert fault.background(3).color().red() == 255 and fault.background(3).color().green() < 200
    assert log.table.topLevelItem(0).background(3).style() == QtCore.Qt.NoBrush  # info: plain
    log.problems_only.setChecked(True)
    assert log.table.topLevelItem(0).isHidden() and not fault.isHidden()


def test_log_save_that_cannot_write_says_why_and_loses_nothing(make_window, qtbot, tmp_path,
                                                               monkeypatch):
    import errno
    from pathlib import Path

    from PySide6 import QtWidgets

    from blurmeter.gui import log_panel as log_module

    win = make_window()
    log = win.log_panel
    log.add("rig", "info", "connected")
    log.add("rig", "fault", "rig fault STALL")
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    unwritable = blocker / "log.txt"  # its folder is a file: no one (root included) can write it
    monkeypatch.setattr(log_module.dialogs, "save_file", lambda *a, **k: str(unwritable))
    save = next(b for b in log.findChildren(QtWidgets.QPushButton) if b.text().startswith("Save"))
    save.click()  # the operator's path: an error here went to the internal-error handler
    assert not unwritable.exists()
    assert log.message.text().startswith(f"log not saved to {unwritable}: Not a directory")
    assert log.message.styleSheet() == "color: #c00000"
    assert log.count("error", f"log not saved to {unwritable}") == 1
    assert log.count(contains="internal error") == 0

    # A disk that fills up mid-write: the log already there is left whole, no temporary file stays.
    good = tmp_path / "log.txt"
    good.write_text("yesterday's log\n")
    real = Path.write_text

    def full(self, text, *a, **k):
        real(self, text[:10], *a, **k)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full)
    assert log.save(good) is False
    monkeypatch.setattr(Path, "write_text", real)
    assert good.read_text() == "yesterday's log\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "log.txt"]
    assert "No space left on device" in log.message.text()

    # Nothing was lost: saved elsewhere, every entry is there, the failures included.
    assert log.save(good) is True
    lines = good.read_text().splitlines()
    assert [line.split("\t")[1:3] for line in lines] == [["rig", "info"], ["rig", "fault"],
                                                        ["log", "error"], ["log", "error"]]
    assert lines[1].endswith("rig fault STALL")
    assert log.message.text() == "saved 4 entries to log.txt" and log.message.styleSheet() == ""


def test_layout_and_choices_persist(make_window, qtbot, settings):
    win = make_window()
    win.rig_panel.set_port("sim://?speedup=7")
    win.camera_panel.source.setEditText("folder:/tmp/x")
    win.docks["log"].setFloating(True)
    win.close()
    win2 = make_window(settings=settings)
    assert win2.rig_panel.port_url() == "sim://?speedup=7"
    assert win2.camera_panel.source.currentText() == "folder:/tmp/x"
    assert win2.docks["log"].isFloating()
    assert math.isfinite(win2.width())


def test_every_option_has_its_description_as_tooltip(make_window):
    from blurmeter.gui.pipeline_panel import option_help

    helps = option_help()
    assert "plausibility threshold" in helps["theta"] and "D1" in helps["theta"]
    # slow_window and fast_window share one entry in the docstring.
    assert helps["slow_window"] == helps["fast_window"] and "Trend-line" in helps["slow_window"]
    win = make_window()
    missing = [p.name() for p in win.pipeline_panel.params.children()
               if p.name() != "preset" and not p.opts.get("tip")]
    assert missing == []


def test_dropped_images_are_estimated_and_model_and_plan_are_remembered(make_window, qtbot, frames,
                                                                          tmp_path, settings):
    win = make_window()
    model, _, _ = _model_from(frames)
    mpath = model.save(tmp_path / "model.json")
    win.analysis.load_model(mpath)
    plan = tmp_path / "plan.toml"
    plan.write_text('name = "remember"\nlevels = [0.3, 0.5]\nper_level = 3\ndegree = 1\n', encoding="utf-8")
    assert win.session_panel.load_plan(plan)
    win.open_paths([frames[0.2][0], frames[0.8][1], tmp_path / "notes.txt"])
    panel = win.calibration_panel
    qtbot.waitUntil(lambda: panel.estimates.rowCount() == 2, timeout=WAIT_MS)
    assert [panel.estimates.item(r, 0).text() for r in range(2)] == [frames[0.2][0].name, frames[0.8][1].name]
    assert float(panel.estimates.item(0, 2).text()) == pytest.approx(0.2, abs=0.08)
    qtbot.waitUntil(lambda: win.camera_panel.shown is not None
                    and win.camera_panel.shown.label == frames[0.8][1].name, timeout=WAIT_MS)
    win.close()
    win2 = make_window(settings=settings)
    qtbot.waitUntil(lambda: win2.analysis.model is not None, timeout=WAIT_MS)
    assert win2.analysis.model_path == mpath
    assert win2.session_panel.name.text() == "remember" and win2.session_panel.per_level.value() == 3
