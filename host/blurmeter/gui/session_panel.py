"""Session panel: the plan editor, run/pause/resume/stop, progress with ETA, the captures.

The form edits the keys an operator changes between sweeps; everything else in a loaded
plan (``[rig]``, ``[camera]``, ``[auto_delay]``) is kept as it was. The session measures
with the pipeline panel's options at the moment Run is pressed (they are written into the
plan, so the session folder records them). The form's estimator is the pipeline panel's
chooser (one choice, shown in both places); a loaded plan's estimator becomes the chosen one,
and the calibration is fitted on its values. Click a capture to show its frame and overlay.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from PySide6 import QtCore, QtWidgets

from ..pipeline import PRESETS
from . import dialogs
from ._widgets import EstimatorChooser, Indicator, append_row, fmt, fmt_eta, read_only_table
from .presenters.session import folder_label

__all__ = ["SessionPanel", "plan_pipeline_table"]

_COLUMNS = ("level m/s", "#", "measured m/s", "delay ms", "MAQ px", "valid", "value", "note")
_VALUE_COLUMN = _COLUMNS.index("value")
_STATE_STYLE = {"idle": "off", "running": "info", "paused": "warn", "finished": "ok", "failed": "bad",
                "stopped": "warn", "browsing": "off"}


def plan_pipeline_table(options) -> dict:
    """``[pipeline]`` of a plan for ``options``: the preset and the options that differ from it."""
    base = PRESETS.get(options.preset, PRESETS["reference"])
    changed = {f.name: getattr(options, f.name) for f in dataclasses.fields(options)
               if f.name != "preset" and getattr(options, f.name) != getattr(base, f.name)}
    changed = {k: (list(v) if isinstance(v, tuple) else v) for k, v in changed.items()}
    return {"preset": options.preset, **({"options": changed} if changed else {})}


class SessionPanel(QtWidgets.QWidget):
    def __init__(self, session, analysis, parent=None):
        super().__init__(parent)
        self.session = session
        self.analysis = analysis
        self.plan_path: Path | None = None
        self._base_plan = None  # the loaded plan: keys the form does not show come from here
        self._pending_rows = []
        self._reset_table = False
        self._progress = None

        from ..session import Plan

        d = Plan()
        self.name = QtWidgets.QLineEdit(d.name)
        self.levels = QtWidgets.QLineEdit(", ".join(f"{v:g}" for v in d.levels))
        self.levels.setToolTip("Speeds in m/s: a list (0.1, 0.2, 0.4) or start:stop:step (0.1:1.0:0.1)")
        self.per_level = QtWidgets.QSpinBox()
        self.per_level.setRange(1, 1000)
        self.per_level.setValue(d.per_level)
        self.direction = QtWidgets.QComboBox()
        self.direction.addItems(["CW", "CCW", "alternate"])
        self.auto_delay = QtWidgets.QCheckBox("auto")
        self.auto_delay.setToolTip("Find the delay that centres the marker at each level")
        self.delay = QtWidgets.QDoubleSpinBox()
        self.delay.setRange(0, 60000)
        self.delay.setDecimals(3)
        self.delay.setSuffix(" ms")
        self.auto_delay.toggled.connect(lambda on: self.delay.setEnabled(not on))
        self.auto_delay.setChecked(d.delay_ms == "auto")
        self.settle = self._seconds(d.settle_timeout_s, "Longest wait for the speed to become stable")
        self.shot_timeout = self._seconds(d.shot_timeout_s, "Longest wait from the shutter to its image")
        self.reconnect = self._seconds(d.reconnect_timeout_s, "Port lost: wait this long for it to return")
        self.retries = QtWidgets.QSpinBox()
        self.retries.setRange(0, 20)
        self.retries.setValue(d.retries)
        self.on_unstable = QtWidgets.QComboBox()
        self.on_unstable.addItems(["skip", "stop"])
        self.estimator = EstimatorChooser(
            analysis, "The estimator the calibration is fitted on (the MAQ pipeline runs on every "
                      "image too); the same choice as the pipeline panel's")

        form = QtWidgets.QFormLayout()
        form.addRow("Name", self.name)
        form.addRow("Levels", self.levels)
        form.addRow("Images per level", self.per_level)
        form.addRow("Direction", self.direction)
        delay_row = QtWidgets.QHBoxLayout()
        delay_row.addWidget(self.delay, 1)
        delay_row.addWidget(self.auto_delay)
        form.addRow("Delay", delay_row)
        form.addRow("Settle timeout", self.settle)
        form.addRow("Shot timeout", self.shot_timeout)
        form.addRow("Reconnect timeout", self.reconnect)
        form.addRow("Retries per image", self.retries)
        form.addRow("Level never stable", self.on_unstable)
        form.addRow("Estimator", self.estimator)

        self.load_button = QtWidgets.QPushButton("Load plan…")
        self.save_button = QtWidgets.QPushButton("Save plan…")
        self.run_button = QtWidgets.QPushButton("Run")
        self.pause_button = QtWidgets.QPushButton("Pause")
        self.resume_button = QtWidgets.QPushButton("Resume")
        self.stop_button = QtWidgets.QPushButton("Stop session")
        self.stop_button.setToolTip("End the session at its next safe point (between shots) and ramp the "
                                    "motor down; the folder stays resumable. STOP halts the motor at once")
        self.resume_folder_button = QtWidgets.QPushButton("Resume folder…")
        self.resume_folder_button.setToolTip("Continue an interrupted session folder")
        self.load_button.setToolTip("Read a plan file (TOML) into the form")
        self.save_button.setToolTip("Write the form as a plan file (TOML), with the pipeline options")
        self.run_button.setToolTip("Create a session folder and run the plan with the connected rig and camera")
        self.pause_button.setToolTip("Hold before the next shot (the motor keeps its speed)")
        self.resume_button.setToolTip("Carry on after Pause")
        self.state_pill = Indicator("IDLE", "off")
        buttons = QtWidgets.QGridLayout()
        for i, b in enumerate((self.load_button, self.save_button, self.resume_folder_button)):
            buttons.addWidget(b, 0, i)
        for i, b in enumerate((self.run_button, self.pause_button, self.resume_button, self.stop_button)):
            buttons.addWidget(b, 1, i)
        self.progress_bar = QtWidgets.QProgressBar()
        self.progress_bar.setFormat("%v / %m images")
        self.eta = QtWidgets.QLabel("ETA —")
        prog = QtWidgets.QHBoxLayout()
        prog.addWidget(self.state_pill)
        prog.addWidget(self.progress_bar, 1)
        prog.addWidget(self.eta)
        self.message = QtWidgets.QLabel()
        self.message.setWordWrap(True)
        self.folder_label = QtWidgets.QLabel("")
        self.folder_label.setWordWrap(True)

        self.table = read_only_table(_COLUMNS)
        self.table.setColumnHidden(_VALUE_COLUMN, True)  # shown for estimators other than maq
        self.table.cellClicked.connect(lambda r, c: self.show_capture(r))

        # The form scrolls when the dock is short (a laptop screen), so the table keeps its room.
        form_box = QtWidgets.QWidget()
        form_box.setLayout(form)
        scroll = QtWidgets.QScrollArea()
        scroll.setWidget(form_box)
        scroll.setWidgetResizable(True)
        scroll.setFrameShape(QtWidgets.QFrame.NoFrame)
        scroll.setMinimumHeight(120)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addWidget(scroll, 2)
        lay.addLayout(buttons)
        lay.addLayout(prog)
        lay.addWidget(self.message)
        lay.addWidget(self.folder_label)
        lay.addWidget(self.table, 3)

        self.load_button.clicked.connect(self._load_dialog)
        self.save_button.clicked.connect(self._save_dialog)
        self.run_button.clicked.connect(self.run)
        self.pause_button.clicked.connect(lambda: session.pause())
        self.resume_button.clicked.connect(session.resume_run)
        self.resume_folder_button.clicked.connect(self._resume_dialog)
        session.state.connect(self._state)
        session.progress.connect(lambda d, t, e: setattr(self, "_progress", (d, t, e)))
        session.capture.connect(self._pending_rows.append)
        session.captures_reset.connect(self._reset)
        session.opened.connect(lambda f: self.folder_label.setText(f"Folder: {f}"))
        self._state("idle")

    def _seconds(self, value, tip):
        w = QtWidgets.QDoubleSpinBox()
        w.setRange(0.1, 86400)
        w.setDecimals(1)
        w.setSuffix(" s")
        w.setValue(value)
        w.setToolTip(tip)
        return w

    # -- plan <-> form ------------------------------------------------------------------
    def plan(self):
        """The plan the form describes, with the pipeline panel's options.

        Raises PlanError (or ValueError for unreadable levels) naming the bad field; the plan
        is checked by writing it as TOML and reading it back, as a saved plan would be.
        """
        from ..session import Plan, parse_plan
        from ..sim import SimulationError, parse_levels

        text = self.levels.text().strip()
        try:
            levels = (parse_levels(text) if ":" in text else
                      [float(x) for x in text.replace(";", ",").split(",") if x.strip()])
        except (SimulationError, ValueError) as exc:
            raise ValueError(f"levels {text!r}: {exc}") from None
        base = self._base_plan or Plan()
        plan = dataclasses.replace(
            base, estimator=self.analysis.estimator,
            estimator_params={} if self.analysis.estimator == "maq" else dict(self.analysis.estimator_params),
            name=self.name.text().strip(), levels=tuple(levels),
            per_level=self.per_level.value(), direction=self.direction.currentText(),
            delay_ms="auto" if self.auto_delay.isChecked() else float(self.delay.value()),
            settle_timeout_s=self.settle.value(), shot_timeout_s=self.shot_timeout.value(),
            reconnect_timeout_s=self.reconnect.value(), retries=self.retries.value(),
            on_unstable=self.on_unstable.currentText(),
            pipeline=plan_pipeline_table(self.analysis.options))
        return parse_plan(plan.to_toml(), source="plan editor")

    def show_plan(self, plan) -> None:
        self._base_plan = plan
        self.name.setText(plan.name)
        self.levels.setText(", ".join(f"{v:g}" for v in plan.levels))
        self.per_level.setValue(plan.per_level)
        self.direction.setCurrentText(plan.direction)
        if plan.delay_ms == "auto":
            self.auto_delay.setChecked(True)
        elif isinstance(plan.delay_ms, (int, float)):
            self.auto_delay.setChecked(False)
            self.delay.setValue(float(plan.delay_ms))
        self.settle.setValue(plan.settle_timeout_s)
        self.shot_timeout.setValue(plan.shot_timeout_s)
        self.reconnect.setValue(plan.reconnect_timeout_s)
        self.retries.setValue(plan.retries)
        self.on_unstable.setCurrentText(plan.on_unstable)
        if plan.pipeline:
            self.analysis.set_options(plan.pipeline_options())
        # The plan says which estimator its calibration is fitted on (maq when it says nothing,
        # as `blurmeter session run` reads it).
        self.analysis.set_estimator(plan.estimator, plan.estimator_params)

    def load_plan(self, path, quiet: bool = False) -> bool:
        from ..session import PlanError, load_plan

        try:
            plan = load_plan(path)
        except PlanError as exc:
            self._say(str(exc), True)
            return False
        self.plan_path = Path(path)
        self.show_plan(plan)
        if not quiet:
            self._say(f"Loaded {path}: {len(plan.levels)} levels × {plan.per_level} images.", False)
        return True

    def save_plan(self, path) -> bool:
        from ..session import PlanError

        try:
            plan = self.plan()
            Path(path).write_text(plan.to_toml(), encoding="utf-8")
        except (PlanError, ValueError, OSError) as exc:
            self._say(f"Not saved: {exc}", True)
            return False
        self.plan_path = Path(path)
        self._say(f"Saved {path}.", False)
        return True

    def _load_dialog(self) -> None:
        path = dialogs.open_file(self, "Load plan", "", "Plan (*.toml)")
        if path:
            self.load_plan(path)

    def _save_dialog(self) -> None:
        path = dialogs.save_file(self, "Save plan", "plan.toml", "Plan (*.toml)")
        if path:
            self.save_plan(path)

    def _resume_dialog(self) -> None:
        folder = dialogs.existing_folder(self, "Resume session folder")
        if folder and not self.session.resume(folder):
            self._say(f"Cannot resume: {self.session.refusal}.", True)

    def run(self) -> bool:
        from ..session import PlanError

        try:
            plan = self.plan()
        except (PlanError, ValueError) as exc:
            self._say(f"Cannot run: {exc}", True)
            return False
        if not self.session.start(plan):
            self._say(f"Cannot run: {self.session.refusal}.", True)
            return False
        self._say(f"Running {plan.name}: {len(plan.levels)} levels × {plan.per_level} images.", False)
        return True

    # -- state and table ----------------------------------------------------------------
    def _state(self, state: str) -> None:
        self.state_pill.set(state.upper(), _STATE_STYLE.get(state, "off"))
        if state in ("finished", "failed", "stopped"):
            # "Running …" must not outlive the run: say how it ended, in red when it failed.
            self._say(self.session.outcome, state == "failed")
            self.eta.setText("ETA —")
        running = state in ("running", "paused")
        self.run_button.setEnabled(not running)
        self.resume_folder_button.setEnabled(not running)
        self.pause_button.setEnabled(state == "running")
        self.resume_button.setEnabled(state == "paused")
        self.stop_button.setEnabled(running)

    def _reset(self) -> None:
        self._pending_rows.clear()
        self._reset_table = True

    def refresh(self) -> None:
        if self._reset_table:
            self._reset_table = False
            self.table.setRowCount(0)
            self.table.setColumnHidden(_VALUE_COLUMN, True)
        rows, self._pending_rows[:] = list(self._pending_rows), []
        for row in rows:
            est = row.get("estimator", "maq")
            if est != "maq":
                self.table.setColumnHidden(_VALUE_COLUMN, False)
                self.table.horizontalHeaderItem(_VALUE_COLUMN).setText(f"{est} {row['unit']}")
            note = row["error"]
            if not note and est != "maq" and row.get("measurable") is False:
                note = f"{est} not measurable: {row['estimator_reason']}"
            append_row(self.table, [fmt(row["velocity"], ".3f"), str(row["n"]), fmt(row["measured"], ".3f"),
                                    fmt(row["delay"], ".2f"), fmt(row["maq"], ".2f"),
                                    fmt(row["valid"], ".2f"), fmt(row["value"], ".2f"), note])
        if rows:
            self.table.scrollToBottom()
            self.table.resizeColumnsToContents()
        if self._progress is not None:
            done, total, eta = self._progress
            self._progress = None
            self.progress_bar.setMaximum(max(total, 1))
            self.progress_bar.setValue(min(done, max(total, 1)))
            self.eta.setText(fmt_eta(eta) if self.session.running else "ETA —")

    def show_capture(self, index: int) -> None:
        rows = self.session.rows
        if 0 <= index < len(rows) and rows[index].get("path"):
            self.analysis.open_image(rows[index]["path"], label=folder_label(rows[index]))

    def _say(self, text: str, bad: bool) -> None:
        self.message.setText(text)
        self.message.setStyleSheet("color: #c00000" if bad else "")
