"""Small widgets shared by the panels."""

from __future__ import annotations

import math

import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

__all__ = ["Indicator", "EstimatorChooser", "image_view", "fmt", "fmt_eta", "plain_units", "read_only_table",
           "append_row"]

_COLOURS = {"ok": "#1b8a3a", "warn": "#c27c00", "bad": "#c00000", "off": "#808080", "info": "#1f5fbf"}


class Indicator(QtWidgets.QLabel):
    """A coloured status pill: ``set("STABLE", "ok")``."""

    def __init__(self, text: str = "-", state: str = "off", parent=None):
        super().__init__(parent)
        self.setAlignment(QtCore.Qt.AlignCenter)
        self.setMinimumWidth(70)
        self.state = ""
        self.set(text, state)

    def set(self, text: str, state: str = "off") -> None:
        if text != self.text():
            self.setText(text)
            self.setMinimumWidth(max(70, self.fontMetrics().horizontalAdvance(text) + 18))
        if state != self.state:
            # Restyling re-polishes the widget: only when the state really changes.
            self.state = state
            self.setStyleSheet(f"QLabel {{ background: {_COLOURS[state]}; color: white; "
                               "border-radius: 4px; padding: 2px 6px; font-weight: bold; }")


class EstimatorChooser(QtWidgets.QComboBox):
    """The registered estimators, bound to :attr:`AnalysisPresenter.estimator` both ways, so every
    chooser in the window shows the one choice (``currentData()`` is the registry name)."""

    def __init__(self, analysis, tip: str, parent=None):
        from ..estimators import ESTIMATORS

        super().__init__(parent)
        for i, (name, cls) in enumerate(ESTIMATORS.items()):
            self.addItem(f"{name} ({cls.unit})", name)
            self.setItemData(i, cls.summary, QtCore.Qt.ToolTipRole)
        self.setToolTip(tip)
        self.show_estimator(analysis.estimator)
        self.currentIndexChanged.connect(lambda _i: analysis.set_estimator(self.currentData()))
        analysis.estimator_changed.connect(self.show_estimator)

    def show_estimator(self, name: str) -> None:
        """Show ``name`` without choosing it again."""
        i = self.findData(name)
        if i >= 0 and i != self.currentIndex():
            self.blockSignals(True)
            self.setCurrentIndex(i)
            self.blockSignals(False)


def image_view() -> tuple[pg.GraphicsLayoutWidget, pg.ViewBox, pg.ImageItem]:
    """A pixel-exact image viewer (y down, square pixels)."""
    widget = pg.GraphicsLayoutWidget()
    box = widget.addViewBox(lockAspect=True, invertY=True, enableMenu=False)
    item = pg.ImageItem(axisOrder="row-major")
    box.addItem(item)
    return widget, box, item


def fmt(value, spec: str = ".3f", unit: str = "") -> str:
    """A number with its unit, or an em dash when it is missing/NaN."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return f"{value:{spec}}{(' ' + unit) if unit else ''}"


def fmt_eta(seconds) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "ETA —"
    seconds = int(round(seconds))
    return f"ETA {seconds // 60:d}:{seconds % 60:02d}"


def plain_units(plot) -> None:
    """Keep axis units as written (m/s, px): no automatic mm/s or mpx rescaling."""
    for name in ("left", "bottom"):
        plot.getAxis(name).enableAutoSIPrefix(False)


def read_only_table(columns, *, rows_selectable: bool = True) -> QtWidgets.QTableWidget:
    """A table the user reads (and may select whole rows of) but does not edit."""
    table = QtWidgets.QTableWidget(0, len(columns))
    table.setHorizontalHeaderLabels(list(columns))
    table.verticalHeader().setVisible(False)
    table.setEditTriggers(QtWidgets.QAbstractItemView.NoEditTriggers)
    if rows_selectable:
        table.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectRows)
        table.setSelectionMode(QtWidgets.QAbstractItemView.SingleSelection)
    table.horizontalHeader().setStretchLastSection(True)
    return table


def append_row(table: QtWidgets.QTableWidget, cells) -> int:
    """Add a row of text cells at the bottom; returns its index."""
    r = table.rowCount()
    table.insertRow(r)
    for c, text in enumerate(cells):
        table.setItem(r, c, QtWidgets.QTableWidgetItem(text))
    return r
