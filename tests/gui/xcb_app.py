"""The real window on an X display, driven from outside (tests/gui/test_xcb.py).

Run as ``python tests/gui/xcb_app.py SETTINGS.ini`` with ``DISPLAY`` set and
``QT_QPA_PLATFORM=xcb``. It connects ``sim://`` (real time), and prints one JSON line per
100 ms on stdout with what the test needs to judge: the rig's true motor state (the
simulator's duty and speed, not what the window shows), the STOP button's centre in screen
coordinates, the X window ids of the window and of an open file dialog. Lines on stdin are
commands: ``spin V`` sets the speed, ``quit`` closes the window without asking.
"""

from __future__ import annotations

import json
import os
import sys

from PySide6 import QtCore, QtWidgets

from blurmeter.gui.app import make_app, windows_running
from blurmeter.gui.main_window import MainWindow


def main() -> int:
    app = make_app()
    with windows_running():  # as blurmeter.gui.app.run does
        return _show(app)


def _show(app) -> int:
    settings = QtCore.QSettings(sys.argv[1], QtCore.QSettings.IniFormat)
    win = MainWindow(settings=settings)
    win.resize(1200, 700)
    win.move(0, 0)
    win.show()
    win.rig.connect_rig("sim://?speedup=1&seed=7")

    def report():
        drv = win.rig.driver
        sim = getattr(drv, "simulator", None) if drv is not None else None
        truth = sim.state() if sim is not None else {}
        button = win.stop_toolbar.widgetForAction(win.stop_action)
        centre = button.mapToGlobal(button.rect().center())
        dialogs = [w for w in QtWidgets.QApplication.topLevelWidgets()
                   if isinstance(w, QtWidgets.QFileDialog) and w.isVisible()]
        state = {"connected": drv is not None, "duty": truth.get("duty"), "v_mps": truth.get("v_mps"),
                 "stop_xy": [centre.x(), centre.y()], "window": int(win.winId()),
                 "dialog": int(dialogs[0].winId()) if dialogs else None,
                 "history": list(win.stop_control.history),
                 "screen": [app.primaryScreen().geometry().width(), app.primaryScreen().geometry().height()],
                 "platform": app.platformName()}
        print(json.dumps(state), flush=True)

    timer = QtCore.QTimer()
    timer.timeout.connect(report)
    timer.start(100)

    def command():
        line = sys.stdin.readline().strip()
        if line.startswith("spin "):
            win.rig.set_speed(float(line.split()[1]), "CW")
        elif line == "quit" or not line:
            notifier.setEnabled(False)
            win.close_without_asking()
            app.quit()

    notifier = QtCore.QSocketNotifier(sys.stdin.fileno(), QtCore.QSocketNotifier.Read)
    notifier.activated.connect(command)
    app.exec()
    return 0


if __name__ == "__main__":
    os.environ.setdefault("QT_QPA_PLATFORM", "xcb")
    sys.exit(main())
