"""Small widgets shared by the panels."""

from __future__ import annotations

import math

import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

__all__ = ["Indicator", "ElidedLabel", "guard_wheel", "rig_indicators", "EstimatorChooser", "image_view",
           "fmt", "fmt_eta", "plain_units", "key_above", "read_only_table", "append_row",
           "distinct_names"]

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


class ElidedLabel(QtWidgets.QLabel):
    """A one-line label that never widens its window: text too long for the room it has is
    drawn cut with "…" (``text()`` stays whole; the tooltip shows it). A plain QLabel's size hint
    is its whole text, so one long file name widened the window by 500 px."""

    def __init__(self, text: str = "", parent=None, mode=QtCore.Qt.ElideMiddle):
        super().__init__(text, parent)
        self.mode = mode  # ElideMiddle keeps a path's both ends; ElideRight a reading's start
        self.setSizePolicy(QtWidgets.QSizePolicy.Ignored, QtWidgets.QSizePolicy.Preferred)
        self.setToolTip(text)

    def setText(self, text: str) -> None:  # noqa: N802 - Qt's name
        super().setText(text)
        self.setToolTip(text)

    def minimumSizeHint(self) -> QtCore.QSize:  # noqa: N802
        return QtCore.QSize(40, super().minimumSizeHint().height())

    def sizeHint(self) -> QtCore.QSize:  # noqa: N802
        return QtCore.QSize(min(super().sizeHint().width(), 300), super().sizeHint().height())

    def paintEvent(self, event) -> None:  # noqa: N802
        from PySide6 import QtGui

        painter = QtGui.QPainter(self)
        rect = self.contentsRect()
        shown = self.fontMetrics().elidedText(self.text(), self.mode, rect.width())
        painter.setPen(self.palette().color(self.foregroundRole()))
        painter.drawText(rect, int(self.alignment() | QtCore.Qt.AlignVCenter), shown)


def distinct_names(paths) -> list[str]:
    """Short names that tell ``paths`` apart: the file name, with as many parent folders as it
    takes to differ from every other path's (``0.2/1.jpg`` and ``0.4/1.jpg``, not two ``1.jpg``)."""
    from pathlib import PurePath

    parts = [PurePath(p).parts for p in paths]
    names = []
    for i, mine in enumerate(parts):
        depth = 1
        while depth < len(mine) and any(
                j != i and other[-depth:] == mine[-depth:] and other != mine for j, other in enumerate(parts)):
            depth += 1
        names.append("/".join(mine[-depth:]))
    return names


def rig_indicators(s) -> dict:
    """What the stable/trigger/fault indicators say for a :class:`RigState`: ``{name: (text, style)}``.

    Only what is known: offline or after a lost link the rig's state is unknown (grey "—", never
    the last STABLE or ARMED); a rod at rest is neutral (grey AT REST, not an orange UNSTABLE)."""
    if not s.connected or s.link == "lost":
        lost = s.connected
        return {"stable": ("—", "off"), "trigger": ("—", "off"),
                "fault": ("LINK LOST", "bad") if lost else ("—", "off")}
    target = s.target_mps if math.isfinite(s.target_mps) else 0.0
    measured = s.measured_mps if math.isfinite(s.measured_mps) else 0.0
    at_rest = target <= 0 and abs(measured) < 0.005
    stable = (("STABLE", "ok") if s.stable else ("AT REST", "off") if at_rest else ("UNSTABLE", "warn"))
    armed = s.trigger not in ("IDLE", "")
    faulty = s.fault not in ("NONE", "")
    return {"stable": stable, "trigger": (s.trigger or "IDLE", "info" if armed else "off"),
            "fault": (s.fault, "bad") if faulty else ("NO FAULT", "ok")}


class _WheelGuard(QtCore.QObject):
    def eventFilter(self, obj, event) -> bool:  # noqa: N802 - Qt's name
        if event.type() == QtCore.QEvent.Wheel and not obj.hasFocus():
            event.ignore()  # the scroll area under it scrolls instead
            return True
        return False


_WHEEL_GUARD = None


def guard_wheel(root: QtWidgets.QWidget) -> None:
    """Spin boxes and choosers under ``root`` take the mouse wheel only once clicked into:
    scrolling a form must not change "Images per level" from 10 to 7 on the way."""
    global _WHEEL_GUARD
    if _WHEEL_GUARD is None:
        _WHEEL_GUARD = _WheelGuard()
    for w in [*root.findChildren(QtWidgets.QAbstractSpinBox), *root.findChildren(QtWidgets.QComboBox)]:
        w.setFocusPolicy(QtCore.Qt.StrongFocus)
        w.installEventFilter(_WHEEL_GUARD)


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
        axis = plot.getAxis(name)
        axis.enableAutoSIPrefix(False)
        # pyqtgraph 0.14's enableAutoSIPrefix(False) still applies the prefix of the range at that
        # moment (a duty strip added later showed "rig time (ms)" with 130000 for 130 s): undo it.
        if axis.autoSIPrefixScale != 1.0 or axis.labelUnitPrefix:
            axis.autoSIPrefixScale, axis.labelUnitPrefix = 1.0, ""
            axis._updateLabel()


class _KeyAbove(QtCore.QObject):
    """Keeps a legend above its plot's data as the view resizes: as many columns as fit the
    width (never wider than the view, which would push the data out of it), its row as tall as
    the rows it then needs."""

    def __init__(self, view, plot, legend):
        super().__init__(view)
        self.plot, self.legend = plot, legend
        view.installEventFilter(self)
        self.fit(view.width())

    def eventFilter(self, obj, event):
        if event.type() == QtCore.QEvent.Resize:
            self.fit(event.size().width())
        return False

    def fit(self, width: float) -> None:
        legend, layout = self.legend, self.legend.layout
        room = width - self.plot.getAxis("left").width() - 6
        columns = max(1, len(legend.items))
        while True:
            legend.setColumnCount(columns)
            layout.invalidate()
            if columns == 1 or layout.effectiveSizeHint(QtCore.Qt.MinimumSize).width() <= room:
                break
            columns -= 1
        legend.updateGeometry()
        self.plot.layout.setRowFixedHeight(0, layout.effectiveSizeHint(QtCore.Qt.PreferredSize).height())


_KEY_SPACING = 12  # px between a key's columns


def key_above(view, items, plot=None):
    """A plot's legend in a row of its own above the data (in the title's place), never over the
    curves: a legend inside the view covers data whatever corner it sits in once the dock is short.

    ``view``: the widget showing the plot, a :class:`pyqtgraph.PlotWidget` or (with ``plot``,
    the :class:`pyqtgraph.PlotItem` in it) a ``GraphicsLayoutWidget`` as wide as the plot;
    ``items``: the named plot items (their ``name()`` is the label), in order. Returns the
    :class:`pyqtgraph.LegendItem`.
    """
    plot = plot if plot is not None else view.getPlotItem()
    legend = pg.LegendItem(colCount=len(items), verSpacing=-6, horSpacing=_KEY_SPACING,
                           labelTextSize="8pt")
    legend.layout.setContentsMargins(2, 0, 2, 0)  # its row is height taken from the data
    plot.layout.removeItem(plot.titleLabel)  # the title is unused: its row holds the key
    plot.titleLabel.setVisible(False)
    legend.setParentItem(plot)
    for item in items:
        legend.addItem(item, item.name())
    plot.layout.addItem(legend, 0, 1)
    legend.fitter = _KeyAbove(view, plot, legend)
    return legend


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
