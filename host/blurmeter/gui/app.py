"""Start the application: ``blurmeter gui`` (see :mod:`blurmeter.cli.gui`).

:func:`run` makes the QApplication, opens the window, applies the command line (port,
camera, plan, model, a folder or image to open) and, for ``--screenshot``, saves a picture
after the given time and quits with status 0. Without a display (no ``DISPLAY`` /
``WAYLAND_DISPLAY``) a screenshot run uses Qt's offscreen platform by itself.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from pathlib import Path

from ._gc import collect_between_events

__all__ = ["run", "PANELS", "make_app", "windows_running"]

#: Names accepted by ``--panel``: the dock to bring to the front (and to picture alone).
PANELS = ("camera", "rig", "session", "pipeline", "calibration", "log")
# Picture sizes of single panels (--panel with --screenshot), px: none larger than the 1280x720
# window the whole-window picture shows.
_PANEL_SIZE = {"rig": (640, 560), "session": (640, 700), "pipeline": (420, 700),
               "calibration": (1280, 520), "log": (1000, 420)}


#: ``BLURMETER_GUI_TRACE=1``: print start-up stages to stderr as
#: ``startup-trace STAGE EPOCH_S CPU_S`` (wall clock, this process's CPU time so far);
#: bench/gui_startup.py reads them: imports vs construction vs the window's first paint.
_TRACE = bool(os.environ.get("BLURMETER_GUI_TRACE"))


def _trace(stage: str) -> None:
    if _TRACE:
        import time

        print(f"startup-trace {stage} {time.time():.6f} {time.process_time():.6f}", file=sys.stderr,
              flush=True)


def make_app(offscreen: bool = False):
    """The QApplication (created once), with pyqtgraph configured for row-major images."""
    if offscreen and not os.environ.get("QT_QPA_PLATFORM"):
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
    from PySide6 import QtWidgets
    import pyqtgraph as pg

    pg.setConfigOptions(imageAxisOrder="row-major", antialias=True)
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    app.setOrganizationName("blurmeter")
    app.setApplicationName("blurmeter-gui")
    return app


def _report_internal_errors(win) -> None:
    """A bug in a slot must not print a traceback at the operator: it goes to the log panel
    (traceback in the tooltip) and the status bar, and the window carries on."""
    import traceback

    def hook(etype, value, tb):
        if issubclass(etype, KeyboardInterrupt):
            sys.__excepthook__(etype, value, tb)
            return
        detail = "".join(traceback.format_exception(etype, value, tb))
        win.log_panel.add("gui", "error", f"internal error: {etype.__name__}: {value} "
                                          "(please report it; details in the tooltip)", detail)
        win.statusBar().showMessage(f"internal error: {value} (see the log)", 15000)

    sys.excepthook = hook


def run(*, rig: str | None = None, camera: str | None = None, session: str | None = None,
        screenshot: str | None = None, after: float = 5.0, after_captures: int | None = None,
        panel: str | None = None,
        model: str | None = None, open_path: str | None = None, settings: str | None = None) -> int:
    """Run the window until it is closed (or until the screenshot is taken); returns the exit code.

    ``after_captures``: take the screenshot once the session has stored that many images (the
    picture of a session at work, whatever the machine's load), ``after`` seconds being the
    longest wait; the run exits 2 when the session ends first or the wait runs out.
    """
    _trace("run")
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    app = make_app(offscreen=bool(screenshot) and headless)
    _trace("qt")
    with windows_running():  # from before the window's first worker thread starts
        return _show(app, rig=rig, camera=camera, session=session, screenshot=screenshot, after=after,
                     after_captures=after_captures, panel=panel, model=model, open_path=open_path,
                     settings=settings)


@contextmanager
def windows_running():
    """What a process shows its windows within (``blurmeter gui``, the tests' and benches'
    window apps): Python's cycle collector runs from a GUI-thread timer
    (:func:`~blurmeter.gui._gc.collect_between_events`), and on the way out the analysis
    processes end while the interpreter still runs normally, not in its exit, where a pool
    still starting (a window closed a moment after it opened) could hang it
    (:func:`blurmeter.gui._analysis_process.shutdown`)."""
    from . import _analysis_process

    try:
        with collect_between_events():
            yield
    finally:
        _analysis_process.shutdown()


def _show(app, *, rig, camera, session, screenshot, after, after_captures, panel, model, open_path,
          settings) -> int:
    """:func:`run` once the application exists: the window, the command line, the event loop."""
    from PySide6 import QtCore

    from .main_window import MainWindow

    _trace("imports")
    qsettings = QtCore.QSettings(settings, QtCore.QSettings.IniFormat) if settings else None
    win = MainWindow(settings=qsettings)
    _trace("constructed")
    if screenshot:
        win.resize(1280, 720)  # pictures at a laptop size, whatever screen (offscreen: 800x600) is there
    else:
        win.preload_soon()
    win.first_painted.connect(lambda: _trace("painted"))  # on X: after the server mapped it
    win.show()
    _report_internal_errors(win)
    if camera:
        win.camera_panel.source.setEditText(camera)
        if not rig:
            win.camera.open(camera)
    if model:
        win.analysis.load_model(model)
    plan_loaded = False
    if session:
        plan_loaded = win.session_panel.load_plan(session)
        if plan_loaded and rig:
            win.start_when_ready()
    if rig:
        win.rig_panel.set_port(rig)
        win.rig.connect_rig(rig)
    if open_path:
        win.open_paths([open_path])
    if panel and panel != "camera":
        win.docks[panel].raise_()

    if screenshot:
        out = Path(screenshot)

        def give_up(why: str):
            if app.property("bm_exit") is not None:
                return  # the picture was taken (closing it stops the session) or already given up
            print(f"blurmeter: error: --after-captures {after_captures}: {why}; no screenshot taken",
                  file=sys.stderr)
            app.setProperty("bm_exit", 2)
            win.close_without_asking()
            app.quit()

        def shoot():
            if app.property("bm_exit") is not None:
                return  # already taken (or given up)
            try:
                if panel:
                    # One panel: float its dock at a readable size, let it lay out, picture it.
                    # The layout is saved first and kept: the picture must not leave the dock
                    # floating the next time the window opens.
                    win.save_settings()
                    win.save_on_close = False
                    dock = win.docks.get(panel)
                    if dock is not None:
                        dock.setFloating(True)
                        dock.resize(*_PANEL_SIZE.get(panel, (1100, 650)))
                        dock.raise_()
                    for _ in range(5):
                        win.refresh()
                        app.processEvents()
                    target = dock.widget() if dock is not None else win.camera_panel
                    if not target.grab().save(str(out), "PNG"):
                        raise OSError(f"cannot write {out}")
                else:
                    win.grab_png(out)
                print(f"blurmeter gui: saved {out}")
                app.setProperty("bm_exit", 0)
            except OSError as exc:
                print(f"blurmeter: error: {exc}", file=sys.stderr)
                app.setProperty("bm_exit", 2)
            win.close_without_asking()  # a picture run stops what it started, no question
            app.quit()

        if after_captures:
            def stored() -> int:
                return sum(1 for r in win.session.rows if not r["error"])

            def on_capture(_row):
                if stored() >= after_captures:
                    QtCore.QTimer.singleShot(0, shoot)  # let the panels draw the capture first

            def on_state(state):
                if state in ("finished", "failed", "stopped") and stored() < after_captures:
                    give_up(f"the session {state} after {stored()} image(s)")

            def timed_out():
                if app.property("bm_exit") is None:
                    give_up(f"only {stored()} image(s) stored after {after:g} s")

            win.session.capture.connect(on_capture)
            win.session.state.connect(on_state)
            QtCore.QTimer.singleShot(int(max(0.0, after) * 1000), timed_out)
            if not plan_loaded:
                QtCore.QTimer.singleShot(0, lambda: give_up(
                    f"the plan {session} cannot be run: {win.session_panel.message.text()}"))
        else:
            QtCore.QTimer.singleShot(int(max(0.0, after) * 1000), shoot)
    code = app.exec()
    win.close()
    exit_code = app.property("bm_exit")
    return int(exit_code) if exit_code is not None else int(code)
