"""Issue 16's small list: the wheel, tooltips, "no ±" instead of nan."""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets


def _wheel(widget, steps=-3):
    pos = QtCore.QPointF(widget.rect().center())
    event = QtGui.QWheelEvent(pos, QtCore.QPointF(widget.mapToGlobal(pos.toPoint())), QtCore.QPoint(),
                              QtCore.QPoint(0, 120 * steps), QtCore.Qt.NoButton, QtCore.Qt.NoModifier,
                              QtCore.Qt.NoScrollPhase, False)
    QtWidgets.QApplication.sendEvent(widget, event)


def test_the_wheel_changes_a_spin_box_only_once_it_has_the_focus(make_window, qtbot):
    win = make_window()
    box = win.session_panel.per_level
    win.rig_panel.speed.setFocus()
    before = box.value()
    _wheel(box)
    assert box.value() == before  # scrolling over the form leaves "Images per level" alone
    box.setFocus()
    qtbot.waitUntil(box.hasFocus)
    _wheel(box)
    assert box.value() == before - 3


def test_every_button_of_rig_and_session_panels_says_what_it_does(make_window):
    win = make_window()
    for panel in (win.rig_panel, win.session_panel):
        bare = [b.text() for b in panel.findChildren(QtWidgets.QPushButton) if not b.toolTip()]
        assert not bare, f"{type(panel).__name__}: no tooltip on {bare}"


def test_an_exactly_determined_model_shows_no_plus_minus_not_nan(make_window, qtbot, frames, tmp_path):
    win = make_window()
    cal = win.calibration_panel
    # Three levels, degree 2: three coefficients through three level means, no residual left.
    paths = [frames[v][0] for v in (0.2, 0.4, 0.6)]
    from blurmeter.pipeline import analyze
    from blurmeter.imageio import read_image

    maq = [analyze(read_image(p)).maq for p in paths]
    cal.set_data([0.2, 0.4, 0.6], maq)
    qtbot.waitUntil(lambda: cal.fits is not None, timeout=60000)
    cal._dirty, cal._drawn_at = True, 0.0
    cal.refresh()
    cal.table.selectRow(0)
    assert cal.save_model(tmp_path / "m.json") is not None
    win.analysis.open_image(paths[1])
    qtbot.waitUntil(lambda: "v = " in win.camera_panel.velocity.text(), timeout=60000)
    text = win.camera_panel.velocity.text()
    assert "nan" not in text and "no ± (exactly determined)" in text


def test_too_few_levels_below_the_bound_still_shows_the_full_range_fit(make_window, qtbot):
    import numpy as np

    from blurmeter.calibration import calibrate

    win = make_window()
    cal = win.calibration_panel
    rng = np.random.default_rng(5)
    v = np.repeat([0.3, 0.8, 0.9, 1.0, 1.1], 3)
    q = 8 + 22 * v + rng.normal(0, 0.2, v.size)
    cal.set_data(v, q)
    qtbot.waitUntil(lambda: cal.fits is not None, timeout=60000)
    cal._dirty, cal._drawn_at = True, 0.0
    cal.refresh()
    want = calibrate(v, q, degree=2, max_velocity=0.7, partial=True)
    rows = {cal.table.item(r, 0).text(): r for r in range(cal.table.rowCount())}
    full = rows["deg 2, full"]
    cv_col = [cal.table.horizontalHeaderItem(c).text().replace("\n", " ")
              for c in range(cal.table.columnCount())].index("CV MAE m/s")
    assert cal.table.item(full, cv_col).text() == f"{want.full.cv_mae:.4f}"
    restricted = rows["deg 2, v ≤ 0.70"]
    assert cal.table.item(restricted, cv_col).text() == "—"
    assert want.errors["restricted"] in cal.message.text()
    assert len(cal.curves[(2, "full")].getData()[0]) > 0  # drawn


def test_a_refused_connection_is_shown_in_the_rig_panel_and_a_bad_image_in_the_camera_panel(
        make_window, qtbot, tmp_path):
    win = make_window()
    win.rig_panel.set_port("/dev/does-not-exist-bm")
    win.rig_panel.connect_button.click()
    qtbot.waitUntil(lambda: "does-not-exist-bm" in win.rig_panel.problem.text(), timeout=60000)
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not an image")
    win.analysis.open_image(bad)
    qtbot.waitUntil(lambda: "broken.png" in win.camera_panel.note.text(), timeout=60000)


def test_the_calibration_key_sits_above_the_data_in_a_short_dock(make_window, qtbot):
    import numpy as np

    win = make_window()
    win.resize(1280, 720)
    win.docks["calibration"].raise_()
    cal = win.calibration_panel
    rng = np.random.default_rng(3)
    v = np.repeat(np.round(np.arange(0, 1.01, 0.1), 2), 5)
    cal.set_data(v, 8 + 25 * v + 6 * v ** 2 + rng.normal(0, 0.4, v.size))
    qtbot.waitUntil(lambda: cal.fits is not None, timeout=60000)
    cal._dirty, cal._drawn_at = True, 0.0
    cal.refresh()
    vb = cal.plot.getPlotItem().getViewBox()

    def check():
        QtWidgets.QApplication.processEvents()
        key = cal.legend.sceneBoundingRect()
        # Where the plotted data are drawn: their bounds, in the view, in scene coordinates.
        drawn = [item for item in (cal.images, cal.means, *cal.curves.values()) if len(item.getData()[0])]
        assert len(drawn) >= 4
        data = vb.mapViewToScene(vb.childrenBoundingRect(items=drawn)).boundingRect()
        assert data.isValid() and data.height() > 60  # the data still have room
        assert not key.intersects(data) and not key.intersects(vb.sceneBoundingRect())
        # ... and the whole key is inside the widget (none of it cut off at the right).
        shown = cal.plot.mapFromScene(key).boundingRect()
        assert cal.plot.rect().contains(shown), (shown, cal.plot.rect())
        return key

    dock = win.docks["calibration"]
    assert dock.height() < 330  # the short dock of a 1280x720 window
    assert [label.text for _, label in cal.legend.items] == [
        "images", "level mean ± sd", "deg 2, restricted", "deg 3, restricted", "deg 2, full",
        "deg 3, full", "estimates"]
    wide = check()
    # A narrower plot (the splitter moved): more rows, still above the data, still inside.
    split = cal.plot.parentWidget()
    split.setSizes([360, 920])
    qtbot.waitUntil(lambda: cal.plot.width() < 400, timeout=60000)
    narrow = check()
    assert narrow.height() > wide.height()
