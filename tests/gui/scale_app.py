"""The window at a display scale, on a real X screen (tests/gui/test_scale.py).

Run as ``python tests/gui/scale_app.py WORKDIR`` with ``DISPLAY``, ``QT_QPA_PLATFORM=xcb`` and
``QT_SCALE_FACTOR`` set. A first-run window (no saved geometry) is shown; then, against
``sim://``, a capture, a model load and a session's long labels. After each step one JSON line on
stdout gives the screen (logical px and scale), the window's frame and size and its minimum
size hint; the last line is ``{"done": true}``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from PySide6 import QtCore, QtTest

from blurmeter.calibration import CalibrationModel, calibrate
from blurmeter.gui.app import make_app, windows_running
from blurmeter.gui.main_window import MainWindow
from blurmeter.pipeline import PRESETS

WAIT_MS = 240000


def main() -> int:
    app = make_app()
    with windows_running():  # as blurmeter.gui.app.run does
        return _show(app)


def _show(app) -> int:
    work = Path(sys.argv[1])
    win = MainWindow(settings=QtCore.QSettings(str(work / "gui.ini"), QtCore.QSettings.IniFormat))
    win.stop_control.asker = lambda title, text: True
    win.show()
    QtTest.QTest.qWaitForWindowExposed(win, WAIT_MS)

    def report(step):
        for _ in range(5):
            win.refresh()
            QtTest.QTest.qWait(40)
        screen = win.screen()
        g, f, hint = screen.geometry(), win.frameGeometry(), win.minimumSizeHint()
        print(json.dumps({"step": step, "scale": screen.devicePixelRatio(),
                          "screen": [g.x(), g.y(), g.width(), g.height()],
                          "frame": [f.x(), f.y(), f.width(), f.height()], "size": list(win.size().toTuple()),
                          "min_hint": list(hint.toTuple()), "platform": app.platformName()}), flush=True)

    def fail(what):
        print(json.dumps({"error": what}), flush=True)
        win.close_without_asking()
        raise SystemExit(3)

    def wait(cond, what):
        end = time.monotonic() + WAIT_MS / 1000  # a generous limit, not a judged time
        while not cond():
            if time.monotonic() > end:
                fail(what)
            QtTest.QTest.qWait(20)

    report("shown")
    win.camera_panel.source.setEditText("sim")
    win.session.root = str(work / "runs")
    win.rig.connect_rig("sim://?speedup=max&seed=1")
    wait(lambda: win.rig.driver is not None and win.camera.camera is not None, "no rig or camera")
    win.camera.capture()
    wait(lambda: win.camera_panel.shown is not None, "no frame from the capture")
    report("capture")

    v = np.repeat([0.2, 0.4, 0.6, 0.8], 3)
    fit = calibrate(v, 8 + 22 * v + np.random.default_rng(1).normal(0, 0.2, v.size), degree=2).full
    path = CalibrationModel.from_fit(fit, PRESETS["reference"]).save(
        work / ("a-model-file-with-a-long-name-" * 4 + ".json"))
    win.analysis.load_model(path)
    wait(lambda: win.analysis.model is not None, "the model did not load")
    report("model")

    # A whole session is left to the scale-1 test (test_session_panel): here it would add ~40 s
    # on a loaded machine; what it could widen (long labels, the tables) the steps above show.
    win.session_panel.message.setText("Running " + "a-very-long-session-name-" * 8)
    win.session_panel.folder_label.setText("Folder: " + "/very/long/folder" * 12)
    report("session labels")

    win.close_without_asking()
    print(json.dumps({"done": True}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
