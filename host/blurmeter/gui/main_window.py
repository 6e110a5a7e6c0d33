"""The main window: docks for every panel, menus, status bar, the STOP control, settings.

Layout, last port, camera, estimator, plan, model and recent sessions are kept in ``QSettings``
between runs. One display timer (30 Hz) redraws every panel that has something new; data
arrive through signals from the presenters' worker threads and are only stored until then.
STOP (toolbar button, Escape or Ctrl+. from anywhere in the app, any dialog open included)
halts the motor at once; every stop of the window goes through :class:`~.stop.StopController`.
"""

from __future__ import annotations

import threading
from pathlib import Path

from PySide6 import QtCore, QtGui, QtWidgets

from ..imageio import is_image_path
from ._widgets import Indicator, fmt, guard_wheel, rig_indicators
from .calibration_panel import CalibrationPanel
from .camera_panel import CameraPanel
from .help import build_help_menu
from .log_panel import LogPanel
from .pipeline_panel import PipelinePanel
from .presenters.analysis import AnalysisPresenter
from .presenters.camera import CameraPresenter
from .presenters.rig import RigPresenter
from .presenters.session import SessionPresenter, folder_label
from .rig_panel import RigPanel
from .session_panel import SessionPanel
from .stop import StopController
from . import dialogs

__all__ = ["MainWindow", "DISPLAY_HZ", "STOP_SHORTCUTS"]

#: Redraw rate of plots and images (the brief's ceiling is 30 Hz).
DISPLAY_HZ = 30
#: Keys that halt the motor from anywhere in the application.
STOP_SHORTCUTS = ("Escape", "Ctrl+.")
_MAX_RECENT = 8
_LAYOUT_VERSION = 1


class MainWindow(QtWidgets.QMainWindow):
    """The operator's window.

    Signals
    -------
    first_painted()
        The window was painted for the first time (on X: after the server mapped it).

    Parameters
    ----------
    settings : QSettings, optional
        Where layout and last choices live (tests pass a temporary INI file).
    rig_opener : callable, optional
        Replaces :func:`blurmeter.rig.open_rig` (tests).
    """

    first_painted = QtCore.Signal()

    def __init__(self, settings: QtCore.QSettings | None = None, rig_opener=None, parent=None):
        super().__init__(parent)
        self._preload: threading.Thread | None = None
        self._painted = False
        self.setWindowTitle("blurmeter")
        self.setAcceptDrops(True)
        self.settings = settings or QtCore.QSettings("blurmeter", "blurmeter-gui")
        self._closing = False
        self._ask_on_close = True
        self.save_on_close = True  # False: keep the settings saved before (a --panel picture)
        self._asking = False

        self.analysis = AnalysisPresenter(self)
        self.rig = RigPresenter(rig_opener, self)
        self.camera = CameraPresenter(self.rig, self)
        self.session = SessionPresenter(self.rig, self.camera, self.analysis, self)
        self.stop_control = StopController(self.rig, self.session,
                                           asker=lambda title, text: dialogs.ask(self, title, text),
                                           parent=self)
        dialogs.set_host(self)

        self.camera_panel = CameraPanel(self.analysis, self.camera)
        self.rig_panel = RigPanel(self.rig)
        self.pipeline_panel = PipelinePanel(self.analysis)
        self.session_panel = SessionPanel(self.session, self.analysis)
        self.calibration_panel = CalibrationPanel(self.analysis)
        self.log_panel = LogPanel()
        self.setCentralWidget(self.camera_panel)
        self.docks = {}
        for name, title, widget, area in (
                ("rig", "Rig", self.rig_panel, QtCore.Qt.LeftDockWidgetArea),
                ("session", "Session", self.session_panel, QtCore.Qt.LeftDockWidgetArea),
                ("pipeline", "Pipeline", self.pipeline_panel, QtCore.Qt.RightDockWidgetArea),
                ("calibration", "Calibration", self.calibration_panel, QtCore.Qt.BottomDockWidgetArea),
                ("log", "Log", self.log_panel, QtCore.Qt.BottomDockWidgetArea)):
            dock = QtWidgets.QDockWidget(title, self)
            dock.setObjectName(f"dock-{name}")
            # A panel scrolls when its dock is smaller than the panel can be: the window fits a
            # 1280x720 screen and never grows by itself.
            scroll = QtWidgets.QScrollArea()
            scroll.setObjectName(f"scroll-{name}")
            scroll.setWidget(widget)
            scroll.setWidgetResizable(True)
            scroll.setFrameShape(QtWidgets.QFrame.NoFrame)
            dock.setWidget(scroll)
            self.addDockWidget(area, dock)
            self.docks[name] = dock
        self.tabifyDockWidget(self.docks["rig"], self.docks["session"])
        self.tabifyDockWidget(self.docks["calibration"], self.docks["log"])
        self.docks["rig"].raise_()
        self.docks["calibration"].raise_()
        # Default split: the live views get most of the height, the calibration a strip below.
        self.resizeDocks([self.docks["calibration"]], [270], QtCore.Qt.Vertical)
        # At 1280 px wide the camera keeps ~520 px between the Rig and Pipeline columns.
        self.resizeDocks([self.docks["rig"], self.docks["pipeline"]], [450, 300], QtCore.Qt.Horizontal)

        for panel in (self.camera_panel, self.rig_panel, self.pipeline_panel, self.session_panel,
                      self.calibration_panel):
            guard_wheel(panel)
        self._build_actions()
        self._build_menus()
        self._build_status()
        self._wire()
        self._restore()
        from . import _analysis_process

        if _analysis_process.MODE_WARNING:
            self.log_panel.add("gui", "warning", _analysis_process.MODE_WARNING)
        # The worker processes start once the window is on screen (starting them competes with
        # the window for the CPU); a frame analysed before that starts them itself.
        self.first_painted.connect(_analysis_process.warm_up)

        self.display_timer = QtCore.QTimer(self)
        self.display_timer.setInterval(int(1000 / DISPLAY_HZ))
        self.display_timer.timeout.connect(self.refresh)
        self.display_timer.start()

    # -- actions, menus, status bar ----------------------------------------------------
    def _build_actions(self) -> None:
        A = QtGui.QAction
        self.stop_action = A("STOP", self)
        self.stop_action.setShortcuts([QtGui.QKeySequence(k) for k in STOP_SHORTCUTS])
        self.stop_action.setShortcutContext(QtCore.Qt.ApplicationShortcut)
        self.stop_action.setToolTip("STOP: motor off at once (the protocol's HALT), a running session "
                                    "stopped (resumable). Esc or Ctrl+. from anywhere, dialogs included")
        self.stop_action.triggered.connect(lambda: self.stop_control.stop("STOP"))
        self.open_image_action = A("Open &image…", self, shortcut=QtGui.QKeySequence.Open)
        self.open_image_action.triggered.connect(self.camera_panel.open_image_dialog)
        self.open_session_action = A("Open &session…", self, shortcut=QtGui.QKeySequence("Ctrl+Shift+O"))
        self.open_session_action.triggered.connect(self._open_session_dialog)
        self.load_model_action = A("&Load calibration model…", self, shortcut=QtGui.QKeySequence("Ctrl+L"))
        self.load_model_action.triggered.connect(self.calibration_panel.load_model_dialog)
        self.save_model_action = A("Save calibration &model…", self, shortcut=QtGui.QKeySequence.Save)
        self.save_model_action.triggered.connect(self.calibration_panel.save_model_dialog)
        self.screenshot_action = A("Save window &picture…", self)
        self.screenshot_action.triggered.connect(self._screenshot_dialog)
        # Ctrl+Q everywhere: the platform's standard Quit key is empty on some (X11 without a desktop).
        self.quit_action = A("&Quit", self, shortcut=QtGui.QKeySequence("Ctrl+Q"))
        self.quit_action.triggered.connect(self.close)
        self.connect_action = A("&Connect", self, shortcut=QtGui.QKeySequence("Ctrl+K"))
        self.connect_action.triggered.connect(self.rig_panel.connect_to_port)
        self.disconnect_action = A("&Disconnect", self)
        self.disconnect_action.triggered.connect(self.rig.disconnect_rig)
        self.capture_action = A("Ca&pture", self, shortcut=QtGui.QKeySequence("Ctrl+Space"))
        self.capture_action.setToolTip("Take one shot and analyse it (the camera panel's Capture)")
        self.capture_action.triggered.connect(self.camera.capture)
        self.reset_layout_action = A("&Reset layout", self)
        self.reset_layout_action.triggered.connect(self.reset_layout)

    def _build_menus(self) -> None:
        bar = self.menuBar()
        file = bar.addMenu("&File")
        file.addAction(self.open_image_action)
        file.addAction(self.open_session_action)
        self.recent_menu = file.addMenu("&Recent sessions")
        file.addSeparator()
        file.addAction(self.load_model_action)
        file.addAction(self.save_model_action)
        file.addSeparator()
        file.addAction(self.screenshot_action)
        file.addSeparator()
        file.addAction(self.quit_action)
        rig = bar.addMenu("&Rig")
        rig.addAction(self.connect_action)
        rig.addAction(self.disconnect_action)
        rig.addAction(self.capture_action)
        rig.addSeparator()
        rig.addAction(self.stop_action)
        view = bar.addMenu("&View")
        for dock in self.docks.values():
            view.addAction(dock.toggleViewAction())
        view.addSeparator()
        view.addAction(self.reset_layout_action)
        build_help_menu(self, bar.addMenu("&Help"))

        tools = QtWidgets.QToolBar("STOP", self)
        tools.setObjectName("toolbar-stop")
        tools.setMovable(False)
        tools.setFloatable(False)
        tools.setToolButtonStyle(QtCore.Qt.ToolButtonTextOnly)
        tools.addAction(self.stop_action)
        button = tools.widgetForAction(self.stop_action)
        button.setObjectName("toolbar-stop-button")
        button.setStyleSheet(f"QToolButton {{ {dialogs.STOP_BUTTON_STYLE} }}")
        tools.addSeparator()
        tools.addAction(self.capture_action)
        self.stop_toolbar = tools
        self.addToolBar(QtCore.Qt.TopToolBarArea, tools)

    def _build_status(self) -> None:
        sb = self.statusBar()
        self.status_link = Indicator("OFFLINE", "off")
        self.status_speed = QtWidgets.QLabel("— m/s")
        self.status_speed.setMinimumWidth(150)
        self.status_stable = Indicator("UNSTABLE", "off")
        self.status_armed = Indicator("IDLE", "off")
        self.status_fault = Indicator("NO FAULT", "off")
        for w in (self.status_link, self.status_speed, self.status_stable, self.status_armed,
                  self.status_fault):
            sb.addPermanentWidget(w)

    def _wire(self) -> None:
        log = self.log_panel.add
        self.rig.log.connect(lambda level, text: log("rig", level, text))
        self.camera.log.connect(lambda level, text: log("camera", level, text))
        self.session.log.connect(lambda level, text: log("session", level, text))
        self.analysis.error.connect(lambda text: log("pipeline", "error", text))
        self.analysis.error.connect(lambda text: self.statusBar().showMessage(text, 8000))
        self.analysis.notice.connect(lambda text: log("pipeline", "warning", text))
        self.analysis.notice.connect(lambda text: self.statusBar().showMessage(text, 8000))
        self.rig.fault.connect(lambda f: self.statusBar().showMessage(f"FAULT: {f}", 15000))
        self.rig.command_failed.connect(
            lambda cmd, msg: self.statusBar().showMessage(f"{cmd}: {msg}", 8000))
        self.camera.frame.connect(
            lambda image, label, t, meta: self.analysis.show_frame(image, label, t_frame=t, meta=meta))
        self.camera_panel.open_button.clicked.connect(
            lambda: self.camera.open(self.camera_panel.source.currentText().strip()))
        self.camera_panel.capture_button.clicked.connect(self.camera.capture)
        self.camera.opened.connect(lambda spec: self.camera_panel.camera_state.set("CAMERA", "ok"))
        # Each error also in the panel that caused it, not only in the log.
        self.camera.waiting.connect(self.camera_panel.show_waiting)
        self.camera.log.connect(lambda level, text: self.camera_panel.show_problem(text)
                                if level == "error" else None)
        self.analysis.error.connect(self.camera_panel.show_problem)
        self.rig.command_failed.connect(lambda cmd, msg: self.rig_panel.show_problem(f"{cmd}: {msg}"))
        self.camera.closed.connect(lambda: self.camera_panel.camera_state.set("NO CAMERA", "off"))
        self.rig.connected.connect(self._rig_connected)
        self.session.calibration_data.connect(self._calibration_data)
        self.session.capture.connect(self._show_capture)
        self.session.opened.connect(self._remember_session)
        self.camera.opened.connect(lambda spec: self._maybe_autostart())
        self.stop_control.said.connect(lambda text: self.statusBar().showMessage(text, 8000))
        self.rig_panel.stop_button.clicked.connect(self.stop_control.ramp_down)
        self.session_panel.stop_button.clicked.connect(self.stop_control.stop_session)
        self._autostart = False

    # -- behaviour ----------------------------------------------------------------------
    def dialog_blocked_widgets(self):
        """What a dialog disables while it is open (:mod:`.dialogs`): all but the STOP toolbar."""
        return [self.menuBar(), self.centralWidget(), *self.docks.values()]

    def _rig_connected(self, url: str) -> None:
        self.settings.setValue("rig/port", url)
        spec = self.camera_panel.source.currentText().strip()
        # The simulated camera renders from the simulated rig: (re)open it against this rig.
        if spec and (self.camera.camera is None or spec.startswith("sim")):
            self.camera.open(spec)

    def start_when_ready(self) -> None:
        """Run the loaded plan as soon as the rig is connected and the camera open."""
        self._autostart = True
        self._maybe_autostart()

    def _maybe_autostart(self) -> None:
        if self._autostart and self.rig.driver is not None and self.camera.camera is not None:
            self._autostart = False
            self.session_panel.run()

    def _show_capture(self, row) -> None:
        # The newest capture of a running session goes to the analysis as it arrives, not at
        # the next display tick (a burst is coalesced by the analysis worker).
        if self.session.running and row.get("path"):
            self.analysis.open_image(row["path"], t_frame=row.get("t_frame"), label=folder_label(row))

    def _calibration_data(self, folder, pipeline, estimator) -> None:
        self.calibration_panel.set_session(folder, pipeline=pipeline, estimator=estimator)

    def open_session(self, folder) -> None:
        self.session.open_finished(folder)

    def _open_session_dialog(self) -> None:
        folder = dialogs.existing_folder(self, "Open session folder",
                                         str(self.settings.value("session/dir", "")))
        if folder:
            self.open_session(folder)

    def _remember_session(self, folder: str) -> None:
        recent = [f for f in self.recent_sessions() if f != folder]
        recent.insert(0, folder)
        self.settings.setValue("session/recent", recent[:_MAX_RECENT])
        self.settings.setValue("session/dir", str(Path(folder).parent))
        self._fill_recent()

    def recent_sessions(self) -> list[str]:
        value = self.settings.value("session/recent", [])
        if isinstance(value, str):
            value = [value]
        return [str(v) for v in (value or [])]

    def _fill_recent(self) -> None:
        self.recent_menu.clear()
        recent = self.recent_sessions()
        for i, folder in enumerate(recent):
            action = self.recent_menu.addAction(f"&{i + 1} {folder}")
            action.triggered.connect(lambda checked=False, f=folder: self.open_session(f))
        self.recent_menu.setEnabled(bool(recent))

    def refresh(self) -> None:
        """Display timer: redraw what changed."""
        self.camera_panel.refresh()
        self.rig_panel.refresh()
        self.session_panel.refresh()
        self.calibration_panel.refresh()
        self.log_panel.refresh()
        s = self.rig.state
        if not s.connected:
            self.status_link.set("OFFLINE", "off")
        elif s.link == "lost":
            self.status_link.set("LINK LOST", "bad")
        else:
            self.status_link.set(s.url.split("?")[0] or "ONLINE", "ok")
        known = s.connected and s.link != "lost"
        self.status_speed.setText(f"{fmt(s.measured_mps, '.3f')} / {fmt(s.target_mps, '.3f')} m/s"
                                  if known else "— m/s")
        ind = rig_indicators(s)
        self.status_stable.set(*ind["stable"])
        self.status_armed.set(*(("ARMED", "info") if ind["trigger"][1] == "info" else
                                ("IDLE", "off") if known else ("—", "off")))
        self.status_fault.set(*ind["fault"])

    def reset_layout(self) -> None:
        for dock in self.docks.values():
            dock.setFloating(False)
            dock.show()
        self.restoreState(self._default_state, _LAYOUT_VERSION)

    # -- drag and drop ------------------------------------------------------------------
    def dragEnterEvent(self, event) -> None:
        if event.mimeData().hasUrls():
            event.acceptProposedAction()

    def dropEvent(self, event) -> None:
        self.open_paths([u.toLocalFile() for u in event.mimeData().urls() if u.isLocalFile()])

    def open_paths(self, paths) -> None:
        """Images: show the last one and estimate all with the model; a folder: open it as a session."""
        paths = [Path(p) for p in paths]
        folders = [p for p in paths if p.is_dir()]
        images = [p for p in paths if p.is_file() and is_image_path(p)]
        if folders:
            self.open_session(folders[0])
        if images:
            self.analysis.open_image(images[-1])
            if self.analysis.model is not None:
                self.calibration_panel.estimate_files(images)
                self.docks["calibration"].raise_()

    # -- persistence --------------------------------------------------------------------
    def _restore(self) -> None:
        self._default_state = self.saveState(_LAYOUT_VERSION)
        st = self.settings
        geometry = st.value("window/geometry")
        if geometry is not None:
            self.restoreGeometry(geometry)
        else:
            screen = QtGui.QGuiApplication.primaryScreen()
            avail = screen.availableGeometry() if screen is not None else QtCore.QRect(0, 0, 1500, 950)
            self.resize(min(1500, avail.width()), min(950, avail.height()))
        state = st.value("window/state")
        if state is not None:
            self.restoreState(state, _LAYOUT_VERSION)
        port = st.value("rig/port")
        if port:
            self.rig_panel.set_port(str(port))
        camera = st.value("camera/spec")
        if camera:
            self.camera_panel.source.setEditText(str(camera))
        plan = st.value("session/plan")
        if plan and Path(str(plan)).is_file():
            self.session_panel.load_plan(str(plan), quiet=True)
        # The estimator chosen last time, over the remembered plan's; a remembered model then
        # switches to its own (a model maps only its estimator's values).
        estimator = st.value("analysis/estimator")
        if estimator:
            self.analysis.set_estimator(str(estimator))
        self.session.root = str(st.value("session/root", "runs"))
        model = st.value("calibration/model")
        if model and Path(str(model)).is_file():
            self.analysis.load_model(str(model))
        self._fill_recent()

    def save_settings(self) -> None:
        st = self.settings
        st.setValue("window/geometry", self.saveGeometry())
        st.setValue("window/state", self.saveState(_LAYOUT_VERSION))
        st.setValue("rig/port", self.rig_panel.port_url())
        st.setValue("camera/spec", self.camera_panel.source.currentText().strip())
        st.setValue("analysis/estimator", self.analysis.estimator)
        if self.session_panel.plan_path:
            st.setValue("session/plan", str(self.session_panel.plan_path))
        if self.analysis.model_path:
            st.setValue("calibration/model", str(self.analysis.model_path))
        st.sync()

    # -- misc ---------------------------------------------------------------------------
    def grab_png(self, path) -> Path:
        """Save a picture of the whole window (works offscreen)."""
        self.refresh()
        QtWidgets.QApplication.processEvents()
        path = Path(path)
        if not self.grab().save(str(path), "PNG"):
            raise OSError(f"cannot write {path}")
        return path

    def _screenshot_dialog(self) -> None:
        path = dialogs.save_file(self, "Save window picture", "blurmeter.png", "PNG (*.png)")
        if path:
            self.grab_png(path)

    def _about(self) -> None:
        from .. import __version__

        dialogs.inform(self, "About blurmeter", f"blurmeter {__version__}<br>"
                       "Motion blur against known velocity (MAPE–ROPE–MAQ).")

    def preload_soon(self) -> None:
        """Import, in a thread, what the workers would first import in the middle of a session
        (:func:`_preload_worker_modules`); started once the window is on screen, so the ~1 s of
        scipy and matplotlib no longer delays the window (``blurmeter gui`` calls it; pictures
        and tests need not)."""
        if self._preload is None:
            self._preload = threading.Thread(target=_preload_worker_modules, name="gui-preload",
                                             daemon=True)
            if self._painted:
                self._preload.start()
            else:  # not before the window is on screen: the import would hold the lock meanwhile
                self.first_painted.connect(self._preload.start)

    def paintEvent(self, event) -> None:
        super().paintEvent(event)
        if not self._painted:
            self._painted = True
            self.first_painted.emit()

    def close_without_asking(self) -> bool:
        """Close now, stopping what runs (``--screenshot`` runs, signals): no question asked."""
        self._ask_on_close = False
        return self.close()

    def closeEvent(self, event) -> None:
        """Ask first while the rod turns or a session runs; then stop the motor, end every
        worker thread, leave a running session resumable."""
        if not self._closing:
            if self._ask_on_close and not self._asking:
                self._asking = True
                try:
                    go = self.stop_control.may_quit()
                finally:
                    self._asking = False
                if not go:
                    event.ignore()
                    return
            elif self._asking:  # a second close while the question is open
                event.ignore()
                return
            self._closing = True
            self.display_timer.stop()
            if self.save_on_close:
                self.save_settings()
            self.stop_control.stop_for_quit()  # session told first, then HALT on the stop thread
            self.session.shutdown()      # joins the session thread (stops at its next check)
            self.camera.shutdown()
            self.rig.shutdown()          # HALT again + close the driver
            self.analysis.shutdown()
            self.calibration_panel.shutdown()
            if self._preload is not None and self._preload.is_alive():
                self._preload.join(30.0)  # never end the interpreter in the middle of an import
        super().closeEvent(event)


def _preload_worker_modules() -> None:
    """Import now what the workers would first import in the middle of a session.

    A first import in a worker thread (scipy.stats for the marker-offset references the
    calibration panel judges captures with, matplotlib for the session's calibration figure)
    holds the GIL through its extension modules' set-up: the event loop stood still for up to
    ~200 ms at the first capture (bench/gui_latency.py). Paid once instead, in a thread started
    when the window is on screen (:meth:`MainWindow.preload_soon`): before this, the same ~1 s
    (far more on a loaded machine) delayed the window itself (bench/gui_startup.py).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import scipy.stats  # noqa: F401
