"""Log panel: what the rig, cameras and sessions report, with timestamps; faults in red.

Entries are buffered as they arrive (from any thread, through :meth:`LogPanel.add`'s
signal) and drawn on the display timer, so a chatty session cannot flood the event loop.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from PySide6 import QtCore, QtGui, QtWidgets

from . import dialogs

__all__ = ["LogPanel", "LogEntry", "LEVELS"]

#: Levels, least to most severe. "fault" is a rig fault or a lost link.
LEVELS = ("debug", "info", "warning", "error", "fault")
_MAX_ROWS = 5000
_BACKGROUND = {"warning": "#fff1c2", "error": "#ffd6d6", "fault": "#ff9d9d"}


@dataclass(frozen=True)
class LogEntry:
    """One line: wall-clock time, where it came from, its level, the text."""

    t: float
    source: str
    level: str
    text: str
    detail: str = ""  # shown as the tooltip (e.g. an internal error's traceback)


class LogPanel(QtWidgets.QWidget):
    """Timestamped log with level highlighting, a faults-only filter, clear and save."""

    _incoming = QtCore.Signal(object)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.entries: list[LogEntry] = []
        self._pending: list[LogEntry] = []
        self.table = QtWidgets.QTreeWidget()
        self.table.setHeaderLabels(["time", "source", "level", "message"])
        self.table.setRootIsDecorated(False)
        self.table.setUniformRowHeights(True)
        self.table.setColumnWidth(0, 95)
        self.table.setColumnWidth(1, 70)
        self.table.setColumnWidth(2, 80)
        self.problems_only = QtWidgets.QCheckBox("Warnings and faults only")
        self.problems_only.toggled.connect(self._refilter)
        self.problems_only.setToolTip("Hide the info and debug lines (nothing is deleted)")
        clear = QtWidgets.QPushButton("Clear")
        clear.clicked.connect(self.clear)
        clear.setToolTip("Empty this list")
        save = QtWidgets.QPushButton("Save…")
        save.clicked.connect(self._save)
        save.setToolTip("Write the whole log to a text file (for a problem report)")
        # Why the last Save failed (red), or where it went; empty until then.
        self.message = QtWidgets.QLabel("")
        self.message.setWordWrap(True)
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.problems_only)
        row.addWidget(self.message, 1)
        row.addWidget(clear)
        row.addWidget(save)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addWidget(self.table, 1)
        lay.addLayout(row)
        self._incoming.connect(self._queue)

    def _queue(self, entry: LogEntry) -> None:
        self._pending.append(entry)

    def add(self, source: str, level: str, text: str, detail: str = "") -> None:
        """Record a line; safe to call from any thread."""
        level = level if level in LEVELS else "info"
        self._incoming.emit(LogEntry(time.time(), source, level, str(text), detail))

    def count(self, level: str | None = None, contains: str | None = None) -> int:
        """Entries recorded so far (drawn or pending) matching ``level`` and ``contains``."""
        return sum(1 for e in self.entries + self._pending
                   if (level is None or e.level == level) and (contains is None or contains in e.text))

    def refresh(self) -> None:
        new, self._pending = self._pending, []
        if not new:
            return
        self.entries.extend(new)
        items = [self._item(e) for e in new]
        self.table.addTopLevelItems(items)
        for item, e in zip(items, new):
            item.setHidden(self._hidden(e))
        excess = self.table.topLevelItemCount() - _MAX_ROWS
        for _ in range(max(0, excess)):
            self.table.takeTopLevelItem(0)
        del self.entries[:max(0, len(self.entries) - _MAX_ROWS)]
        self.table.scrollToBottom()

    def _hidden(self, e: LogEntry) -> bool:
        return self.problems_only.isChecked() and e.level in ("debug", "info")

    def _item(self, e: LogEntry) -> QtWidgets.QTreeWidgetItem:
        stamp = time.strftime("%H:%M:%S", time.localtime(e.t)) + f".{int(e.t * 1000) % 1000:03d}"
        item = QtWidgets.QTreeWidgetItem([stamp, e.source, e.level.upper(), e.text])
        item.setToolTip(3, e.detail or e.text)
        colour = _BACKGROUND.get(e.level)
        if colour:
            for col in range(4):
                item.setBackground(col, QtGui.QBrush(QtGui.QColor(colour)))
        return item

    def _refilter(self) -> None:
        for i, e in enumerate(self.entries[-self.table.topLevelItemCount():]):
            self.table.topLevelItem(i).setHidden(self._hidden(e))

    def clear(self) -> None:
        self.entries.clear()
        self._pending.clear()
        self.table.clear()

    def _save(self) -> None:
        path = dialogs.save_file(self, "Save log", "blurmeter-log.txt", "Text (*.txt)")
        if path:
            self.save(path)

    def save(self, path) -> bool:
        """Write every entry (drawn or pending) to ``path`` as tab-separated text; False when it
        cannot be written (read-only folder, full disk, ...): the panel and the log say why, the
        entries stay and a file already at ``path`` is left as it was."""
        path = Path(path)
        lines = []
        for e in self.entries + self._pending:
            stamp = time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(e.t))
            lines.append(f"{stamp}\t{e.source}\t{e.level}\t{e.text}\n")
        # Written beside it and renamed: a disk that fills up mid-write leaves no half a log.
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        try:
            try:
                tmp.write_text("".join(lines), encoding="utf-8")
                os.replace(tmp, path)
            finally:
                tmp.unlink(missing_ok=True)
        except OSError as exc:
            why = f"log not saved to {path}: {exc.strerror or exc}; the entries are kept, save elsewhere"
            self.message.setText(why)
            self.message.setStyleSheet("color: #c00000")
            self.add("log", "error", why)
            return False
        self.message.setText(f"saved {len(lines)} entries to {path.name}")
        self.message.setStyleSheet("")
        return True
