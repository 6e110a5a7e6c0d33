"""Calibration panel: the estimator's value against velocity, the fitted curves, their metrics,
the model file.

The data are per-image (velocity, value, valid ratio) triples from a running or finished
session; the value is the session's estimator's (the image MAQ for ``maq``), and the value
axis, the model file and the estimates carry that estimator and its unit. Both degrees (2 and 3) are fitted on the full range and on the restricted range
(v <= 0.7 m/s by default, the paper's "07max") with :func:`blurmeter.calibration.calibrate`,
off the GUI thread. The chosen fit is drawn with its 95 % prediction band
(±1.96 × the model's one-image error, :attr:`CalibrationModel.calibration_sd_mps`) and can
be saved as a model file; a loaded model estimates the velocity of any image opened or
dropped on the window.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from ..calibration import CalibrationError, CalibrationModel, calibrate
from ..imageio import read_image
from . import dialogs
from ._widgets import ElidedLabel, append_row, distinct_names, fmt, key_above, plain_units, read_only_table
from .presenters.analysis import measure_image
from .workers import JobThread

__all__ = ["CalibrationPanel", "Fits"]

_STYLE = {  # (degree, subset) -> pen
    (2, "restricted"): pg.mkPen("#1f77b4", width=2),
    (3, "restricted"): pg.mkPen("#1f77b4", width=2, style=QtCore.Qt.DashLine),
    (2, "full"): pg.mkPen("#d62728", width=2),
    (3, "full"): pg.mkPen("#d62728", width=2, style=QtCore.Qt.DashLine),
}
#: Redraws per second of the plot and table while fits keep arriving.
REDRAW_HZ = 2
# Two-line headers (name over unit): the nine columns fit beside the plot on a 1280 px screen.
_METRICS = ("fit", "levels", "images", "R²", "RMSE\nm/s", "CV MAE\nm/s", "CV RMSE\nm/s", "max |e|\nm/s",
            "mono-\ntonic")
_METRIC_TIPS = ("degree and velocity range of the fit", "velocity levels fitted", "images fitted",
                "R² of the level means", "RMSE of the level means, m/s",
                "leave-one-level-out cross-validated mean absolute error, m/s",
                "leave-one-level-out cross-validated RMSE, m/s", "largest |error| of an image, m/s",
                "velocity rises with the value over the fitted span (else the curve cannot be inverted)")


@dataclass
class Fits:
    """The four fits of one data set, keyed ``(degree, subset)``; failures keep their reason.

    ``maq`` holds the values fitted (the estimator's; NaN for an image left out). ``records``:
    the session's :class:`~blurmeter.batch.ImageRecord` list when the data came from a session
    folder (a saved model then records what ``blurmeter estimate`` checks), else None.
    """

    reports: dict
    errors: dict
    velocity: np.ndarray
    maq: np.ndarray
    max_velocity: float | None
    records: list | None = None
    #: What ``velocity`` is: a session's measured reference speeds, or the nominal levels.
    velocity_source: str = "nominal"

    def fit(self, key):
        report = self.reports.get(key[0])
        if report is None:
            return None
        return report.restricted if key[1] == "restricted" else report.full


def _session_data(folder):
    """``(velocities, values, valid, records)`` of a session folder's captures, judged as
    ``session export`` judges them (an image left out of its fit is NaN here too), with the
    velocities the plan fits on (:func:`blurmeter.batch.fit_velocities`)."""
    from ..batch import fit_velocities
    from ..session import open_session
    from ..session.results import image_records, reference_context

    with open_session(folder) as view:  # opened and closed in this worker thread
        records = [r for r in image_records(view.folder, view.store.captures(),
                                            **reference_context(view.store))
                   if r.ok and math.isfinite(r.velocity)]  # as session export / fit_model take them
        velocity = view.plan.velocity
    return (fit_velocities(records, velocity, what="the session"),
            [r.reading if r.usable else math.nan for r in records], [r.valid_maq for r in records], records)


def _fit_all(velocity, maq, valid, max_velocity, folder=None) -> Fits:
    records, kwargs, source = None, {}, "nominal"
    if folder is not None:
        fv, maq, valid, records = _session_data(folder)
        velocity, kwargs, source = fv.velocity, fv.fit_kwargs(), fv.source
    reports, errors = {}, {}
    for degree in (2, 3):
        try:
            # partial: too few levels below the bound still gives the full-range fit, as
            # `session show` / `calibrate` make it; the restricted row then says why it is missing.
            reports[degree] = calibrate(velocity, maq, degree=degree, max_velocity=max_velocity,
                                        valid=valid, partial=True, **kwargs)
        except CalibrationError as exc:
            errors[degree] = str(exc)
    return Fits(reports, errors, np.asarray(velocity, float), np.asarray(maq, float), max_velocity,
                records, source)


def _estimate_files(paths, options, model, estimator="maq"):
    rows = []
    for path in paths:
        path = Path(path)
        try:
            # Only estimates: the model's estimator with the model's parameters.
            _result, reading, est, note = measure_image(read_image(path), options, estimator, model)
        except Exception as exc:  # one bad file must not lose the others' estimates
            rows.append((str(path), math.nan, None, f"cannot read: {exc}"))
            continue
        rows.append((str(path), reading.value, est, note or ""))
    return rows


#: The value axis of the maq estimator (the paper's name for it).
MAQ_ESTIMATOR = {"name": "maq", "unit": "px", "params": {}}


def value_label(estimator: dict) -> str:
    """Axis and column title of an estimator's values (``image MAQ`` for maq)."""
    return "image MAQ" if estimator["name"] == "maq" else estimator["name"]


class CalibrationPanel(QtWidgets.QWidget):
    """Plot, metrics table, model save/load and estimates of opened images."""

    fitted = QtCore.Signal(object)  # Fits

    def __init__(self, analysis, parent=None):
        super().__init__(parent)
        self.analysis = analysis
        self.fits: Fits | None = None
        self.pipeline = None  # options the MAQs were computed with (a model records them)
        self.source = None
        self.estimator = dict(MAQ_ESTIMATOR)  # whose values the data are (a model records it)
        self._dirty = False
        self._drawn_at = 0.0
        self.worker = JobThread("calibration", self)
        self.worker.done.connect(self._done)
        self.worker.failed.connect(lambda tag, exc: self._message(f"calibration failed: {exc}", True))

        self.plot = pg.PlotWidget(background="w")
        self.plot.setLabel("bottom", "velocity", units="m/s")
        self.plot.showGrid(x=True, y=True, alpha=0.25)
        plain_units(self.plot.getPlotItem())
        self.images = pg.ScatterPlotItem(size=5, pen=None, brush=pg.mkBrush(120, 120, 120, 110),
                                         name="images")
        self.means = pg.ScatterPlotItem(size=9, pen=pg.mkPen("k"), brush=pg.mkBrush("k"),
                                        name="level mean ± sd")
        self.errors = pg.ErrorBarItem(pen=pg.mkPen("k", width=1.5), beam=0.01)
        self.plot.addItem(self.images)
        self.plot.addItem(self.errors)
        self.plot.addItem(self.means)
        self.curves = {}
        for key, pen in _STYLE.items():
            self.curves[key] = self.plot.plot([], [], pen=pen, name=f"deg {key[0]}, {key[1]}")
        self.band_lo = pg.PlotCurveItem(pen=pg.mkPen(None))
        self.band_hi = pg.PlotCurveItem(pen=pg.mkPen(None))
        self.band = pg.FillBetweenItem(self.band_lo, self.band_hi, brush=pg.mkBrush(31, 119, 180, 45))
        self.plot.addItem(self.band)
        self.estimates_marks = pg.ScatterPlotItem(size=11, symbol="star", pen=pg.mkPen("#8a2be2"),
                                                  brush=pg.mkBrush("#8a2be2"), name="estimates")
        self.plot.addItem(self.estimates_marks)
        self.legend = key_above(self.plot,
                                [self.images, self.means, *self.curves.values(), self.estimates_marks])

        self.table = read_only_table(_METRICS)
        for c, tip in enumerate(_METRIC_TIPS):
            self.table.horizontalHeaderItem(c).setToolTip(tip)
        self.table.horizontalHeader().setStretchLastSection(False)
        self.table.setVerticalScrollBarPolicy(QtCore.Qt.ScrollBarAlwaysOff)
        self.table.itemSelectionChanged.connect(self._selected)

        self.max_velocity = QtWidgets.QDoubleSpinBox()
        self.max_velocity.setRange(0.05, 20.0)
        self.max_velocity.setSingleStep(0.05)
        self.max_velocity.setValue(0.7)
        self.max_velocity.setSuffix(" m/s")
        self.max_velocity.setToolTip("Upper velocity of the restricted fit (the paper's 07max)")
        self.max_velocity.editingFinished.connect(self.refit)
        self.save_button = QtWidgets.QPushButton("Save model…")
        self.save_button.setEnabled(False)
        self.save_button.clicked.connect(self.save_model_dialog)
        self.load_button = QtWidgets.QPushButton("Load model…")
        self.load_button.clicked.connect(self.load_model_dialog)
        self.estimate_button = QtWidgets.QPushButton("Estimate images…")
        self.estimate_button.clicked.connect(self._estimate_dialog)
        self.model_label = ElidedLabel("No model loaded.", mode=QtCore.Qt.ElideRight)  # whole: tooltip
        # One line (whole text in the tooltip; each failed fit's reason is in its row's tooltip too).
        self.message = ElidedLabel("", mode=QtCore.Qt.ElideRight)
        self.message.setVisible(False)

        self.estimates = read_only_table(["image", "MAQ px", "v m/s", "± m/s", "note"],
                                         rows_selectable=False)
        self._estimate_paths: list[str] = []  # full path of each estimates row
        self._label_axis(self.estimator)

        controls = QtWidgets.QHBoxLayout()
        controls.addWidget(QtWidgets.QLabel("restricted to"))
        controls.addWidget(self.max_velocity)
        controls.addWidget(self.model_label, 1)
        for b, tip in ((self.save_button, "Save the fit selected in the table as a model file (JSON) and "
                                          "estimate with it"),
                       (self.load_button, "Read a model file: every image opened or dropped gets its velocity"),
                       (self.estimate_button, "Estimate the velocity of image files with the loaded model")):
            b.setToolTip(tip)
            controls.addWidget(b)
        # The four fits always in full; the estimates of opened images on a tab of their own
        # (shown when they arrive), so neither squeezes the other to one row in a short dock.
        self._fit_table_height()
        self.tabs = QtWidgets.QTabWidget()
        self.tabs.setDocumentMode(True)
        self.tabs.addTab(self.table, "Fits")
        self.tabs.addTab(self.estimates, "Estimates")
        self.tabs.setTabToolTip(1, "Velocity of images opened or dropped on the window, with the loaded model")
        right = QtWidgets.QWidget()
        rl = QtWidgets.QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.addWidget(self.message)
        rl.addWidget(self.tabs, 1)
        split = QtWidgets.QSplitter()
        split.addWidget(self.plot)
        split.addWidget(right)
        split.setSizes([480, 560])
        split.setStretchFactor(0, 1)
        # The controls and the model in one row across the panel: a short dock keeps its height
        # for the fits.
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.setSpacing(4)
        lay.addLayout(controls)
        lay.addWidget(split)
        analysis.model_changed.connect(self._model_changed)

    def _fit_table_height(self) -> None:
        """Room for the header and the four fits, no less: the table never hides a fit."""
        t = self.table
        t.verticalHeader().setSectionResizeMode(QtWidgets.QHeaderView.Fixed)
        t.verticalHeader().setDefaultSectionSize(t.fontMetrics().height() + 6)
        t.resizeColumnsToContents()
        header = t.horizontalHeader().sizeHint().height()
        t.setMinimumHeight(header + len(_STYLE) * t.verticalHeader().defaultSectionSize()
                           + 2 * t.frameWidth())

    # -- data in --------------------------------------------------------------------------
    def set_data(self, velocity, maq, valid=None, *, pipeline=None, source=None, estimator=None) -> None:
        """Fit per-image data (m/s, the estimator's unit, 0-1) in the worker; the plot follows on
        the next tick. ``estimator``: ``{"name", "unit", "params"}`` of the values (default maq)."""
        self.pipeline = pipeline if pipeline is not None else self.analysis.options
        self.source = source
        self.estimator = dict(estimator) if estimator is not None else dict(MAQ_ESTIMATOR)
        self._label_axis(self.estimator)
        self._data = (list(velocity), list(maq), None if valid is None else list(valid), None)
        self.refit()

    def set_session(self, folder, *, pipeline=None, estimator=None) -> None:
        """Fit a session folder's captures (read in the worker, judged as ``session export``
        judges them); a saved model then carries the offsets and spans ``estimate`` checks."""
        self.pipeline = pipeline if pipeline is not None else self.analysis.options
        self.source = str(folder)
        self.estimator = dict(estimator) if estimator is not None else dict(MAQ_ESTIMATOR)
        self._label_axis(self.estimator)
        self._data = (None, None, None, str(folder))
        self.refit()

    def refit(self) -> None:
        if getattr(self, "_data", None) is None:
            return
        v, q, w, folder = self._data
        self.worker.submit("fit", _fit_all, v, q, w, float(self.max_velocity.value()), folder,
                           coalesce=True)

    def _done(self, tag, value) -> None:
        if tag == "fit":
            self.fits = value
            self._dirty = True
            self.fitted.emit(value)
        elif tag == "estimate":
            self._show_estimates(value)

    # -- drawing (display timer) ----------------------------------------------------------
    def refresh(self) -> None:
        now = time.perf_counter()
        # A refit per capture is redrawn at most twice a second: the fit changes slowly and a
        # redraw (four curves, band, table) is one of the heavier things the GUI thread does.
        if not self._dirty or now - self._drawn_at < 1 / REDRAW_HZ:
            return
        self._dirty, self._drawn_at = False, now
        fits = self.fits
        ok = np.isfinite(fits.velocity) & np.isfinite(fits.maq)
        self.images.setData(fits.velocity[ok], fits.maq[ok])
        levels = next(iter(fits.reports.values())).levels if fits.reports else []
        lv = [x for x in levels if x.n > 0]
        xs = np.array([x.velocity for x in lv])
        ys = np.array([x.maq_mean for x in lv])
        sd = np.nan_to_num(np.array([x.maq_sd for x in lv]), nan=0.0)
        self.means.setData(xs, ys)
        self.errors.setData(x=xs, y=ys, height=2 * sd)
        self.table.setRowCount(0)
        self._keys = []
        for key in _STYLE:
            fit = fits.fit(key)
            curve = self.curves[key]
            if fit is None:
                curve.setData([], [])
                report = fits.reports.get(key[0])
                reason = fits.errors.get(key[0]) or (report.errors.get(key[1]) if report is not None
                                                     else None) or "not fitted"
                self._add_row(key, None, reason)
                continue
            q = np.linspace(fit.maq_range[0], fit.maq_range[1], 120)
            curve.setData(fit.predict(q), q)
            self._add_row(key, fit, None)
        self.table.resizeColumnsToContents()
        errs = "; ".join([f"degree {d}: {e}" for d, e in fits.errors.items()]
                         + [f"degree {d}, {k}: {e}" for d, r in fits.reports.items()
                            for k, e in r.errors.items()])
        self._message(errs, bool(errs))
        if self.table.rowCount():
            self.table.selectRow(0)
        self._selected()

    def _add_row(self, key, fit, reason) -> None:
        self._keys.append(key)
        sub = "v ≤ " + fmt(self.fits.max_velocity, ".2f") if key[1] == "restricted" else "full"
        cells = [f"deg {key[0]}, {sub}"]
        if fit is None:
            # The reason in full below the table and in the row's tooltip: as cell text it made
            # the last column as wide as a sentence and pushed it out of sight.
            cells += ["—"] * (len(_METRICS) - 2) + ["no fit"]
        else:
            # As many coefficients as levels: the curve passes through every level mean, so R²
            # and RMSE on the means say nothing. Only the cross-validated columns mean something.
            exact = fit.n_levels <= fit.degree + 1
            cells += [str(fit.n_levels), str(fit.n_images), "exact" if exact else fmt(fit.r2, ".4f"),
                      "—" if exact else fmt(fit.rmse, ".4f"),
                      fmt(fit.cv_mae, ".4f"), fmt(fit.cv_rmse, ".4f"), fmt(fit.max_error, ".4f"),
                      "yes" if fit.monotonic else "NO"]
        r = append_row(self.table, cells)
        if fit is None:
            for c in range(len(cells)):
                self.table.item(r, c).setToolTip(f"not fitted: {reason}")
        if fit is not None and fit.n_levels <= fit.degree + 1:
            for c in (3, 4):
                self.table.item(r, c).setToolTip(
                    f"{fit.n_levels} levels, {fit.degree + 1} coefficients: the curve passes through "
                    "every level mean, so R² and RMSE are meaningless; judge the CV columns")

    def selected_key(self):
        rows = self.table.selectionModel().selectedRows() if self.table.selectionModel() else []
        if not rows or not getattr(self, "_keys", None):
            return None
        return self._keys[rows[0].row()]

    def selected_fit(self):
        key = self.selected_key()
        return None if key is None or self.fits is None else self.fits.fit(key)

    def _selected(self) -> None:
        fit = self.selected_fit()
        self.save_button.setEnabled(fit is not None)
        if fit is None:
            self.band_lo.setData([], [])
            self.band_hi.setData([], [])
            return
        sd = next((s for s in (fit.cv_rmse, fit.residual_sd, fit.rmse) if math.isfinite(s)), 0.0)
        q = np.linspace(fit.maq_range[0], fit.maq_range[1], 120)
        v = fit.predict(q)
        self.band_lo.setData(v - 1.96 * sd, q)
        self.band_hi.setData(v + 1.96 * sd, q)

    # -- model file -----------------------------------------------------------------------
    def model_from_selection(self) -> CalibrationModel | None:
        fit = self.selected_fit()
        if fit is None:
            return None
        from ..batch import estimator_record, model_from_records

        pipeline = self.pipeline or self.analysis.options
        est = self.estimator
        if not est.get("params") and est["name"] == "maq":
            est = estimator_record("maq", pipeline)
        source = str(self.source) if self.source else None
        if self.fits.records is not None:
            # As `session export` and `blurmeter calibrate` make it: with the validity span, the
            # marker offsets and the image format of the images fitted.
            return model_from_records(fit, pipeline, self.fits.records, source=source or "session",
                                      estimator=est, velocity_source=self.fits.velocity_source)
        return CalibrationModel.from_fit(fit, pipeline, source=source, estimator=est)

    def save_model(self, path, *, use: bool = True) -> Path | None:
        """Save the selected fit as a model file and (by default) load it for estimates."""
        model = self.model_from_selection()
        if model is None:
            self._message("Select a fitted curve in the table first.", True)
            return None
        try:
            path = model.save(path)
        except OSError as exc:
            self._message(f"cannot save the model: {exc}", True)
            return None
        self._message(f"Saved {path}.", False)
        if use:
            self.analysis.set_model(model, path)
        return path

    def save_model_dialog(self) -> None:
        """Ask where to save the selected fit; proposed: the session folder the data came from."""
        folder = Path(self.source) if self.source and Path(str(self.source)).is_dir() else None
        path = dialogs.save_file(self, "Save calibration model",
                                 str(folder / "calibration.json") if folder else "calibration.json",
                                 "Model (*.json)")
        if path:
            self.save_model(path)

    def load_model_dialog(self) -> None:
        path = dialogs.open_file(self, "Load calibration model", "", "Model (*.json);;All files (*)")
        if path:
            self.analysis.load_model(path)

    def _label_axis(self, estimator: dict) -> None:
        name, unit = value_label(estimator), estimator["unit"]
        self.plot.setLabel("left", name, units=unit)
        self.estimates.horizontalHeaderItem(1).setText(f"{name} {unit}")

    def _model_changed(self, model) -> None:
        if model is None:
            self.model_label.setText("No model loaded.")
            return
        if getattr(self, "_data", None) is None:
            # Nothing plotted yet: the axis is the model's value axis.
            self._label_axis(model.estimator)
        where = f" from {self.analysis.model_path.name}" if self.analysis.model_path else ""
        lo, hi = model.maq_range_px
        est = model.estimator
        self.model_label.setText(f"Model{where}: degree {model.degree}, {value_label(est)} "
                                 f"{lo:.2f}–{hi:.2f} {est['unit']} (estimator {est['name']}), "
                                 f"one-image error {fmt(model.calibration_sd_mps, '.4f', 'm/s')}, "
                                 f"preset {model.pipeline.get('preset')}")

    # -- estimates ------------------------------------------------------------------------
    def estimate_files(self, paths) -> bool:
        """Estimate the velocity of image files with the loaded model (in the worker)."""
        model = self.analysis.model
        if model is None:
            self._message("Load or save a calibration model first: there is nothing to estimate with.",
                          True)
            return False
        from .presenters.analysis import model_estimator_note

        note = model_estimator_note(model, self.analysis.estimator)
        if note is not None:
            self._message(note[0].upper() + note[1:] + ".", True)
            return False
        diffs = model.differences(self.analysis.options)
        if diffs:
            self._message("The model was made with other pipeline settings ("
                          + ", ".join(d[0] for d in diffs[:4]) + "): no estimates.", True)
            return False
        # Estimates are marked on the plot only where its value axis is the model's.
        self._mark_estimates = (getattr(self, "_data", None) is None
                                or self.estimator["name"] == model.estimator["name"])
        if getattr(self, "_data", None) is None:
            self._label_axis(model.estimator)
        self.worker.submit("estimate", _estimate_files, list(paths), self.analysis.options, model,
                           self.analysis.estimator)
        return True

    def _estimate_dialog(self) -> None:
        paths = dialogs.open_files(self, "Estimate velocity of images", "",
                                   "Images (*.png *.jpg *.jpeg *.tif *.tiff *.bmp)")
        if paths:
            self.estimate_files(paths)

    def _show_estimates(self, rows) -> None:
        xs, ys = [], []
        for path, maq, est, note in rows:
            v = est.velocity_mps if est is not None else math.nan
            u = est.uncertainty_mps if est is not None else math.nan
            exact = est is not None and math.isfinite(v) and not math.isfinite(u)
            cells = [path, fmt(maq, ".2f"), fmt(v, ".3f"), "no ± (exactly determined)" if exact else fmt(u, ".3f"),
                     note or ("in range" if est is not None else "")]
            append_row(self.estimates, cells)
            self._estimate_paths.append(path)
            if est is not None and math.isfinite(v):
                xs.append(v)
                ys.append(maq)
        # Names that tell the files apart (three "1.jpg" from three folders), the whole path
        # in the tooltip; earlier rows are renamed too when a new file shares their name.
        for r, (name, path) in enumerate(zip(distinct_names(self._estimate_paths), self._estimate_paths)):
            item = self.estimates.item(r, 0)
            item.setText(name)
            item.setToolTip(path)
        if xs and getattr(self, "_mark_estimates", True):
            old = self.estimates_marks.getData()
            self.estimates_marks.setData(list(old[0]) + xs, list(old[1]) + ys)
        self.estimates.resizeColumnsToContents()
        self.estimates.scrollToBottom()
        self.tabs.setCurrentWidget(self.estimates)

    def _message(self, text: str, bad: bool) -> None:
        self.message.setText(text)
        self.message.setStyleSheet("color: #c00000" if bad else "")
        self.message.setVisible(bool(text))  # no empty line taken from the table

    def shutdown(self) -> None:
        self.worker.shutdown()
