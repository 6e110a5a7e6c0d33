"""Sessions from the window against sim://: run to completion, browse, unplug, close mid-run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from blurmeter.calibration import CalibrationModel
from blurmeter.session import open_session

from .conftest import WAIT_MS

PLAN = '''
name = "gui-test"
levels = [0.2, 0.4, 0.6, 0.8]
per_level = 2

[rig]
focus_ms = 50
release_ms = 20

[camera]
exposure_s = 0.0166667
'''

SESSION_WAIT_MS = 300000


def _last_log(win, n=8):
    win.log_panel.refresh()
    return [f"{e.source} {e.level}: {e.text}" for e in win.log_panel.entries[-n:]]


def _ready(qtbot, win, tmp_path, url="sim://?speedup=max&seed=1", plan_text=PLAN):
    plan = tmp_path / "plan.toml"
    plan.write_text(plan_text, encoding="utf-8")
    assert win.session_panel.load_plan(plan)
    win.session.root = str(tmp_path / "runs")
    win.camera_panel.source.setEditText("sim")
    win.rig_panel.set_port(url)
    with qtbot.waitSignal(win.rig.connected, timeout=WAIT_MS):
        win.rig_panel.connect_button.click()
    qtbot.waitUntil(lambda: win.camera.camera is not None, timeout=WAIT_MS)


def fits_1280x720(qtbot, win):
    """The window stays at the laptop size it was given: nothing widened or heightened it."""
    for _ in range(3):
        win.refresh()
        qtbot.wait(40)
    assert win.size().toTuple() == (1280, 720)
    hint = win.minimumSizeHint()
    assert hint.width() <= 1280 and hint.height() <= 720, hint


def test_session_to_completion_fills_calibration_then_reopens(make_window, qtbot, tmp_path, monkeypatch):
    win = make_window()
    win.resize(1280, 720)
    _ready(qtbot, win, tmp_path)
    states = []
    win.session.state.connect(states.append)
    assert win.session_panel.run()
    qtbot.waitUntil(lambda: win.session.current_state in ("finished", "failed"), timeout=SESSION_WAIT_MS)
    assert win.session.current_state == "finished", _last_log(win)
    assert states[0] == "running" and states[-1] == "finished"
    # "Running gui-test: …" does not outlive the run, nor does its ETA.
    assert win.session_panel.message.text() == "Finished: 8 images."
    assert win.session_panel.eta.text() == "ETA —"
    assert win.log_panel.count(contains="reopened with the plan's settings exposure_s=0.0166667") == 1
    folder = win.session.folder
    view = open_session(folder)
    caps = view.captures()
    view.close()
    assert len(caps) == 8
    qtbot.waitUntil(lambda: win.session_panel.table.rowCount() == 8, timeout=WAIT_MS)
    assert win.session_panel.progress_bar.value() == 8 and win.session_panel.progress_bar.maximum() == 8
    # The table shows the stored captures, in order.
    assert [float(win.session_panel.table.item(r, 0).text()) for r in range(8)] == \
        [c.velocity for c in caps]
    assert win.session_panel.table.item(7, 4).text() == f"{caps[7].maq:.2f}"
    # Calibration plot and table are filled from the captures.
    cal = win.calibration_panel
    qtbot.waitUntil(lambda: cal.fits is not None and len(cal.fits.maq) == 8 and cal.table.rowCount() == 4,
                    timeout=WAIT_MS)
    finite = sum(1 for c in caps if math.isfinite(c.maq))
    qtbot.waitUntil(lambda: len(cal.images.getData()[0]) == finite, timeout=WAIT_MS)  # drawn on a tick
    x, y = cal.images.getData()
    # At the speed measured at each shot (the reference the fit is on), not the level's label.
    assert sorted(np.round(x, 6)) == sorted(c.slot_mps for c in caps if math.isfinite(c.maq))
    assert cal.fits.velocity_source == "reference"
    assert cal.table.item(2, 1).text() == "4"  # degree 2, full range: 4 levels
    assert cal.table.item(2, 3).text() not in ("—", "")
    # A model saved from the panel records what `blurmeter estimate` checks, as the session's own.
    cal.table.selectRow(2)
    # Save model… proposes the session's folder, not the working folder.
    from blurmeter.gui import dialogs

    proposed = []
    monkeypatch.setattr(dialogs, "save_file", lambda parent, caption, path="", filters="":
                        proposed.append(path) or "")
    cal.save_model_dialog()
    assert proposed == [str(win.session.folder / "calibration.json")]
    saved = CalibrationModel.load(cal.save_model(tmp_path / "gui-model.json", use=False))
    # The panel's fits are the ones `session export` / `calibrate` make of the same captures.
    from blurmeter.session.results import fit_model, reference_context

    view = open_session(folder)
    ctx, stored, opts = reference_context(view.store), view.store.captures(), view.plan.pipeline_options()
    view.close()
    cli_model, _note = fit_model(folder, stored, opts, degree=2, max_velocity=0.7, **ctx)
    cal.table.selectRow(0)  # degree 2, v <= 0.70
    mine = cal.model_from_selection()
    assert np.allclose(mine.coefficients, cli_model.coefficients, rtol=1e-12, atol=1e-12)
    assert mine.calibration_sd_mps == pytest.approx(cli_model.calibration_sd_mps, nan_ok=True)
    cal.table.selectRow(2)
    # After a session, its captures on screen (long labels), and a model load: still 1280x720.
    qtbot.waitUntil(lambda: win.camera_panel.shown is not None, timeout=WAIT_MS)
    win.camera_panel.label.setText("capture " + "very-long-folder-name/" * 20 + "1.jpg")
    assert win.analysis.load_model(tmp_path / "gui-model.json") is not None
    qtbot.waitUntil(lambda: "gui-model.json" in win.calibration_panel.model_label.text(), timeout=WAIT_MS)
    fits_1280x720(qtbot, win)
    offsets = [c.crop_marker_offset_px for c in caps]
    assert saved.offset_span() == pytest.approx((min(offsets), max(offsets)))
    assert saved.valid_span() is not None and saved.training["image_format"] == "JPEG"
    assert saved.estimator["name"] == "maq" and saved.velocity_source == "reference"

    # A finished session is browsable without a rig, in a new window.
    win2 = make_window()
    with qtbot.waitSignal(win2.session.opened, timeout=WAIT_MS):
        win2.open_session(folder)
    qtbot.waitUntil(lambda: win2.session_panel.table.rowCount() == 8, timeout=WAIT_MS)
    assert win2.rig.driver is None and win2.session.current_state == "browsing"
    qtbot.waitUntil(lambda: win2.calibration_panel.table.rowCount() == 4, timeout=WAIT_MS)
    assert str(folder) in win2.recent_sessions()
    win2.session_panel.table.selectRow(5)
    win2.session_panel.show_capture(5)
    # Opening shows the last capture; clicking row 5 shows that one.
    want = str(folder / caps[5].file)
    qtbot.waitUntil(lambda: win2.camera_panel.shown is not None
                    and win2.camera_panel.shown.meta.get("path") == want, timeout=WAIT_MS)
    shown = win2.camera_panel.shown
    assert shown.result.maq == pytest.approx(caps[5].maq, abs=1e-9)


def test_pulled_port_pauses_the_session(make_window, qtbot, tmp_path):
    win = make_window()
    _ready(qtbot, win, tmp_path, url="sim://?speedup=max&seed=1")
    paused = []
    win.session.state.connect(lambda s: paused.append(s) if s == "paused" else None)
    win.session.capture.connect(
        lambda row: win.rig.driver.simulator.unplug(3.0) if len(win.session.rows) == 2 else None)
    assert win.session_panel.run()
    qtbot.waitUntil(lambda: bool(paused), timeout=SESSION_WAIT_MS)
    qtbot.waitUntil(lambda: win.status_fault.text() == "LINK LOST", timeout=WAIT_MS)
    assert win.session_panel.state_pill.text() == "PAUSED"
    qtbot.waitUntil(lambda: win.log_panel.count(level="fault", contains="link lost") >= 1,
                    timeout=WAIT_MS)  # a queued signal from the reader thread
    # The cable comes back: the session carries on and finishes with every image.
    qtbot.waitUntil(lambda: win.session.current_state in ("finished", "failed"), timeout=SESSION_WAIT_MS)
    assert win.session.current_state == "finished", _last_log(win)
    view = open_session(win.session.folder)
    assert len(view.captures()) == 8
    view.close()


def test_closing_mid_session_stops_motor_and_leaves_it_resumable(make_window, qtbot, tmp_path):
    win = make_window()
    # Far more images than can be taken before the close below.
    _ready(qtbot, win, tmp_path, plan_text=PLAN.replace("per_level = 2", "per_level = 50"))
    halts = []
    drv = win.rig.driver
    real_halt = drv.halt
    drv.halt = lambda: (halts.append(drv.clock()), real_halt())[1]
    assert win.session_panel.run()
    qtbot.waitUntil(lambda: len(win.session.rows) >= 1, timeout=SESSION_WAIT_MS)
    folder = win.session.folder
    win.close()
    assert len(win.questions) == 1 and "session is running" in win.questions[0]
    # Every thread of the window has ended (the fixture checks again at teardown).
    from PySide6.QtCore import QThread
    assert not [t.objectName() for t in win.findChildren(QThread) if t.isRunning()]
    assert halts, "closing did not halt the motor"
    assert not drv.connected
    view = open_session(folder)
    assert view.state == "interrupted"
    assert 1 <= len(view.captures()) < 200
    view.close()


def test_pause_holds_and_resume_finishes(make_window, qtbot, tmp_path):
    win = make_window()
    _ready(qtbot, win, tmp_path)
    assert win.session_panel.run()
    qtbot.waitUntil(lambda: len(win.session.rows) >= 1, timeout=SESSION_WAIT_MS)
    win.session_panel.pause_button.click()
    qtbot.waitUntil(lambda: win.session.current_state == "paused", timeout=SESSION_WAIT_MS)
    assert win.session_panel.resume_button.isEnabled() and not win.session_panel.pause_button.isEnabled()
    held = len(win.session.rows)
    qtbot.wait(1500)  # paused: no capture may arrive meanwhile, however long this takes
    assert len(win.session.rows) == held
    win.session_panel.resume_button.click()
    qtbot.waitUntil(lambda: win.session.current_state in ("finished", "failed"), timeout=SESSION_WAIT_MS)
    assert win.session.current_state == "finished", _last_log(win)
    assert len(win.session.rows) == 8
