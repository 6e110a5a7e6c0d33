"""Fixtures of the GUI tests: Qt's offscreen platform, a window with throw-away settings,
simulated rig frames on disk."""

from __future__ import annotations

import os

# Before anything imports Qt: with no display Qt would abort the whole test process.
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import cv2  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("PySide6", reason="the GUI extra is not installed (pip install '.[test]')")

from PySide6 import QtCore  # noqa: E402

from blurmeter.sim import render_frame  # noqa: E402

#: Generous: the machine is shared; tests judge values, not time.
WAIT_MS = 60000


@pytest.fixture(autouse=True)
def _qt_fatal_messages_reach_the_terminal(request):
    """Qt's critical and fatal messages are written straight to the terminal as they come.

    pytest-qt keeps Qt's messages for the report of a failing test, but a fatal one aborts the
    process before there is a report: all CI would show is Python's stack at the abort, not
    what Qt said. The file descriptor is the one pytest's faulthandler writes to (the real
    stderr, not the captured one)."""
    from _pytest.faulthandler import fault_handler_stderr_fd_key

    fd = request.config.stash.get(fault_handler_stderr_fd_key, None)
    if fd is None:
        yield
        return
    previous = QtCore.qInstallMessageHandler(None)
    loud = (QtCore.QtMsgType.QtCriticalMsg, QtCore.QtMsgType.QtFatalMsg)

    def handler(kind, context, message):
        if kind in loud:
            where = f" ({context.file}:{context.line})" if context.file else ""
            os.write(fd, f"\n[{request.node.nodeid}] Qt {kind.name}: {message}{where}\n".encode())
        if previous is not None:
            previous(kind, context, message)

    QtCore.qInstallMessageHandler(handler)
    yield
    QtCore.qInstallMessageHandler(previous)


@pytest.fixture(scope="session", autouse=True)
def _analysis_processes_end_before_exit():
    """As ``blurmeter gui`` does once its window has closed: the worker processes end while the
    interpreter still runs normally, not in its exit (blurmeter.gui._analysis_process.shutdown)."""
    yield
    from blurmeter.gui import _analysis_process

    assert _analysis_process.shutdown(), "an analysis worker process had to be terminated"


@pytest.fixture(autouse=True)
def _collect_between_events(qapp):
    """As in the application (blurmeter.gui._gc): Python's cycle collector runs from a timer of
    the GUI thread, not in a worker thread or inside a Qt call; once more after the test's
    windows are gone (this fixture is torn down after make_window)."""
    from blurmeter.gui._gc import collect_between_events

    with collect_between_events():
        yield


@pytest.fixture
def settings(tmp_path):
    return QtCore.QSettings(str(tmp_path / "gui.ini"), QtCore.QSettings.IniFormat)


@pytest.fixture
def make_window(qtbot, settings):
    """Factory: ``make_window()`` -> a shown MainWindow; at teardown closed, its threads joined,
    and deleted before the next test starts."""
    import shiboken6

    from blurmeter.gui.main_window import MainWindow

    made = []

    def make(**kw):
        kw.setdefault("settings", settings)
        win = MainWindow(**kw)
        # Quitting while the rod turns asks; the tests answer yes and keep the questions.
        win.questions = []
        win.stop_control.asker = lambda title, text: win.questions.append(text) or True
        win.show()
        made.append(win)
        return win

    yield make
    for win in made:
        win.close()
        running = [t.objectName() for t in _threads(win) if not t.wait(WAIT_MS)]
        assert not running, f"threads {running} still running after close"
        win.deleteLater()
    # Deleted here, not in whichever event loop the next test happens to run first (as
    # qtbot.addWidget's deleteLater would be): whatever goes wrong while a window is torn down
    # is reported against the test that made it.
    QtCore.QCoreApplication.sendPostedEvents(None, QtCore.QEvent.DeferredDelete)
    alive = [type(w).__name__ for w in made if shiboken6.isValid(w)]
    made.clear()
    assert not alive, f"{alive} not deleted at teardown"


def _threads(win):
    from PySide6.QtCore import QThread

    return win.findChildren(QThread)


@pytest.fixture(scope="session")
def frames(tmp_path_factory):
    """Simulated rig frames as PNG: {speed m/s: [path, path]} for 0.2, 0.4, 0.6, 0.8 m/s."""
    folder = tmp_path_factory.mktemp("frames")
    out = {}
    for v in (0.2, 0.4, 0.6, 0.8):
        paths = []
        for seed in (1, 2):
            rgb = render_frame(v, seed=seed).image
            p = folder / f"v{v:.1f}_{seed}.png"
            cv2.imwrite(str(p), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            paths.append(p)
        out[v] = paths
    return out
