"""The current frame, the pipeline options, the chosen estimator and the loaded calibration model.

Every panel that shows an analysis reads it from here: the camera panel draws the
frame and overlay, the pipeline panel edits the options and chooses the estimator, the
calibration panel loads the model. Analysis runs on the ``analysis``
:class:`~blurmeter.gui.workers.JobThread`, coalesced, so changing options faster than frames
can be analysed never builds a queue.

The MAQ pipeline runs on every frame (the overlay is its rows); the chosen estimator
(``blurmeter.estimators``, default ``maq``) gives the value shown with its unit and the one a
loaded model turns into a speed. A model maps only its own estimator's values: loading one
switches the chooser to its estimator, and choosing another estimator afterwards shows a note,
never a number.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PySide6.QtCore import QObject, Signal

from ...calibration import CalibrationModel, Estimate, ModelError
from ...estimators import EstimatorError, EstimatorResult, get_estimator
from ...imageio import read_image
from ...overlay import render_overlay
from ...pipeline import PRESETS, AnalysisResult, PipelineOptions
from ...pipeline.options import ADDED_OPTIONS
from .. import _analysis_process
from ..workers import JobThread

__all__ = ["AnalysisPresenter", "FrameResult", "maq_standard_error", "measure_image",
           "model_estimator_note", "model_options", "adopted_note"]


@dataclass
class FrameResult:
    """One analysed frame, as shown by the camera panel.

    Attributes
    ----------
    image : ndarray or None
        The full frame when it was handed over in memory (:meth:`AnalysisPresenter.show_frame`);
        None when it was read from ``meta["path"]`` by the analysis worker: the full frame never
        travels back to the window, only ``display`` does.
    label : str
        Where it came from (file name, ``shot 12``, ``capture 3 @ 0.40 m/s``).
    result : AnalysisResult
    overlay : ndarray
        RGB overlay of the crop (:func:`blurmeter.overlay.render_overlay`).
    estimate : Estimate or None
        Velocity estimate when a calibration model is loaded.
    model_note : str or None
        Why the estimate is missing or must not be trusted (model/pipeline or model/estimator
        mismatch, not measurable).
    t_frame : float
        ``time.perf_counter()`` when the frame reached the host (capture -> overlay latency).
    meta : dict
        Whatever the source knows (e.g. the simulated rig's true speed).
    reading : EstimatorResult or None
        The chosen estimator's value, unit and verdict (for ``maq`` the image MAQ).
    display : ndarray or None
        The frame as drawn: thinned to at most :data:`DISPLAY_PX` on its long side, C-contiguous
        uint8, made by the worker so that the GUI thread only wraps it in a QImage (no
        decoding, scaling or level mapping there).
    frame_shape : tuple
        ``(height, width)`` of the full frame: the crop rectangle is drawn in its pixels.
    adopted : dict
        Options measured with the loaded model's value instead of the window's
        (:func:`model_options`): ``{name: model value}``.
    """

    image: np.ndarray
    label: str
    result: AnalysisResult
    overlay: np.ndarray
    estimate: Estimate | None
    model_note: str | None
    t_frame: float
    meta: dict = field(default_factory=dict)
    reading: EstimatorResult | None = None
    display: np.ndarray | None = None
    frame_shape: tuple = (0, 0)
    adopted: dict = field(default_factory=dict)


#: Longest side (px) of the frame as drawn: the camera view is smaller than this anyway.
DISPLAY_PX = 800


def display_image(image: np.ndarray, max_px: int = DISPLAY_PX) -> np.ndarray:
    """``image`` as the camera panel draws it: every n-th pixel so that the long side is at most
    ``max_px``, C-contiguous uint8 (16-bit frames scaled by their own maximum), so that
    pyqtgraph wraps it in a QImage without a level-mapping pass on the GUI thread."""
    h, w = image.shape[:2]
    step = max(1, -(-max(h, w) // max_px))
    thin = image[::step, ::step]
    if thin.dtype != np.uint8:
        top = float(thin.max()) if thin.size else 0.0
        thin = np.rint(thin.astype(np.float32) * (255.0 / top if top > 0 else 0.0)).clip(0, 255).astype(np.uint8)
    return np.ascontiguousarray(thin)


def maq_standard_error(result: AnalysisResult) -> float | None:
    """Standard error (px) of the image MAQ: row spread / sqrt(kept rows); None if undefined."""
    from ...measurement import Measurement

    return Measurement("maq", "px", maq_std=float(result.maq_std), analysis=result).maq_se()


def model_estimator_note(model: CalibrationModel, estimator: str) -> str | None:
    """Why ``model`` cannot turn ``estimator``'s values into a speed (None when it can)."""
    own = model.estimator["name"]
    if own == estimator:
        return None
    return (f"the model was calibrated on {own} values, not {estimator} values: no estimate "
            f"(choose {own} in the pipeline panel, or load a {estimator} model)")


def model_options(options: PipelineOptions, model: CalibrationModel | None):
    """The options to measure with for ``model``: ``(options, adopted)``.

    The options that exist only since later versions (``pipeline.options.ADDED_OPTIONS``)
    take the model's recorded value (its legacy value when the model predates the option),
    as ``blurmeter estimate`` measures with the model's own settings: a model made before a
    default changed still gets its estimate. ``adopted`` names each option so changed,
    ``{name: model value}``. Any other difference is left for the caller to refuse.
    """
    if model is None:
        return options, {}
    recorded = model.pipeline["options"]
    wanted = {name: recorded.get(name, legacy) for name, legacy in ADDED_OPTIONS.items()}
    adopted = {k: v for k, v in wanted.items() if getattr(options, k) != v}
    if not adopted:
        return options, {}
    try:
        return options.replace(**adopted), adopted
    except (ValueError, TypeError):
        return options, {}  # a damaged record: the differences refuse it by name


def adopted_note(adopted: dict) -> str:
    """What the window says when it measures with the model's own values of ``adopted``."""
    parts = ", ".join(f"{k}={v}" for k, v in adopted.items())
    return (f"measured with the model's {parts} (an option newer than the model, or whose "
            "default changed; as 'blurmeter estimate' does); the pipeline panel's value is not used "
            "for this model")


def _estimator_for(name: str, options: PipelineOptions, model: CalibrationModel | None,
                   params: dict | None = None):
    """The estimator instance: with the parameters a loaded model of the same estimator records
    (the values must be measured as its training values were), else with ``params``."""
    if model is not None and model.estimator["name"] == name:
        params = model.estimator.get("params")
    if get_estimator(name, options).pipeline_value:
        params = {}  # the pipeline's settings are the options, not parameters
    return get_estimator(name, options, **dict(params or {}))


def _reading(m) -> EstimatorResult:
    """The window's reading of a measurement: the estimator's value, unit and verdict."""
    details = dict(m.reading.details) if m.reading is not None else {}
    return EstimatorResult(m.estimator, m.value if m.measurable else math.nan, m.unit, m.measurable,
                           m.reason or None, details)


def measure_image(image, options: PipelineOptions, estimator: str, model: CalibrationModel | None,
                  params: dict | None = None, measurability=None):
    """Analyse one image for the window: ``(AnalysisResult, EstimatorResult, Estimate or None, note)``.

    One :func:`blurmeter.measure` call (the MAQ pipeline always runs, for the overlay) and,
    with a model, :func:`blurmeter.estimate_with_model`: the window judges exactly as
    ``blurmeter estimate`` does (same checks, same ``measurability`` thresholds), so it never
    shows a speed that ``estimate`` would refuse. The options newer than the model take its
    recorded values (:func:`model_options`), as in ``estimate``; the result's ``options`` say
    what was measured.
    """
    from ...measurement import estimate_with_model, measure

    if model is not None and model.estimator["name"] == estimator:
        options = model_options(options, model)[0]
    m = measure(image, options, _estimator_for(estimator, options, model, params), pipeline=True,
                measurability=measurability,
                model=model if model is not None and model.estimator["name"] == estimator else None)
    if m.analysis is None:
        raise ValueError(m.error)
    reading = _reading(m)
    if model is None:
        return m.analysis, reading, None, None
    note = model_estimator_note(model, estimator)
    if note is not None:
        return m.analysis, reading, None, note
    # An option the model predates has no record to compare: it was measured with its legacy
    # value above (model_options), which is what the model was made with.
    recorded = model.pipeline["options"]
    met = {f"{part}.{name}" for name, legacy in ADDED_OPTIONS.items() for part in ("options", "crop")
           if getattr(options, name) == recorded.get(name, legacy)}
    diffs = [d for d in model.differences(options) if d[0] not in met]
    if diffs:
        names = ", ".join(d[0] for d in diffs[:4]) + (" ..." if len(diffs) > 4 else "")
        return m.analysis, reading, None, f"model made with other pipeline settings ({names}): no estimate"
    judged = estimate_with_model(m, model, measurability)
    return m.analysis, reading, judged.estimate, judged.reason


def analyse_frame(image, label, options, model, t_frame, meta, estimator="maq", params=None,
                  path=None) -> FrameResult:
    """Everything the camera panel shows of one frame (runs in the analysis process).

    ``image`` None: read it from ``path`` here (a big or corrupt file must not stall the window).
    The measurement is the one call to :func:`measure_image`.
    """
    given = image
    if image is None:
        image = read_image(path)
    result, reading, estimate, note = measure_image(image, options, estimator, model, params)
    # No legend band in the image: the camera panel draws the legend in its own font.
    overlay = render_overlay(result, scale=1 if max(result.crop_grey.shape, default=0) > 300 else 2,
                             legend=False)
    adopted = {k: getattr(result.options, k) for k in ADDED_OPTIONS
               if getattr(result.options, k) != getattr(options, k)}
    # A frame read here stays here: only the display copy goes back to the window (no 5 MB
    # pickle through the pipe, no full-size image for the GUI thread to convert).
    return FrameResult(given, label, result, np.ascontiguousarray(overlay), estimate, note, t_frame,
                       dict(meta or {}), reading, display_image(image), tuple(image.shape[:2]),
                       adopted)


class AnalysisPresenter(QObject):
    """Holds the frame being shown, the options, the model; analyses off the GUI thread.

    Signals
    -------
    analysed(FrameResult)
    options_changed(PipelineOptions)
    estimator_changed(str)
        The chosen estimator's registry name.
    notice(str)
        Something the operator should know that is not an error (the chooser followed a model).
    model_changed(object)
        The new :class:`CalibrationModel`, or None when unloaded.
    error(str)
    """

    analysed = Signal(object)
    options_changed = Signal(object)
    estimator_changed = Signal(str)
    notice = Signal(str)
    model_changed = Signal(object)
    error = Signal(str)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.options: PipelineOptions = PRESETS["reference"]
        self.estimator: str = "maq"
        self.estimator_params: dict = {}  # its own parameters (a loaded plan's [estimator_params])
        self.model: CalibrationModel | None = None
        self.model_path: Path | None = None
        self.current: FrameResult | None = None
        self._frame = None  # (image or None, path or None, label, t_frame, meta) last submitted
        self._announced = None  # (model, adopted) last said through ``notice``: said once, not per frame
        self.worker = JobThread("analysis", self)
        self.worker.done.connect(self._done)
        self.worker.failed.connect(self._failed)

    # -- inputs -------------------------------------------------------------------------
    def show_frame(self, image: np.ndarray, label: str, *, t_frame: float | None = None,
                   meta: dict | None = None) -> None:
        """Analyse ``image`` with the current options and show it when done."""
        self._frame = (image, None, label, time.perf_counter() if t_frame is None else t_frame, meta)
        self._submit()

    def open_image(self, path, *, label: str | None = None, t_frame: float | None = None) -> None:
        """Read an image file and show it (read in the worker: a big or corrupt file must not
        stall the window; a bad file is reported through ``error``)."""
        path = Path(path)
        t0 = time.perf_counter() if t_frame is None else t_frame
        self._frame = (None, str(path), label or path.name, t0, {"path": str(path)})
        self._submit()

    def set_options(self, options: PipelineOptions) -> None:
        if options == self.options:
            return
        self.options = options
        self.options_changed.emit(options)
        self.reanalyse()

    def set_estimator(self, name: str, params: dict | None = None) -> bool:
        """Choose the estimator shown (and estimated with) and its own parameters (None: keep
        them while the name stays, the defaults for another one); False when refused."""
        if name == self.estimator and (params is None or dict(params) == self.estimator_params):
            return True
        if not self._choose(name, params):
            return False
        self.reanalyse()
        return True

    def _choose(self, name: str, params: dict | None = None) -> bool:
        if params is None:
            params = self.estimator_params if name == self.estimator else {}
        try:
            get_estimator(name, self.options, **dict(params))
        except (EstimatorError, ValueError) as exc:
            self.error.emit(str(exc))
            return False
        changed = name != self.estimator
        self.estimator, self.estimator_params = name, dict(params)
        if changed:
            self.estimator_changed.emit(name)
        return True

    def reanalyse(self) -> None:
        if self._frame is not None:
            self._submit()

    def set_model(self, model: CalibrationModel | None, path=None) -> None:
        """Use ``model`` for estimates. A model maps only its own estimator's values, so the
        chooser follows it (said through ``notice``); choosing another estimator later gives a
        note, never a number."""
        self.model = model
        self.model_path = Path(path) if path else None
        own = model.estimator["name"] if model is not None else None
        if own is not None and own != self.estimator:
            previous = self.estimator
            if self._choose(own):
                self.notice.emit(f"estimator switched from {previous} to {own}: the loaded model "
                                 f"was calibrated on {own} values")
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
        # One tag for files and in-memory frames: the newest frame replaces a pending one.
        image, path, label, t_frame, meta = self._frame
        self.worker.submit("frame", _analysis_process.run, analyse_frame, image, label, self.options,
                           self.model, t_frame, meta, self.estimator, dict(self.estimator_params),
                           path, coalesce=True)

    def _done(self, tag: str, fr: FrameResult) -> None:
        self.current = fr
        said = (id(self.model), tuple(sorted(fr.adopted.items())))
        if fr.adopted and said != self._announced:
            self.notice.emit(adopted_note(fr.adopted))
        self._announced = said if fr.adopted else None
        self.analysed.emit(fr)

    def _failed(self, tag: str, exc: Exception) -> None:
        self.error.emit(f"cannot analyse the frame: {exc}")

    def shutdown(self) -> None:
        self.worker.shutdown()
