"""The operator's desktop app (PySide6 + pyqtgraph): ``blurmeter gui``.

The GUI only presents. Layers point one way:

* panels (``*_panel.py``) — widgets; they read presenters and redraw on the window's
  30 Hz display timer;
* presenters (:mod:`.presenters`) — own the rig driver, camera, session and the current
  analysis; every blocking call runs in a worker thread (:mod:`.workers`) and comes back
  as a Qt signal;
* :mod:`blurmeter.rig`, :mod:`blurmeter.camera`, :mod:`blurmeter.session`,
  :mod:`blurmeter.pipeline`, :mod:`blurmeter.calibration` — the core; the GUI never opens
  a serial port or a database itself.

:class:`MainWindow` assembles it; :func:`run` is the command's entry point.
"""

from .app import make_app, run

__all__ = ["MainWindow", "make_app", "run"]


def __getattr__(name):
    # The window pulls in Qt widgets and pyqtgraph; import it only when asked for.
    if name == "MainWindow":
        from .main_window import MainWindow

        return MainWindow
    raise AttributeError(name)
