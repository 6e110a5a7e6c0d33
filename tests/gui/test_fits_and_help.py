"""Issue 16 item 8, what a lab sees at 1280x720: the fit table whole, legends that are read and
cover nothing, files told apart, tooltips in words, a Help menu that helps."""

from __future__ import annotations

import shutil

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from .conftest import WAIT_MS
from .test_analysis_panels import _model_from, _open


def _laptop(qtbot, win):
    win.resize(1280, 720)
    for _ in range(3):
        win.refresh()
        qtbot.wait(30)


def _fitted(qtbot, cal, v, q):
    cal.set_data(v, q)
    qtbot.waitUntil(lambda: cal.fits is not None, timeout=WAIT_MS)
    cal._dirty, cal._drawn_at = True, 0.0
    cal.refresh()
    QtWidgets.QApplication.processEvents()


def test_the_fit_table_shows_all_four_fits_and_its_last_column_at_1280x720(make_window, qtbot):
    win = make_window()
    _laptop(qtbot, win)
    cal, t = win.calibration_panel, win.calibration_panel.table
    rng = np.random.default_rng(3)
    # Two levels only at or below 0.7 m/s: the restricted fits fail with a sentence of a reason.
    v = np.repeat([0.3, 0.8, 0.9, 1.0, 1.1], 3)
    _fitted(qtbot, cal, v, 8 + 22 * v + rng.normal(0, 0.2, v.size))
    assert t.rowCount() == 4
    last = t.rowCount() - 1
    assert t.rowViewportPosition(last) >= 0
    assert t.rowViewportPosition(last) + t.rowHeight(last) <= t.viewport().height()
    c = t.columnCount() - 1
    assert t.columnViewportPosition(c) + t.columnWidth(c) <= t.viewport().width()
    assert t.horizontalScrollBar().maximum() == 0
    # The failed fits' reason is under the table and in the row's tooltip, not a wide last cell.
    failed = [r for r in range(4) if t.item(r, c).text() == "no fit"]
    assert len(failed) == 2 and "not fitted: " in t.item(failed[0], 0).toolTip()
    # ... and the panel fits its dock: nothing to scroll.
    scroll = win.docks["calibration"].widget()
    assert scroll.verticalScrollBar().maximum() == 0 and scroll.horizontalScrollBar().maximum() == 0


def test_the_speed_plot_key_sits_above_the_trace_not_on_it(make_window, qtbot):
    win = make_window()
    _laptop(qtbot, win)
    plot = win.rig_panel.speed_plot
    assert plot.legend is None  # no box inside the view, where the trace runs at speed
    key = plot.titleLabel
    assert all(word in key.text for word in ("measured", "target", "tolerance"))
    view = plot.getViewBox().sceneBoundingRect()
    assert key.isVisible() and not key.sceneBoundingRect().intersects(view)
    # At 1280x720 the plot area is short: the speed plot alone, with the time axis.
    panel = win.rig_panel
    assert panel.plots.height() < 220 and not panel._duty_shown
    assert plot.getAxis("bottom").style["showValues"]
    # With room (the dock floated taller) the duty strip is back under it, carrying the time axis
    # in seconds (not a stray "ms" prefix).
    dock = win.docks["rig"]
    dock.setFloating(True)
    dock.resize(640, 700)
    qtbot.waitUntil(lambda: panel._duty_shown, timeout=WAIT_MS)
    time_axis = panel.duty_plot.getAxis("bottom")
    assert not plot.getAxis("bottom").style["showValues"] and time_axis.style["showValues"]
    assert (time_axis.labelUnits, time_axis.labelUnitPrefix, time_axis.autoSIPrefixScale) == ("s", "", 1.0)


def test_the_overlay_legend_is_text_in_the_window_font_not_pixels_in_the_image(make_window, qtbot, frames):
    win = make_window()
    _laptop(qtbot, win)
    fr = _open(qtbot, win, frames[0.4][0])
    h, w = fr.result.crop_grey.shape
    scale = 1 if max(h, w) > 300 else 2
    # The image is the enlarged crop only: no legend band drawn into it, shrunk with the view.
    assert win.camera_panel.overlay_item.image.shape[:2] == (h * scale, w * scale)
    legend = win.camera_panel.legend
    assert legend.isVisible() and legend.height() >= legend.fontMetrics().height()
    assert legend.font().pointSizeF() >= QtWidgets.QApplication.font().pointSizeF()
    text = QtGui.QTextDocumentFragment.fromHtml(legend.text()).toPlainText()
    assert all(name in text for name in ("MAPE p", "MAPE p̄", "ROPE ĵ", "kept MAQ pair"))
    # The CLI's saved overlays keep their band.
    from blurmeter.overlay import render_overlay

    assert render_overlay(fr.result, scale=scale).shape[0] > h * scale


def test_estimates_of_same_named_files_from_different_folders_are_told_apart(make_window, qtbot, frames,
                                                                               tmp_path):
    win = make_window()
    model, _, _ = _model_from(frames)
    win.analysis.load_model(model.save(tmp_path / "model.json"))
    qtbot.waitUntil(lambda: win.analysis.model is not None, timeout=WAIT_MS)
    paths = []
    for folder, speed in (("a/0.2", 0.2), ("a/0.8", 0.8), ("b/0.8", 0.8)):
        (tmp_path / folder).mkdir(parents=True)
        paths.append(tmp_path / folder / "1.png")
        shutil.copy(frames[speed][0], paths[-1])
    cal = win.calibration_panel
    assert cal.estimate_files(paths)
    qtbot.waitUntil(lambda: cal.estimates.rowCount() == 3, timeout=WAIT_MS)
    names = [cal.estimates.item(r, 0).text() for r in range(3)]
    assert names == ["0.2/1.png", "a/0.8/1.png", "b/0.8/1.png"]
    assert [cal.estimates.item(r, 0).toolTip() for r in range(3)] == [str(p) for p in paths]
    assert cal.tabs.currentWidget() is cal.estimates  # shown when they arrive


def test_pipeline_tooltips_are_plain_words_over_the_name_too(make_window):
    from blurmeter.gui.pipeline_panel import option_help, plain_help

    win = make_window()
    helps = option_help()
    assert "``" in helps["crop_center"] and "spec" in helps["crop_row"]  # the raw docstring
    for p in win.pipeline_panel.params.children():
        if p.name() == "preset":
            continue
        tip = p.opts["tip"]
        assert tip == plain_help(helps[p.name()])
        assert "``" not in tip and "spec" not in tip and ":func:" not in tip, (p.name(), tip)
        for item in p.items:
            assert item.toolTip(0) == tip and item.toolTip(1) == tip
    tip = win.pipeline_panel.params.child("crop_row").opts["tip"]
    assert tip == 'Row used by "rig": 720. See docs/method.md (deviation D5).'
    assert plain_help(helps["theta"]).endswith("See docs/method.md (deviation D1, method section 8.6).")


def test_every_button_in_the_window_says_what_it_does(make_window):
    win = make_window()
    bare = [(type(w.parent()).__name__, w.text()) for w in win.findChildren(QtWidgets.QAbstractButton)
            if w.isVisibleTo(win) and w.text().strip() and not w.toolTip()]
    assert not bare, f"no tooltip on {bare}"
    rig = win.rig_panel
    for b in (rig.arm_button, rig.fire_button, rig.speed_button, win.session_panel.run_button,
              win.session_panel.stop_button):
        assert len(b.toolTip()) > 20


def test_the_wheel_leaves_choosers_and_the_pipeline_tree_alone_until_clicked(make_window, qtbot):
    from .test_small_things import _wheel

    win = make_window()
    combo = win.session_panel.direction
    win.rig_panel.speed.setFocus()
    _wheel(combo, -1)
    assert combo.currentText() == "CW"
    spin = next(w for w in win.pipeline_panel.tree.findChildren(QtWidgets.QAbstractSpinBox))
    before = spin.value()
    _wheel(spin, -2)
    assert spin.value() == before


def test_help_lists_the_stop_keys_and_what_a_problem_report_needs(make_window, qtbot, monkeypatch):
    import PySide6

    from blurmeter import __version__
    from blurmeter.gui import help as gui_help

    win = make_window()
    menu = next(a.menu() for a in win.menuBar().actions() if a.text() == "&Help")
    texts = [a.text().replace("&", "") for a in menu.actions() if a.text()]
    assert texts[0].startswith("User guide") and "Keyboard shortcuts" in texts
    assert "Report a problem…" in texts and texts[-1] == "About blurmeter"
    # In a checkout every document the menu names exists, and the guide opens as that file.
    docs = gui_help.docs_folder()
    assert docs is not None and all((docs / name).is_file() for _, name in gui_help.DOCUMENTS)
    opened = []
    monkeypatch.setattr(QtGui.QDesktopServices, "openUrl", lambda url: opened.append(url) or True)
    menu.actions()[0].trigger()
    assert opened == [QtCore.QUrl.fromLocalFile(str(docs / "user-guide.md"))]
    keys = QtGui.QTextDocumentFragment.fromHtml(gui_help.shortcuts_text(win)).toPlainText()
    lines = [line for line in keys.splitlines() if line]
    assert lines[:2] == ["STOP (motor off at once)", "Esc or Ctrl+."]
    assert lines[lines.index("Open session") + 1] == "Ctrl+Shift+O"
    assert lines[lines.index("Quit") + 1] == "Ctrl+Q"
    report = gui_help.problem_report(win)
    assert f"blurmeter {__version__}" in report and f"PySide6 {PySide6.__version__}" in report
    assert f"Qt {QtCore.qVersion()}" in report and "numpy " + np.__version__ in report
    assert "rig not connected" in report
    win.rig_panel.set_port("sim://?speedup=20&seed=2")
    with qtbot.waitSignal(win.rig.connected, timeout=WAIT_MS):
        win.rig_panel.connect_button.click()
    b = win.rig.driver.banner
    assert f"firmware {b.firmware_version}, protocol {b.protocol_version}" in gui_help.problem_report(win)
