"""The Help menu: the user guide and the rig's documents, the keyboard shortcuts, and what to
put in a problem report (versions of everything the window runs on, the rig's firmware).

The documents are the ``docs/`` folder of a source checkout (they are not part of the
wheel); without one the menu says where they are instead of opening nothing.
"""

from __future__ import annotations

import platform
import sys
from pathlib import Path

from PySide6 import QtCore, QtGui, QtWidgets

from . import dialogs

__all__ = ["DOCUMENTS", "docs_folder", "shortcuts_text", "problem_report", "build_help_menu"]

#: (menu text, file under docs/) of the documents the Help menu opens.
DOCUMENTS = (("&User guide (the window)", "user-guide.md"),
             ("&Sessions and plans", "sessions.md"),
             ("Rig &protocol (serial lines)", "protocol.md"),
             ("&Firmware (build, flash, settings)", "firmware.md"),
             ("Rig &ports and drivers", "rig.md"))
_WHERE = "the docs/ folder of the blurmeter source (where scripts/bootstrap.sh was run)"


def docs_folder() -> Path | None:
    """The checkout's ``docs/`` folder, or None when blurmeter runs from an installed wheel."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "docs" / "user-guide.md").is_file():
            return parent / "docs"
    return None


def shortcuts_text(window) -> str:
    """Every keyboard shortcut of the window's actions, STOP's keys first (HTML)."""
    rows = [("STOP (motor off at once)", " or ".join(
        s.toString(QtGui.QKeySequence.NativeText) for s in window.stop_action.shortcuts()))]
    for action in window.findChildren(QtGui.QAction):
        keys = [s.toString(QtGui.QKeySequence.NativeText) for s in action.shortcuts() if not s.isEmpty()]
        if keys and action is not window.stop_action:
            rows.append((action.text().replace("&", "").rstrip("…"), " or ".join(keys)))
    body = "".join(f"<tr><td>{what}</td><td><b>{keys}</b></td></tr>" for what, keys in rows)
    return ("<table cellspacing='4'>" + body + "</table>"
            "<p>STOP's keys work from anywhere in the window, with a dialog open too. "
            "The mouse wheel changes a number or a choice only once it is clicked into.</p>")


def problem_report(window) -> str:
    """Plain text to paste into a problem report: versions, platform, the rig and its firmware."""
    from .. import __version__

    def version(module: str) -> str:
        try:
            return getattr(__import__(module), "__version__", "?")
        except ImportError:
            return "not installed"

    import PySide6

    app = QtWidgets.QApplication.instance()
    screen = QtGui.QGuiApplication.primaryScreen()
    lines = [f"blurmeter {__version__}",
             f"Python {platform.python_version()} ({sys.executable})",
             f"PySide6 {PySide6.__version__}, Qt {QtCore.qVersion()}, platform "
             f"{app.platformName() if app else '?'}",
             f"numpy {version('numpy')}, scipy {version('scipy')}, pyqtgraph {version('pyqtgraph')}, "
             f"opencv {version('cv2')}, pyserial {version('serial')}",
             f"system {platform.platform()}",
             (f"screen {screen.size().width()}x{screen.size().height()} (logical px), "
              f"scale {screen.devicePixelRatio():g}") if screen is not None else "screen ?"]
    drv = window.rig.driver
    banner = getattr(drv, "banner", None) if drv is not None else None
    if banner is not None:
        lines.append(f"rig {window.rig.state.url}: firmware {banner.firmware_version}, "
                     f"protocol {banner.protocol_version}")
    else:
        lines.append("rig not connected")
    lines.append(f"camera {window.camera.spec or 'none'}; estimator {window.analysis.estimator}; "
                 f"preset {window.analysis.options.preset}")
    return "\n".join(lines)


def _open_document(window, name: str) -> None:
    folder = docs_folder()
    if folder is None:
        dialogs.inform(window, "Document", f"{name} is in {_WHERE}.")
        return
    path = folder / name
    if not QtGui.QDesktopServices.openUrl(QtCore.QUrl.fromLocalFile(str(path))):
        dialogs.inform(window, "Document", f"No program here opens {path}; read it in any text editor.")


def _report_dialog(window) -> None:
    text = problem_report(window)
    QtWidgets.QApplication.clipboard().setText(text)
    html = text.replace("&", "&amp;").replace("<", "&lt;").replace("\n", "<br>")
    dialogs.inform(window, "Report a problem",
                   "<p>Please describe what you did, what you expected and what happened, and "
                   "add the log (Log panel: select, copy) and these lines (already copied to "
                   f"the clipboard):</p><p><tt>{html}</tt></p>")


def build_help_menu(window, menu: QtWidgets.QMenu) -> None:
    """Fill the window's Help menu."""
    for text, name in DOCUMENTS:
        menu.addAction(text, lambda n=name: _open_document(window, n))
    menu.addSeparator()
    window.shortcuts_action = menu.addAction(
        "&Keyboard shortcuts", lambda: dialogs.inform(window, "Keyboard shortcuts", shortcuts_text(window)))
    window.report_action = menu.addAction("&Report a problem…", lambda: _report_dialog(window))
    menu.addSeparator()
    menu.addAction("&About blurmeter", window._about)
