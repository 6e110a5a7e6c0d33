"""Camera panel: the latest frame with its crop, the pipeline overlay and the numbers.

Left: the whole frame with the analysed crop rectangle. Right: the enlarged crop with the
MAPE candidates, ROPE origins and kept MAQ pairs (:mod:`blurmeter.overlay`). Below: the
image MAQ, the valid ratios, the chosen estimator's value with its unit (when it is not the
MAQ itself) and, with a model loaded, the estimated velocity, its uncertainty and whether
the value lies inside the calibrated span. A number that cannot be
trusted is never shown bare: the reason is printed next to it.
"""

from __future__ import annotations

import time

import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from . import dialogs
from ._widgets import ElidedLabel, Indicator, fmt, image_view
from .presenters.analysis import adopted_note

__all__ = ["CameraPanel", "CAMERA_SOURCES", "overlay_legend_html"]

#: Sources offered in the chooser (the spec is editable: ``folder:PATH``, ``opencv:1`` ...).
CAMERA_SOURCES = ("sim", "folder:", "opencv:0")


def overlay_legend_html() -> str:
    """The overlay's marks in words, each in its colour (:data:`blurmeter.overlay.OVERLAY_COLOURS`)."""
    from ..overlay import OVERLAY_COLOURS

    items = (("p", "●", "MAPE p"), ("p_bar", "●", "MAPE p̄"), ("j_hat", "●", "ROPE ĵ"),
             ("maq", "━", "kept MAQ pair"))
    # The yellow of ĵ is unreadable on white: the mark is coloured, its words are not.
    return " &nbsp; ".join(f"<span style='color: #{bytes(OVERLAY_COLOURS[k]).hex()}'>{mark}</span> {name}"
                           for k, mark, name in items)


class CameraPanel(QtWidgets.QWidget):
    """Shows :class:`~blurmeter.gui.presenters.analysis.FrameResult` objects.

    Drawing happens in :meth:`refresh`, called by the window's display timer, so frames
    arriving faster than the screen can use them cost one redraw per tick, not one each.
    """

    def __init__(self, analysis, camera=None, parent=None):
        super().__init__(parent)
        self.analysis = analysis
        self.camera = camera
        self._pending = None
        self.shown = None  # the FrameResult on screen
        self.latencies: list[float] = []  # frame arrival -> drawn, seconds (bench/gui_latency.py)

        self.source = QtWidgets.QComboBox()
        self.source.setEditable(True)
        self.source.addItems(CAMERA_SOURCES)
        self.source.setToolTip("sim (simulated camera on the rig), folder:PATH (newest image in a "
                               "folder), opencv:N (video device N)")
        self.browse_button = QtWidgets.QPushButton("Folder…")
        self.browse_button.setToolTip("Watch a folder for the camera's new images (tethered capture)")
        self.browse_button.clicked.connect(self._browse_folder)
        self.open_button = QtWidgets.QPushButton("Open camera")
        self.open_button.setToolTip("Open the source above (the simulated camera opens by itself when "
                                    "a simulated rig connects)")
        self.capture_button = QtWidgets.QPushButton("Capture")
        self.capture_button.setToolTip("Take one shot and analyse the frame: timed from the beam break with the trigger "
                                       "delay while the rod spins (ARM,1), a manual FIRE at rest")
        self.image_button = QtWidgets.QPushButton("Open image…")
        self.image_button.setToolTip("Analyse an image file (with a model loaded: estimate its velocity)")
        self.camera_state = Indicator("NO CAMERA", "off")
        top = QtWidgets.QGridLayout()
        top.addWidget(QtWidgets.QLabel("Source"), 0, 0)
        top.addWidget(self.source, 0, 1, 1, 2)
        top.addWidget(self.browse_button, 0, 3)
        top.addWidget(self.open_button, 0, 4)
        top.addWidget(self.camera_state, 1, 1)
        top.addWidget(self.capture_button, 1, 3)
        top.addWidget(self.image_button, 1, 4)
        top.setColumnStretch(2, 1)

        self.frame_widget, self.frame_box, self.frame_item = image_view()
        self.crop_rect = QtWidgets.QGraphicsRectItem()
        self.crop_rect.setPen(pg.mkPen("#ff3030", width=2, cosmetic=True))
        self.crop_rect.setVisible(False)
        self.frame_box.addItem(self.crop_rect)
        self.overlay_widget, self.overlay_box, self.overlay_item = image_view()
        # The overlay's legend in the window's font, under the crop: drawn into the image it
        # shrank with the view and could not be read at display size.
        self.legend = QtWidgets.QLabel(overlay_legend_html())
        self.legend.setObjectName("overlay-legend")
        self.legend.setWordWrap(True)
        self.legend.setToolTip("Marks on the enlarged crop, one row of the crop per image row")
        overlay_box = QtWidgets.QWidget()
        ol = QtWidgets.QVBoxLayout(overlay_box)
        ol.setContentsMargins(0, 0, 0, 0)
        ol.addWidget(self.overlay_widget, 1)
        ol.addWidget(self.legend)
        views = QtWidgets.QSplitter()
        views.addWidget(self.frame_widget)
        views.addWidget(overlay_box)
        views.setSizes([500, 400])

        # Elided one-liners: a long file name or reason must not widen the window.
        self.label = ElidedLabel("No frame yet: connect a rig and capture, or open an image.")
        right = QtCore.Qt.ElideRight  # a reading is read from its start: "velocity 0.4…"
        self.maq = ElidedLabel("MAQ —", mode=right)
        self.valid = ElidedLabel("valid —", mode=right)
        self.value = ElidedLabel("", mode=right)
        self.value.setToolTip("The chosen estimator's reading (pipeline panel)")
        self.value.setVisible(False)
        self.velocity = ElidedLabel("velocity —", mode=right)
        self.range_flag = Indicator("NO MODEL", "off")
        self.note = QtWidgets.QLabel()
        self.note.setWordWrap(True)
        self.note.setSizePolicy(QtWidgets.QSizePolicy.Ignored, QtWidgets.QSizePolicy.Preferred)
        for w in (self.maq, self.value, self.velocity):
            f = w.font()
            f.setPointSizeF(f.pointSizeF() * 1.4)
            f.setBold(True)
            w.setFont(f)
        # The two big numbers side by side, what qualifies them below: at 1280x720 the panel is
        # ~520 px wide, too narrow for four things on one line.
        nums = QtWidgets.QGridLayout()
        nums.addWidget(self.label, 0, 0, 1, 2)
        nums.addWidget(self.maq, 1, 0)
        nums.addWidget(self.velocity, 1, 1)
        nums.addWidget(self.valid, 2, 0)
        nums.addWidget(self.range_flag, 2, 1, QtCore.Qt.AlignLeft)
        nums.addWidget(self.value, 3, 0, 1, 2)
        nums.addWidget(self.note, 4, 0, 1, 2)
        nums.setColumnStretch(0, 1)
        nums.setColumnStretch(1, 1)

        lay = QtWidgets.QVBoxLayout(self)
        lay.addLayout(top)
        lay.addWidget(views, 1)
        lay.addLayout(nums)

        self.image_button.clicked.connect(self.open_image_dialog)
        analysis.analysed.connect(self._arrived)

    def _browse_folder(self) -> None:
        folder = dialogs.existing_folder(self, "Folder the camera writes to")
        if folder:
            self.source.setEditText(f"folder:{folder}")

    def open_image_dialog(self) -> None:
        path = dialogs.open_file(self, "Open image", "",
                                 "Images (*.png *.jpg *.jpeg *.tif *.tiff *.bmp);;All files (*)")
        if path:
            self.analysis.open_image(path)

    def show_waiting(self, text: str) -> None:
        """The camera is waiting for its image (``text``), or no longer (``""``)."""
        if text:
            self.camera_state.set("WAITING", "info")
            self.clear_frame(text)
        elif self.camera is not None and self.camera.camera is not None:
            self.camera_state.set("CAMERA", "ok")

    def clear_frame(self, text: str) -> None:
        """Take the last frame and its numbers off the screen: they belong to an earlier shot."""
        self.shown = None
        self.frame_item.clear()
        self.overlay_item.clear()
        self.crop_rect.setVisible(False)
        self.label.setText(text)
        self.maq.setText("MAQ —")
        self.valid.setText("valid —")
        self.value.setVisible(False)
        self.velocity.setText("velocity —")
        self.note.setText("")

    def show_problem(self, text: str) -> None:
        """An error of the camera or the analysis, shown here as well as in the log."""
        self.note.setText(text)
        self.note.setStyleSheet("color: #c00000")
        if self.shown is None and self._pending is None:
            self.label.setText("No frame: see the reason below.")  # not "waiting…" any more

    def _arrived(self, fr) -> None:
        self._pending = fr

    def refresh(self) -> None:
        """Draw the newest analysed frame, if any arrived since the last tick."""
        fr, self._pending = self._pending, None
        if fr is None:
            return
        r = fr.result
        # The worker made the display copy (thinned, contiguous uint8): no level mapping or
        # copy here. Item coordinates stay full-resolution pixels, so the crop rectangle lands
        # exactly.
        h, w = fr.frame_shape
        self.frame_item.setImage(fr.display, autoLevels=False)
        self.frame_item.setRect(QtCore.QRectF(0, 0, w, h))
        box = r.crop
        self.crop_rect.setRect(QtCore.QRectF(box.left, box.top, box.width, box.height))
        self.crop_rect.setVisible(box.width > 0 and box.height > 0)
        self.overlay_item.setImage(fr.overlay, autoLevels=False)
        if self.shown is None or self.shown.frame_shape != fr.frame_shape:
            self.frame_box.autoRange(padding=0.01)
        if self.shown is None or self.shown.overlay.shape != fr.overlay.shape:
            self.overlay_box.autoRange(padding=0.01)
        self.shown = fr
        extra = fr.meta.get("truth")
        self.label.setText(fr.label + (f" — {extra}" if extra else ""))
        if r.ok:
            self.maq.setText(f"MAQ {r.maq:.2f} ± {fmt(r.maq_std, '.2f')} px")
        else:
            self.maq.setText("MAQ NaN")
        self.valid.setText(f"valid MAPE {r.valid['mape']:.2f} · ROPE {r.valid['rope']:.2f} · "
                           f"MAQ {r.valid['maq']:.2f}")
        notes = [] if r.ok else [f"No MAQ: {r.reason}"]
        reading = fr.reading
        if reading is None or reading.estimator == "maq":
            self.value.setVisible(False)  # the MAQ line above is the estimator's value
        else:
            self.value.setVisible(True)
            if reading.measurable:
                self.value.setText(f"{reading.estimator} {reading.value:.2f} {reading.unit}")
                self.value.setStyleSheet("")
            else:
                # Never a bare number: the estimator's own verdict says why there is none.
                self.value.setText(f"{reading.estimator} NOT MEASURABLE")
                self.value.setStyleSheet("color: #c00000")
                if fr.model_note is None or not fr.model_note.startswith("not measurable"):
                    notes.append(f"{reading.estimator}: not measurable: {reading.reason}")
        est = fr.estimate
        if self.analysis.model is None:
            self.velocity.setText("velocity — (no calibration loaded)")
            self.range_flag.set("NO MODEL", "off")
        elif est is None:
            # No speed: the image is not measurable (as `blurmeter estimate` would say) or the
            # model was made with other pipeline settings; the note says which.
            self.velocity.setText("velocity —")
            refused = (fr.model_note or "").startswith(("not measurable", "no valid MAQ"))
            self.range_flag.set("NOT MEASURABLE" if refused else "MISMATCH", "bad")
        elif est.velocity_mps != est.velocity_mps:  # NaN
            self.velocity.setText("velocity —")
            self.range_flag.set("NO ESTIMATE", "bad")
        else:
            u = est.uncertainty_mps
            # An exactly determined model has no residual to give a ±: say so, never "± nan".
            self.velocity.setText(f"v = {est.velocity_mps:.3f} ± {u:.3f} m/s" if u == u else
                                  f"v = {est.velocity_mps:.3f} m/s, no ± (exactly determined)")
            self.range_flag.set("IN RANGE" if est.in_range else "EXTRAPOLATED",
                                "ok" if est.in_range else "warn")
        if fr.model_note:
            notes.append(fr.model_note)
        # Not an error: the model's own value of an option newer than it (as `estimate` does).
        said = [adopted_note(fr.adopted)] if fr.adopted else []
        self.note.setText("\n".join(notes + said))
        self.note.setStyleSheet("color: #c00000" if notes else "")
        self.latencies.append(time.perf_counter() - fr.t_frame)
