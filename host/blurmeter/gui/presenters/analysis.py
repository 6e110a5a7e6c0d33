"""The current frame, the pipeline options and the loaded calibration model.

Every panel that shows an analysis reads it from here: the camera panel draws the
frame and overlay, the pipeline panel edits the options, the calibration panel loads
the model. Analysis runs on the ``analysis`` :class:`~blurmeter.gui.workers.JobThread`,
coalesced, so changing options faster than frames can be analysed never builds a queue.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PySide6.QtCore import QObject, Signal

from ...calibration import CalibrationModel, Estimate, ModelError
from ...imageio import read_image
from ...overlay import render_overlay
from ...pipeline import PRESETS, AnalysisResult, PipelineOptions, analyze
from ..workers import JobThread

__all__ = ["AnalysisPresenter", "FrameResult", "estimate_for_model", "maq_standard_error",
           "verdict_for_model"]


@dataclass
class FrameResult:
    """One analysed frame, as shown by the camera panel.

    Attributes
    ----------
    image : ndarray
        The frame (grey or RGB uint8).
    label : str
        Where it came from (file name, ``shot 12``, ``capture 3 @ 0.40 m/s``).
    result : AnalysisResult
    overlay : ndarray
        RGB overlay of the crop (:func:`blurmeter.overlay.render_overlay`).
    estimate : Estimate or None
        Velocity estimate when a calibration model is loaded.
    model_note : str or None
        Why the estimate is missing or must not be trusted (model/pipeline mismatch).
    t_frame : float
        ``time.perf_counter()`` when the frame reached the host (capture -> overlay latency).
    meta : dict
        Whatever the source knows (e.g. the simulated rig's true speed).
    """

    image: np.ndarray
    label: str
    result: AnalysisResult
    overlay: np.ndarray
    estimate: Estimate | None
    model_note: str | None
    t_frame: float
    meta: dict = field(default_factory=dict)


def maq_standard_error(result: AnalysisResult) -> float | None:
    """Standard error (px) of the image MAQ: row spread / sqrt(kept rows); None if undefined."""
    n = int(np.isfinite(result.rows.q).sum())
    if n < 2 or not math.isfinite(result.maq_std):
        return None
    return float(result.maq_std) / math.sqrt(n)


def verdict_for_model(result: AnalysisResult, model: CalibrationModel):
    """The measurability verdict ``blurmeter estimate`` gives this image against ``model``.

    The window must never show a speed that ``estimate`` would refuse: a frame with no marker
    in the crop, a validity unlike the calibration's, or a marker away from where the
    calibration's images had it gets "not measurable" and no velocity.
    """
    from ...pipeline import judge

    return judge(result.maq, result.valid["maq"], result.marker, span=model.valid_span(),
                 offset=result.marker_offset_px, offset_span=model.offset_span(),
                 marker_found=math.isfinite(result.marker_offset_px))


def estimate_for_model(result: AnalysisResult, model: CalibrationModel):
    """``(Estimate or None, note)`` for one analysed image, as ``blurmeter estimate`` judges it."""
    if not math.isfinite(result.maq):
        return None, f"no valid MAQ: {result.reason or 'no row passed the filters'}"
    verdict = verdict_for_model(result, model)
    if not verdict.measurable:
        return None, f"not measurable: {verdict.reason}"
    estimate = model.estimate(float(result.maq), maq_standard_error(result))
    return estimate, estimate.reason


def _analyse(image, label, options, model, t_frame, meta) -> FrameResult:
    result = analyze(image, options=options)
    overlay = render_overlay(result, scale=1 if max(result.crop_grey.shape, default=0) > 300 else 2)
    estimate, note = None, None
    if model is not None:
        diffs = model.differences(options)
        if diffs:
            names = ", ".join(d[0] for d in diffs[:4]) + (" ..." if len(diffs) > 4 else "")
            note = f"model made with other pipeline settings ({names}): no estimate"
        else:
            estimate, note = estimate_for_model(result, model)
    return FrameResult(image, label, result, overlay, estimate, note, t_frame, dict(meta or {}))


class AnalysisPresenter(QObject):
    """Holds the frame being shown, the options, the model; analyses off the GUI thread.

    Signals
    -------
    analysed(FrameResult)
    options_changed(PipelineOptions)
    model_changed(object)
        The new :class:`CalibrationModel`, or None when unloaded.
    error(str)
    """

    analysed = Signal(object)
    options_changed = Signal(object)
    model_changed = Signal(object)
    error = Signal(str)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.options: PipelineOptions = PRESETS["reference"]
        self.model: CalibrationModel | None = None
        self.model_path: Path | None = None
        self.current: FrameResult | None = None
        self._frame = None  # (image, label, t_frame, meta) of the last frame submitted
        self.worker = JobThread("analysis", self)
        self.worker.done.connect(self._done)
        self.worker.failed.connect(self._failed)

    # -- inputs -------------------------------------------------------------------------
    def show_frame(self, image: np.ndarray, label: str, *, t_frame: float | None = None,
                   meta: dict | None = None) -> None:
        """Analyse ``image`` with the current options and show it when done."""
        self._frame = (image, label, time.perf_counter() if t_frame is None else t_frame, meta)
        self._submit()

    def open_image(self, path, *, label: str | None = None, t_frame: float | None = None) -> None:
        """Read an image file and show it (read in the worker: a big or corrupt file must not
        stall the window; a bad file is reported through ``error``)."""
        path = Path(path)
        t0 = time.perf_counter() if t_frame is None else t_frame

        def read_and_analyse(options, model):
            return _analyse(read_image(path), label or path.name, options, model, t0,
                            {"path": str(path)})

        self.worker.submit("open", read_and_analyse, self.options, self.model, coalesce=True)

    def set_options(self, options: PipelineOptions) -> None:
        if options == self.options:
            return
        self.options = options
        self.options_changed.emit(options)
        self.reanalyse()

    def reanalyse(self) -> None:
        if self._frame is not None:
            self._submit()

    def set_model(self, model: CalibrationModel | None, path=None) -> None:
        self.model = model
        self.model_path = Path(path) if path else None
        self.model_changed.emit(model)
        self.reanalyse()

    def load_model(self, path) -> CalibrationModel | None:
        """Load a model file; a bad file is reported through ``error`` and changes nothing."""
        try:
            model = CalibrationModel.load(path)
        except ModelError as exc:
            self.error.emit(str(exc))
            return None
        self.set_model(model, path)
        return model

    # -- worker plumbing ----------------------------------------------------------------
    def _submit(self) -> None:
        image, label, t_frame, meta = self._frame
        self.worker.submit("frame", _analyse, image, label, self.options, self.model, t_frame, meta,
                           coalesce=True)

    def _done(self, tag: str, fr: FrameResult) -> None:
        self.current = fr
        self._frame = (fr.image, fr.label, fr.t_frame, fr.meta)
        self.analysed.emit(fr)

    def _failed(self, tag: str, exc: Exception) -> None:
        self.error.emit(f"cannot analyse the frame: {exc}")

    def shutdown(self) -> None:
        self.worker.shutdown()
