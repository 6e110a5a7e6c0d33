"""Rig panel: port, connect, speed/direction/delay, arm/fire/stop, indicators, live speed plot.

The plot shows the rig's own telemetry (``TEL`` lines, time on the rig's clock): target and
measured speed with the ±tolerance band of the stability gate, and the motor's PWM duty
below, over a rolling window. It is redrawn by the window's display timer, never per sample.
"""

from __future__ import annotations

import time

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from ._widgets import ElidedLabel, Indicator, fmt, plain_units, rig_indicators

__all__ = ["RigPanel", "SIMULATED_PORTS"]

#: Always offered, above the serial ports found on the machine.
SIMULATED_PORTS = ("sim://?speedup=20", "simavr://")
#: Redraw rate of the speed plot (the window's display timer runs at 30 Hz).
PLOT_HZ = 10
#: Below this height of the plot area (px) only the speed plot is drawn, not the duty strip.
DUTY_MIN_PLOTS_PX = 220
#: Samples drawn per trace: about one per pixel of the plot's width (a redraw's cost grows
#: with the points; 1500 cost the GUI thread ~15 ms a redraw, bench/gui_latency.py --profile).
PLOT_POINTS = 600


def serial_ports() -> list[tuple[str, str]]:
    """(device, description) of the serial ports on this machine; empty if none or unavailable."""
    try:
        from ..rig import list_ports
    except ImportError:  # pragma: no cover - the driver is part of the package
        return []
    out = []
    for p in list_ports():
        device = getattr(p, "device", str(p))
        desc = getattr(p, "description", "") or ""
        out.append((device, desc))
    return out


class RigPanel(QtWidgets.QWidget):
    def __init__(self, rig, parent=None):
        super().__init__(parent)
        self.rig = rig
        self._drawn = None  # (buffer version, window) last drawn
        self._drawn_at = 0.0

        self.port = QtWidgets.QComboBox()
        self.port.setEditable(True)
        self.port.setMinimumWidth(180)
        self.refresh_ports = QtWidgets.QPushButton("↻")
        self.refresh_ports.setToolTip("Look for serial ports again")
        self.refresh_ports.setFixedWidth(32)
        self.connect_button = QtWidgets.QPushButton("Connect")
        self.disconnect_button = QtWidgets.QPushButton("Disconnect")
        self.link_state = Indicator("OFFLINE", "off")

        self.speed = QtWidgets.QDoubleSpinBox()
        self.speed.setRange(0.0, 10.0)
        self.speed.setDecimals(3)
        self.speed.setSingleStep(0.05)
        self.speed.setValue(0.5)
        self.speed.setSuffix(" m/s")
        self.direction = QtWidgets.QComboBox()
        self.direction.addItems(["CW", "CCW"])
        self.direction.setToolTip("Direction the rod turns, sent with Set speed (the protocol's DIR; "
                                  "a change while moving ramps to 0 first)")
        self.speed_button = QtWidgets.QPushButton("Set speed")
        self.delay = QtWidgets.QDoubleSpinBox()
        self.delay.setRange(0.0, 60000.0)
        self.delay.setDecimals(3)
        self.delay.setSuffix(" ms")
        self.delay_button = QtWidgets.QPushButton("Set delay")
        self.shots = QtWidgets.QSpinBox()
        self.shots.setRange(1, 1000)
        self.shots.setPrefix("× ")
        self.shots.setToolTip("Shots Arm takes: one per beam break")
        self.arm_button = QtWidgets.QPushButton("Arm")
        self.fire_button = QtWidgets.QPushButton("Fire")
        self.stop_button = QtWidgets.QPushButton("Ramp down")
        self.stop_button.setToolTip("The protocol's STOP: cancel the trigger and ramp the motor down "
                                    "to 0 (the red STOP switches it off at once)")
        self.clear_button = QtWidgets.QPushButton("Clear fault")
        self.tune_button = QtWidgets.QPushButton("Tune motor")
        self.tune_button.setToolTip("Identify the motor from rest (TUNE: at most 30 s, the board "
                                    "keeps the model); Ramp down or STOP ends it")
        self.motor_model = QtWidgets.QLabel("")
        for button, tip in ((self.speed_button, "Spin the rod at the target speed and direction (SPEED)"),
                            (self.delay_button, "Beam break -> shutter delay of the next shots (DELAY)"),
                            (self.arm_button, "Fire the shutter on the next beam breaks, this many shots (ARM)"),
                            (self.fire_button, "Open the shutter now, wherever the rod is (FIRE)"),
                            (self.clear_button, "Clear a latched fault (stall, overspeed) (CLEAR)"),
                            (self.connect_button, "Open the port and check the firmware's banner"),
                            (self.disconnect_button, "Halt the motor and close the port")):
            button.setToolTip(tip)

        self.stable = Indicator("UNSTABLE", "off")
        self.trigger = Indicator("IDLE", "off")
        self.fault = Indicator("—", "off")
        self.readout = ElidedLabel("—", mode=QtCore.Qt.ElideRight)
        self.problem = QtWidgets.QLabel("")
        self.problem.setWordWrap(True)
        self.problem.setStyleSheet("color: #c00000")
        self.problem.setSizePolicy(QtWidgets.QSizePolicy.Ignored, QtWidgets.QSizePolicy.Preferred)
        self.window_s = QtWidgets.QSpinBox()
        self.window_s.setRange(5, 600)
        self.window_s.setValue(30)
        self.window_s.setSuffix(" s")
        self.window_s.setPrefix("plot ")
        self.window_s.setToolTip("Rolling time window of the plot")

        # Four columns, so the panel fits beside the camera on a laptop screen.
        grid = QtWidgets.QGridLayout()
        grid.addWidget(QtWidgets.QLabel("Port"), 0, 0)
        grid.addWidget(self.port, 0, 1, 1, 2)
        grid.addWidget(self.refresh_ports, 0, 3)
        grid.addWidget(self.connect_button, 1, 1)
        grid.addWidget(self.disconnect_button, 1, 2)
        grid.addWidget(self.link_state, 1, 3)
        grid.addWidget(QtWidgets.QLabel("Target"), 2, 0)
        grid.addWidget(self.speed, 2, 1)
        grid.addWidget(self.direction, 2, 2)
        grid.addWidget(self.speed_button, 2, 3)
        grid.addWidget(QtWidgets.QLabel("Delay"), 3, 0)
        grid.addWidget(self.delay, 3, 1, 1, 2)
        grid.addWidget(self.delay_button, 3, 3)
        grid.addWidget(QtWidgets.QLabel("Shots"), 4, 0)
        grid.addWidget(self.shots, 4, 1)
        grid.addWidget(self.arm_button, 4, 2)
        grid.addWidget(self.fire_button, 4, 3)
        grid.addWidget(self.stop_button, 5, 1)
        grid.addWidget(self.clear_button, 5, 2)
        grid.addWidget(self.window_s, 5, 3)
        grid.addWidget(self.tune_button, 6, 1)
        grid.addWidget(self.motor_model, 6, 2, 1, 2)
        grid.setColumnStretch(1, 1)
        grid.setColumnStretch(2, 1)
        states = QtWidgets.QHBoxLayout()
        for w in (self.stable, self.trigger, self.fault):
            states.addWidget(w)
        states.addWidget(self.readout, 1)  # one line with the indicators: room for the plot

        self.plots = pg.GraphicsLayoutWidget()
        self.plots.setBackground("w")
        self.plots.setMinimumHeight(120)
        self.speed_plot = self.plots.addPlot(row=0, col=0)
        self.speed_plot.setLabel("left", "speed", units="m/s")
        self.speed_plot.showGrid(x=True, y=True, alpha=0.25)
        # The key above the plot, not a legend box inside it: the trace runs along the top
        # once the rod is up to speed, where the box covered it.
        self.speed_plot.setTitle(
            "<span style='color:#1f5fbf'>━ measured</span> &nbsp; "
            "<span style='color:#1b8a3a'>╌ target</span> &nbsp; "
            "<span style='color:#1b8a3a; background:#c8e6cf'>&nbsp;&nbsp;&nbsp;</span> ± tolerance "
            "(stable band)", size="9pt", color="#333333")
        self.duty_plot = pg.PlotItem()  # placed by _show_duty
        self.duty_plot.setLabel("left", "duty")
        self.duty_plot.setLabel("bottom", "rig time", units="s")
        self.duty_plot.setXLink(self.speed_plot)
        self.duty_plot.getAxis("left").setTicks([[(0, "0"), (255, "255")]])
        self._duty_shown = None
        self._show_duty(True)
        self.plots.installEventFilter(self)
        self.duty_plot.setYRange(0, 255)
        plain_units(self.speed_plot)
        plain_units(self.duty_plot)
        self.band_lo = pg.PlotCurveItem(pen=pg.mkPen(None))
        self.band_hi = pg.PlotCurveItem(pen=pg.mkPen(None))
        self.band = pg.FillBetweenItem(self.band_lo, self.band_hi, brush=pg.mkBrush(27, 138, 58, 50))
        self.speed_plot.addItem(self.band)
        self.target_curve = self.speed_plot.plot(pen=pg.mkPen("#1b8a3a", width=2, style=QtCore.Qt.DashLine))
        self.measured_curve = self.speed_plot.plot(pen=pg.mkPen("#1f5fbf", width=2))
        self.duty_curve = self.duty_plot.plot(pen=pg.mkPen("#888888", width=1.5), stepMode=None)

        # Tight spacing: at 1280x720 the Rig dock is ~320 px high and the plot needs its share.
        grid.setVerticalSpacing(3)
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.setSpacing(4)
        lay.addLayout(grid)
        lay.addLayout(states)
        lay.addWidget(self.problem)
        lay.addWidget(self.plots, 1)

        self.refresh_ports.clicked.connect(self.fill_ports)
        self.connect_button.clicked.connect(self.connect_to_port)
        self.disconnect_button.clicked.connect(rig.disconnect_rig)
        self.speed_button.clicked.connect(
            lambda: rig.set_speed(self.speed.value(), self.direction.currentText()))
        self.delay_button.clicked.connect(lambda: rig.set_delay(self.delay.value()))
        self.arm_button.clicked.connect(lambda: rig.arm(self.shots.value()))
        self.fire_button.clicked.connect(rig.fire)
        self.clear_button.clicked.connect(rig.clear)
        self.tune_button.clicked.connect(rig.tune)
        rig.changed.connect(self.show_state)
        rig.connected.connect(lambda url: self.show_state())
        rig.disconnected.connect(lambda why: self.show_state())
        self.fill_ports()
        self.show_state()

    def _show_duty(self, on: bool) -> None:
        """The duty strip under the speed plot, or (a short dock) the speed plot alone with the
        time axis: two plots in ~100 px left neither readable."""
        if on == self._duty_shown:
            return
        if on:
            self.plots.addItem(self.duty_plot, row=1, col=0)
            self.plots.ci.layout.setRowMaximumHeight(1, 80)
        elif self._duty_shown is not None:
            self.plots.removeItem(self.duty_plot)
        self._duty_shown = on
        axis = self.speed_plot.getAxis("bottom")
        axis.setStyle(showValues=not on)  # one time axis: under the duty strip when it is shown
        self.speed_plot.setLabel("bottom", "" if on else "rig time", units=None if on else "s")

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 - Qt's name
        if obj is self.plots and event.type() == QtCore.QEvent.Resize:
            self._show_duty(event.size().height() >= DUTY_MIN_PLOTS_PX)
        return False

    def fill_ports(self) -> None:
        current = self.port.currentText()
        self.port.clear()
        for url in SIMULATED_PORTS:
            self.port.addItem(url, url)
        for device, desc in serial_ports():
            self.port.addItem(f"{device} — {desc}" if desc else device, device)
        if current:
            self.set_port(current)

    def set_port(self, url: str) -> None:
        i = self.port.findData(url)
        if i >= 0:
            self.port.setCurrentIndex(i)
        else:
            self.port.setEditText(url)

    def port_url(self) -> str:
        text = self.port.currentText().strip()
        i = self.port.findText(text)
        return self.port.itemData(i) if i >= 0 and self.port.itemData(i) else text.split(" — ")[0]

    def connect_to_port(self) -> None:
        url = self.port_url()
        self.problem.setText("")
        if url:
            self.rig.connect_rig(url)

    def show_problem(self, text: str) -> None:
        """A command the rig refused or could not do, shown here as well as in the log."""
        self.problem.setText(text)

    def show_state(self) -> None:
        s = self.rig.state
        on = s.connected
        if not on:
            self.link_state.set("OFFLINE", "off")
        elif s.link == "lost":
            self.link_state.set("LINK LOST", "bad")
        else:
            self.link_state.set("ONLINE", "ok")
        for w in (self.speed_button, self.delay_button, self.arm_button, self.fire_button,
                  self.stop_button, self.clear_button, self.disconnect_button):
            w.setEnabled(on)
        self.connect_button.setEnabled(not on)
        # While TUNE runs every motor command but Stop waits for it (the board says busy).
        for w in (self.speed_button, self.arm_button, self.fire_button, self.tune_button):
            w.setEnabled(on and not s.tuning)
        self.tune_button.setText("Tuning…" if s.tuning else "Tune motor")
        self.motor_model.setText(s.motor_model)
        ind = rig_indicators(s)
        self.stable.set(*ind["stable"])
        self.trigger.set(*ind["trigger"])
        self.fault.set(*ind["fault"])

    def refresh(self) -> None:
        """Redraw the plot from the telemetry buffer (display timer)."""
        # Indicators too: the state is written by the reader thread, so the status bar (read on
        # this same tick) and this panel never disagree while a `changed` signal is queued.
        self.show_state()
        s = self.rig.state
        if s.connected and s.link == "lost":
            self.readout.setText("link lost: speed unknown")
        elif s.connected:
            self.readout.setText(f"measured {fmt(s.measured_mps, '.3f', 'm/s')} · target "
                                 f"{fmt(s.target_mps, '.3f', 'm/s')} · duty {s.duty} · {s.direction}")
        key = (self.rig.samples.version, self.window_s.value())
        now = time.perf_counter()
        # A speed trace needs no more than ~10 redraws a second; each costs a full plot repaint.
        if key == self._drawn or not len(self.rig.samples) or now - self._drawn_at < 1 / PLOT_HZ:
            return
        self._drawn, self._drawn_at = key, now
        t, target, measured, duty = self.rig.samples.window(self.window_s.value(), PLOT_POINTS)
        tol = s.tolerance_mps
        # The target is a staircase: its corners draw the same line (and band) as every sample,
        # at a fraction of the cost of a dashed, antialiased, filled 600-point path.
        tc, yc = staircase_corners(t, target)
        self.band_lo.setData(tc, yc - tol)
        self.band_hi.setData(tc, yc + tol)
        self.target_curve.setData(tc, yc)
        self.measured_curve.setData(t, measured)
        self.duty_curve.setData(t, duty)


def staircase_corners(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The samples of a piecewise-constant trace where it changes (each change's last old and
    first new sample) and its two ends: joined by straight lines they draw exactly the polyline
    of all samples."""
    if len(y) < 3:
        return t, y
    change = np.flatnonzero(y[1:] != y[:-1])
    keep = np.unique(np.concatenate(([0, len(y) - 1], change, change + 1)))
    return t[keep], y[keep]
