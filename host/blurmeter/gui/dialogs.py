"""Dialogs that never hide STOP: file choosers and questions, non-modal to the STOP control.

A modal dialog (Qt's ``QFileDialog.getOpenFileName`` and friends, ``QMessageBox``) blocks every
other window of the application, the STOP button and the STOP shortcuts included: with a file
dialog open the rod kept turning. Here a dialog is shown non-modal and waited for in a local
event loop; while it is open the window's panels and menus are disabled (so nothing else starts
meanwhile) but the STOP toolbar stays live, and Esc / Ctrl+. (application shortcuts, no longer
shadowed by a modal dialog) stop the motor from inside the dialog too. File dialogs also carry a
STOP button of their own, in case they cover the toolbar.

Qt's own (non-native) file dialog is used everywhere: a platform's native dialog may be modal
at the desktop's level, out of the application's hands.
"""

from __future__ import annotations

import weakref
from contextlib import contextmanager

from PySide6 import QtCore, QtWidgets

__all__ = ["set_host", "run_dialog", "open_file", "open_files", "save_file", "existing_folder", "ask",
           "inform", "STOP_BUTTON_STYLE"]

STOP_BUTTON_STYLE = ("background: #c00000; color: white; font-weight: bold; padding: 6px 22px;"
                     " border-radius: 4px;")
_host = None  # weakref to the main window: what to disable, whose STOP to offer


def set_host(window) -> None:
    """Register the main window: it provides ``stop_control`` and ``dialog_blocked_widgets()``."""
    global _host
    _host = weakref.ref(window)


def _window():
    return _host() if _host is not None else None


@contextmanager
def _others_disabled():
    win = _window()
    widgets = list(win.dialog_blocked_widgets()) if win is not None else []
    was = [w.isEnabled() for w in widgets]
    for w in widgets:
        w.setEnabled(False)
    try:
        yield
    finally:
        for w, on in zip(widgets, was):
            try:
                w.setEnabled(on)
            except RuntimeError:  # deleted with the window meanwhile
                pass


def run_dialog(dialog: QtWidgets.QDialog) -> int:
    """Show ``dialog`` non-modal, wait for it in a local event loop, return its result code."""
    dialog.setModal(False)
    dialog.setWindowModality(QtCore.Qt.NonModal)
    loop = QtCore.QEventLoop()
    dialog.finished.connect(loop.quit)
    dialog.destroyed.connect(loop.quit)
    with _others_disabled():
        dialog.show()
        dialog.raise_()
        dialog.activateWindow()
        loop.exec()
    try:
        return dialog.result()
    except RuntimeError:  # destroyed (the window closed under it)
        return QtWidgets.QDialog.Rejected


def _file_dialog(parent, caption, directory, filters, mode, accept=QtWidgets.QFileDialog.AcceptOpen):
    dlg = QtWidgets.QFileDialog(parent, caption, str(directory or ""), filters or "")
    dlg.setOption(QtWidgets.QFileDialog.DontUseNativeDialog, True)
    dlg.setFileMode(mode)
    dlg.setAcceptMode(accept)
    if mode == QtWidgets.QFileDialog.Directory:
        dlg.setOption(QtWidgets.QFileDialog.ShowDirsOnly, True)
    win = _window()
    lay = dlg.layout()
    if win is not None and isinstance(lay, QtWidgets.QGridLayout):
        stop = QtWidgets.QPushButton("STOP")
        stop.setObjectName("dialog-stop")
        stop.setAutoDefault(False)
        stop.setStyleSheet(STOP_BUTTON_STYLE)
        stop.setToolTip("Halt the motor now (Esc, Ctrl+.); the dialog stays open")
        stop.clicked.connect(lambda: win.stop_control.stop("the dialog's STOP"))
        lay.addWidget(stop, lay.rowCount(), 0, 1, lay.columnCount())
    dlg.setAttribute(QtCore.Qt.WA_DeleteOnClose, False)
    return dlg


def _chosen(dlg) -> list[str]:
    ok = run_dialog(dlg) == QtWidgets.QDialog.Accepted
    files = dlg.selectedFiles() if ok else []
    dlg.deleteLater()
    return files


def open_file(parent, caption: str, directory="", filters: str = "") -> str:
    """One existing file, or "" when cancelled."""
    files = _chosen(_file_dialog(parent, caption, directory, filters, QtWidgets.QFileDialog.ExistingFile))
    return files[0] if files else ""


def open_files(parent, caption: str, directory="", filters: str = "") -> list[str]:
    """Existing files (possibly none)."""
    return _chosen(_file_dialog(parent, caption, directory, filters, QtWidgets.QFileDialog.ExistingFiles))


def save_file(parent, caption: str, path="", filters: str = "") -> str:
    """A file name to write (``path``: the proposed folder/name), or "" when cancelled."""
    dlg = _file_dialog(parent, caption, path, filters, QtWidgets.QFileDialog.AnyFile,
                       QtWidgets.QFileDialog.AcceptSave)
    files = _chosen(dlg)
    return files[0] if files else ""


def existing_folder(parent, caption: str, directory="") -> str:
    """An existing folder, or "" when cancelled."""
    files = _chosen(_file_dialog(parent, caption, directory, "", QtWidgets.QFileDialog.Directory))
    return files[0] if files else ""


def ask(parent, title: str, text: str) -> bool:
    """A yes/no question (No is the default); True for yes."""
    box = QtWidgets.QMessageBox(QtWidgets.QMessageBox.Question, title, text,
                                QtWidgets.QMessageBox.Yes | QtWidgets.QMessageBox.No, parent)
    box.setDefaultButton(QtWidgets.QMessageBox.No)
    box.setAttribute(QtCore.Qt.WA_DeleteOnClose, False)
    run_dialog(box)
    yes = box.clickedButton() is box.button(QtWidgets.QMessageBox.Yes)
    box.deleteLater()
    return yes


def inform(parent, title: str, text: str) -> None:
    """A message with an OK button."""
    box = QtWidgets.QMessageBox(QtWidgets.QMessageBox.Information, title, text,
                                QtWidgets.QMessageBox.Ok, parent)
    box.setTextFormat(QtCore.Qt.RichText)
    box.setTextInteractionFlags(QtCore.Qt.TextBrowserInteraction)
    run_dialog(box)
    box.deleteLater()
