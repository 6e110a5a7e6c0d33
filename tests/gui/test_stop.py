"""One stop path: STOP with a dialog open, STOP mid-session records no failure, quitting asks."""

from __future__ import annotations

import threading

from PySide6 import QtCore, QtWidgets

from blurmeter.session import open_session

from .conftest import WAIT_MS
from .test_session_panel import PLAN, SESSION_WAIT_MS, _ready


def _spin(qtbot, win, v=0.8):
    win.rig.set_speed(v, "CW")
    qtbot.waitUntil(lambda: win.rig.state.measured_mps > 0.4, timeout=WAIT_MS)


def _connect(qtbot, win, url="sim://?speedup=20&seed=4"):
    win.rig_panel.set_port(url)
    with qtbot.waitSignal(win.rig.connected, timeout=WAIT_MS):
        win.rig_panel.connect_button.click()
    return win.rig.driver


def _with_dialog(action, body):
    """Trigger ``action`` (it opens a file dialog and waits in it, as a click would); run
    ``body(dialog)`` from inside the dialog's wait, then cancel the dialog."""
    failure = []

    def poll():
        found = [w for w in QtWidgets.QApplication.topLevelWidgets()
                 if isinstance(w, QtWidgets.QFileDialog) and w.isVisible()]
        if not found:
            return
        timer.stop()
        try:
            body(found[0])
        except BaseException as exc:  # re-raised below, after the dialog's loop ended
            failure.append(exc)
        finally:
            found[0].reject()

    timer = QtCore.QTimer()
    timer.timeout.connect(poll)
    timer.start(20)
    action.trigger()  # returns when the dialog is closed
    timer.stop()
    if failure:
        raise failure[0]


def _halted(drv):
    st = drv.status()
    return st.duty == 0 and st.target_mps == 0.0 and drv.simulator.state()["duty"] == 0


def test_esc_in_an_open_file_dialog_halts_the_motor_and_leaves_the_dialog(make_window, qtbot):
    win = make_window()
    drv = _connect(qtbot, win)
    _spin(qtbot, win)
    seen = []

    def in_dialog(dialog):
        # The rest of the window is disabled while the dialog is open; the STOP toolbar is not.
        assert not win.centralWidget().isEnabled() and not win.menuBar().isEnabled()
        assert win.stop_toolbar.isEnabled() and win.stop_action.isEnabled()
        target = dialog.focusWidget() or dialog
        qtbot.keyClick(target, QtCore.Qt.Key_Escape)
        qtbot.waitUntil(lambda: _halted(drv), timeout=WAIT_MS)
        assert win.stop_control.history == ["halt"]
        assert dialog.isVisible(), "Esc is STOP: it must not just close the dialog"
        # Ctrl+. from the dialog and its own STOP button reach the same controller.
        _spin(qtbot, win)
        qtbot.keyClick(target, QtCore.Qt.Key_Period, QtCore.Qt.ControlModifier)
        qtbot.waitUntil(lambda: _halted(drv), timeout=WAIT_MS)
        _spin(qtbot, win)
        dialog.findChild(QtWidgets.QPushButton, "dialog-stop").click()
        qtbot.waitUntil(lambda: _halted(drv), timeout=WAIT_MS)
        seen.append(list(win.stop_control.history))

    _with_dialog(win.open_session_action, in_dialog)
    assert seen == [["halt", "halt", "halt"]]
    assert win.centralWidget().isEnabled() and win.menuBar().isEnabled()


def test_a_speed_queued_before_stop_never_goes_out_after_it(make_window, qtbot):
    # STOP runs on its own thread; a Set speed still queued behind a slow command must not
    # spin the rod up again once the HALT has gone out.
    win = make_window()
    drv = _connect(qtbot, win)
    _spin(qtbot, win)
    gate = threading.Event()
    win.rig.worker.submit("busy", gate.wait, 30)
    failed = []
    win.rig.command_failed.connect(lambda tag, msg: failed.append((tag, msg)))
    assert win.rig.set_speed(0.9, "CW")
    assert win.stop_control.stop("test")
    qtbot.waitUntil(lambda: _halted(drv), timeout=WAIT_MS)
    gate.set()
    qtbot.waitUntil(lambda: bool(failed), timeout=WAIT_MS)
    assert failed == [("speed", "not sent: STOP was pressed after it was queued")]
    assert _halted(drv) and drv.status().target_mps == 0.0
    # After the STOP, a new Set speed is the operator's and goes out.
    win.rig.set_speed(0.5, "CW")
    qtbot.waitUntil(lambda: drv.status().target_mps == 0.5, timeout=WAIT_MS)


def test_stop_mid_session_records_no_failure_and_progress_counts_images(make_window, qtbot, tmp_path):
    win = make_window()
    _ready(qtbot, win, tmp_path, plan_text=PLAN.replace("per_level = 2", "per_level = 30"))
    drv = win.rig.driver
    assert win.session_panel.run()
    qtbot.waitUntil(lambda: len(win.session.rows) >= 2, timeout=SESSION_WAIT_MS)
    win.stop_action.trigger()
    qtbot.waitUntil(lambda: win.session.current_state == "stopped", timeout=SESSION_WAIT_MS)
    # The session was told before the HALT went out, so it could not spin the motor up again.
    assert win.stop_control.history == ["session", "halt"]
    qtbot.waitUntil(lambda: _halted(drv), timeout=WAIT_MS)
    win.log_panel.refresh()
    texts = [e.text for e in win.log_panel.entries]
    assert not [t for t in texts if "failed" in t], texts
    assert win.session_panel.message.text().startswith("Stopped")
    view = open_session(win.session.folder)
    try:
        assert view.state == "interrupted"
        assert "failed" not in [lv["status"] for lv in view.levels()]
        taken = len([c for c in view.captures() if not c.error])
    finally:
        view.close()
    win.session_panel.refresh()
    # The bar counts images taken, not levels given up on.
    assert win.session_panel.progress_bar.value() == taken
    assert win.session_panel.progress_bar.maximum() == 4 * 30


def test_quit_while_the_rod_turns_asks_and_no_keeps_it_turning(make_window, qtbot):
    win = make_window()
    drv = _connect(qtbot, win)
    _spin(qtbot, win, 0.5)
    answers = []
    win.stop_control.asker = lambda title, text: answers.append(text) or False
    win.close()
    assert win.isVisible() and len(answers) == 1 and "rod is turning" in answers[0]
    assert drv.status().target_mps == 0.5  # nothing was stopped
    win.stop_control.asker = lambda title, text: answers.append(text) or True
    win.close()
    assert not win.isVisible() and len(answers) == 2
    assert win.stop_control.history == ["halt"]


def test_quit_at_rest_asks_nothing(make_window, qtbot):
    win = make_window()
    _connect(qtbot, win)
    win.stop_control.asker = lambda title, text: (_ for _ in ()).throw(AssertionError(text))
    win.close()
    assert not win.isVisible() and win.stop_control.history == []
