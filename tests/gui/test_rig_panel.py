"""The window against the simulated rig (sim://): connect, speed plot, stable, capture, STOP, unplug."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PySide6 import QtCore

from .conftest import WAIT_MS


def _points(curve) -> int:
    x = curve.getData()[0]
    return 0 if x is None else len(x)


def _connect(qtbot, win, url="sim://?speedup=20&seed=3"):
    win.rig_panel.set_port(url)
    with qtbot.waitSignal(win.rig.connected, timeout=WAIT_MS):
        win.rig_panel.connect_button.click()
    assert win.rig.driver is not None
    return win.rig.driver


def test_connect_set_speed_plot_and_stable_follow(make_window, qtbot):
    win = make_window()
    drv = _connect(qtbot, win)
    assert win.rig_panel.link_state.text() == "ONLINE"
    assert win.rig_panel.stable.text() == "AT REST" and win.rig_panel.stable.state == "off"  # neutral
    win.rig_panel.speed.setValue(0.6)
    win.rig_panel.speed_button.click()
    qtbot.waitUntil(lambda: win.rig_panel.stable.text() == "STABLE", timeout=WAIT_MS)
    qtbot.waitUntil(lambda: win.status_stable.text() == "STABLE", timeout=WAIT_MS)
    # The plot shows the rig's telemetry: target 0.6, measured within the band at the end.
    qtbot.waitUntil(lambda: _points(win.rig_panel.measured_curve) > 5, timeout=WAIT_MS)
    t, measured = win.rig_panel.measured_curve.getData()
    _, target = win.rig_panel.target_curve.getData()
    assert target[-1] == pytest.approx(0.6)
    assert abs(measured[-1] - 0.6) <= win.rig.state.tolerance_mps
    assert np.all(np.diff(t) > 0)  # rig time runs forward
    assert measured.min() < 0.3  # the ramp up from rest is in the window
    _, lo = win.rig_panel.band_lo.getData()
    assert lo[-1] == pytest.approx(0.6 - win.rig.state.tolerance_mps)
    # The rolling window keeps only the last N seconds of rig time.
    win.rig_panel.window_s.setValue(5)
    qtbot.waitUntil(lambda: (lambda d: d[0] is not None and d[0][-1] - d[0][0] <= 5.0)(
        win.rig_panel.measured_curve.getData()), timeout=WAIT_MS)
    assert drv.status().stable


def test_capture_shows_overlay_and_maq(make_window, qtbot):
    from .test_session_panel import fits_1280x720

    win = make_window()
    win.resize(1280, 720)
    _connect(qtbot, win)
    win.camera_panel.source.setEditText("sim")
    qtbot.waitUntil(lambda: win.camera.camera is not None, timeout=WAIT_MS)  # opened on connect
    win.rig.set_speed(0.5, "CW")
    qtbot.waitUntil(lambda: win.rig.state.stable, timeout=WAIT_MS)
    win.camera_panel.capture_button.click()
    qtbot.waitUntil(lambda: win.camera_panel.shown is not None, timeout=WAIT_MS)
    fr = win.camera_panel.shown
    assert fr.label.startswith("shot ")
    assert "simulated truth 0.5" in win.camera_panel.label.text()
    assert math.isfinite(fr.result.maq) and fr.result.maq > 1.0
    assert f"MAQ {fr.result.maq:.2f}" in win.camera_panel.maq.text()
    assert fr.overlay.ndim == 3 and np.array_equal(win.camera_panel.overlay_item.image, fr.overlay)
    # On a spinning rod the shot is beam-timed (ARM,1), not a manual FIRE that would open the
    # shutter wherever the marker happens to be.
    qtbot.waitUntil(lambda: win.log_panel.count(contains="shot 1:") == 1, timeout=WAIT_MS)
    assert win.log_panel.count(contains="MANUAL") == 0
    assert fr.meta["marker_in_frame"] is True
    fits_1280x720(qtbot, win)  # the capture's labels and overlay did not widen the window


def test_capture_at_rest_is_a_manual_shot(make_window, qtbot):
    win = make_window()
    _connect(qtbot, win)
    win.camera_panel.source.setEditText("sim")
    qtbot.waitUntil(lambda: win.camera.camera is not None, timeout=WAIT_MS)
    win.camera_panel.capture_button.click()
    qtbot.waitUntil(lambda: win.camera_panel.shown is not None, timeout=WAIT_MS)
    qtbot.waitUntil(lambda: win.log_panel.count(contains="MANUAL") == 1, timeout=WAIT_MS)
    fr = win.camera_panel.shown
    assert fr.meta["marker_parked"] is True and fr.meta["true_speed_mps"] == 0.0


def test_stop_shortcut_halts_the_motor(make_window, qtbot):
    win = make_window()
    drv = _connect(qtbot, win)
    win.rig.set_speed(0.8, "CW")
    qtbot.waitUntil(lambda: win.rig.state.measured_mps > 0.4, timeout=WAIT_MS)
    # The shortcut works wherever the focus is: here a spin box of the session panel.
    win.session_panel.per_level.setFocus()
    qtbot.keyClick(win.session_panel.per_level, QtCore.Qt.Key_Escape)
    qtbot.waitUntil(lambda: win.log_panel.count(contains="motor halted") == 1, timeout=WAIT_MS)
    st = drv.status()
    assert st.duty == 0 and st.target_mps == 0.0
    qtbot.waitUntil(lambda: win.rig.state.duty == 0, timeout=WAIT_MS)


def test_pulled_port_shows_the_fault(make_window, qtbot):
    win = make_window()
    _connect(qtbot, win, "sim://?speedup=20&unplug_after=3&replug_after=600")
    win.rig.set_speed(0.4, "CW")
    qtbot.waitUntil(lambda: win.rig.state.link == "lost", timeout=WAIT_MS)
    qtbot.waitUntil(lambda: win.status_fault.text() == "LINK LOST", timeout=WAIT_MS)
    assert win.status_fault.state == "bad"
    assert win.rig_panel.link_state.text() == "LINK LOST"
    # What is no longer known is shown unknown, not as the last STABLE / ARMED / NO FAULT.
    win.refresh()
    assert (win.status_stable.text(), win.status_armed.text(), win.status_speed.text()) == ("—", "—", "— m/s")
    assert win.status_stable.state == "off" and win.rig_panel.stable.text() == "—"
    assert win.rig_panel.fault.text() == "LINK LOST" and win.rig_panel.fault.state == "bad"
    # The log entry is a queued signal from the reader thread: it may land a moment after the
    # status bar's timer has shown the state.
    qtbot.waitUntil(lambda: win.log_panel.count(level="fault", contains="link lost") >= 1,
                    timeout=WAIT_MS)


def test_unknown_port_is_reported_not_raised(make_window, qtbot):
    win = make_window()
    win.rig_panel.set_port("/dev/does-not-exist-bm")
    with qtbot.waitSignal(win.rig.disconnected, timeout=WAIT_MS) as blocker:
        win.rig_panel.connect_button.click()
    assert "does-not-exist-bm" in blocker.args[0]
    assert win.rig.driver is None and win.rig_panel.connect_button.isEnabled()
    assert win.log_panel.count(level="error", contains="cannot connect") == 1


def test_tune_button_runs_tune_in_the_worker_and_stop_ends_it(make_window, qtbot):
    win = make_window()
    _connect(qtbot, win, "sim://?speedup=50&seed=4")
    panel = win.rig_panel
    assert panel.tune_button.isEnabled()
    panel.tune_button.click()
    assert win.rig.state.tuning and not panel.tune_button.isEnabled()
    assert not panel.speed_button.isEnabled() and panel.stop_button.isEnabled()
    qtbot.waitUntil(lambda: not win.rig.state.tuning, timeout=WAIT_MS)
    assert win.log_panel.count(contains="motor tuned in") == 1
    assert panel.motor_model.text().startswith("gain 20.")  # sim://: 20.2 mm/s per count
    assert panel.tune_button.isEnabled() and panel.tune_button.text() == "Tune motor"
    # Again, stopped from the panel while it runs: the stop thread, not behind the worker.
    qtbot.waitUntil(lambda: win.rig.driver.status().measured_mps == 0.0, timeout=WAIT_MS)  # at rest
    panel.tune_button.click()
    qtbot.waitUntil(lambda: win.rig.driver.status().duty > 0, timeout=WAIT_MS)
    panel.stop_button.click()
    qtbot.waitUntil(lambda: not win.rig.state.tuning, timeout=WAIT_MS)
    assert win.log_panel.count(level="error", contains="ABORTED") == 1
    assert win.rig.driver.status().duty == 0
