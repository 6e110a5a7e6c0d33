"""Accuracy of estimators on simulated sweeps: leave-one-image-out calibration error per setting and seed.

A sweep renders ``per_level`` frames at each level (0.0 … 1.0 m/s by default)
through the simulated rig, JPEG-encodes and decodes them as a camera would,
measures them with each estimator, and calibrates velocity on each
estimator's values (``blurmeter.calibration.fit_inverse``: level means,
degree 2, every image held out of its own fit). The images are labelled with
the nominal level, so the rig's ±0.01 m/s speed jitter is part of the error:
it alone sets a floor of 0.01/√3 ≈ 0.0058 m/s.

An estimator is named by its registry name or by a spec with constructor
parameters, ``"blur-length:flicker_hz=0"`` (the pure box kernel), so one sweep
compares variants of one estimator on the same images. Every image is judged by
:func:`blurmeter.measurement.measure`, the verdict of every entry point (``batch``,
``estimate``, sessions, the window): a value it refuses (no marker, a crop that holds
more than the marker for ``maq``, ...) is left out of the fit and its reason recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from ..calibration import CalibrationError, fit_inverse
from ..estimators import estimator_from_spec  # re-exported: specs name the variants compared
from ..measurement import measure_each
from ..pipeline import PipelineOptions
from ..sim import DEFAULT_SCENE, HARSH_SCENE, VARIED_SCENE, SceneConfig, VariedScene, encode_jpeg, image_seed, render_frame

__all__ = ["SweepSetting", "SETTINGS", "sweep_values", "accuracy_study", "estimator_from_spec", "JITTER_FLOOR_MPS"]

#: RMSE of uniform ±0.01 m/s speed jitter against the nominal label: 0.01 / sqrt(3).
JITTER_FLOOR_MPS = 0.01 / math.sqrt(3.0)


@dataclass(frozen=True)
class SweepSetting:
    """A named simulator setting of an accuracy sweep (scene + JPEG quality).

    A :class:`~blurmeter.sim.VariedScene` draws each image's JPEG quality itself;
    ``jpeg_quality`` is then unused.
    """

    name: str
    scene: SceneConfig | VariedScene
    jpeg_quality: int = 92
    description: str = ""


SETTINGS = {
    s.name: s for s in (
        SweepSetting("default", DEFAULT_SCENE, 92, "every frame effect at its default strength"),
        SweepSetting("flicker-10%", DEFAULT_SCENE.replace(flicker_depth=0.10), 92, "10 % light flicker (default 3 %)"),
        SweepSetting("rolling-30us", DEFAULT_SCENE.replace(rolling_shutter_line_s=3e-5), 92,
                     "30 µs per line rolling shutter (default 10 µs)"),
        SweepSetting("high-iso", DEFAULT_SCENE.replace(electrons_at_full_scale=1000.0), 92,
                     "1000 e- at full scale: 1.6x the sensor noise"),
        SweepSetting("defocus", DEFAULT_SCENE.replace(psf_sigma_px=1.5, defocus_jitter_px=0.6), 92,
                     "lens sigma 1.5 px +- 0.6 px per frame (default 1.0 +- 0.3)"),
        SweepSetting("exposure-15%", DEFAULT_SCENE.replace(exposure_gain_jitter=0.15), 92,
                     "exposure level +-15 % per frame (default 5 %)"),
        SweepSetting("jpeg-75", DEFAULT_SCENE, 75, "JPEG quality 75 (default 92)"),
        SweepSetting("harsh", HARSH_SCENE, 75, "all of the above at once (HARSH_SCENE, JPEG 75)"),
        SweepSetting("varied", VARIED_SCENE, 92,
                     "a rig drawn per image: print, card edges and shadow, rod, tilt, lens, light, "
                     "sensor, JPEG 70-95 (VARIED_SCENE, docs/simulation.md section 9)"),
    )
}


def _camera_image(frame_rgb: np.ndarray, quality: int) -> np.ndarray:
    data = np.frombuffer(encode_jpeg(frame_rgb, quality), np.uint8)
    return cv2.cvtColor(cv2.imdecode(data, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def sweep_values(setting: SweepSetting, seed: int, estimators, *, levels=None, per_level: int = 10,
                 progress: Callable[[], object] | None = None) -> dict:
    """Render one sweep and measure it with every estimator.

    Returns
    -------
    dict
        ``velocity`` (nominal, m/s), ``velocity_actual`` (m/s), ``blur_px``
        (true smear, px), ``marker_xy`` (true centre at mid-exposure, px),
        ``values[name]`` (NaN where :func:`~blurmeter.measurement.measure` calls
        the image not measurable) and ``reasons[name]`` (why not, else ""), one
        entry per image; ``params[name]`` is each estimator's ``params()``.
    """
    levels = [round(0.1 * i, 10) for i in range(11)] if levels is None else list(levels)
    ests = {spec: estimator_from_spec(spec) for spec in estimators}
    out = {"velocity": [], "velocity_actual": [], "blur_px": [], "marker_xy": [], "values": {n: [] for n in ests},
           "reasons": {n: [] for n in ests}, "params": {n: e.params() for n, e in ests.items()}}
    for li, level in enumerate(levels):
        for n in range(1, per_level + 1):
            frame = render_frame(level, seed=image_seed(seed, li, n), scene=setting.scene)
            img = _camera_image(frame.image, frame.metadata.get("jpeg_quality", setting.jpeg_quality))
            out["velocity"].append(level)
            out["velocity_actual"].append(frame.velocity_mps)
            out["blur_px"].append(frame.blur_px)
            out["marker_xy"].append(frame.marker_xy)
            for name, m in zip(ests, measure_each(img, PipelineOptions(), ests.values())):
                out["values"][name].append(m.value if m.measurable else math.nan)
                out["reasons"][name].append("" if m.measurable else (m.reason or "not measurable"))
            if progress is not None:
                progress()
    return out


def accuracy_study(settings=("default", "harsh"), seeds=(1, 2, 3), estimators=("blur-length", "maq"), *,
                   levels=None, per_level: int = 10, degree: int = 2,
                   progress: Callable[[], object] | None = None) -> list[dict]:
    """LOIO calibration error of each estimator for every (setting, seed).

    Returns
    -------
    list of dict
        One row per (setting, seed, estimator): ``cv_rmse_mps``, ``cv_mae_mps``,
        ``max_error_mps``, ``p95_error_mps`` (m/s, leave-one-image-out, degree
        ``degree`` on all levels), ``n_images``, ``n_measurable`` and
        ``value_error_px_rms`` (RMS of value - true smear, px; px estimators only)
        and ``params`` (the estimator's settings). ``estimator`` is the spec as given.
    """
    rows = []
    for sname in settings:
        setting = SETTINGS[sname] if isinstance(sname, str) else sname
        for seed in seeds:
            data = sweep_values(setting, seed, estimators, levels=levels, per_level=per_level, progress=progress)
            v = np.asarray(data["velocity"])
            blur = np.asarray(data["blur_px"])
            for name, values in data["values"].items():
                x = np.asarray(values, dtype=float)
                est = estimator_from_spec(name)
                row = {"setting": setting.name, "seed": int(seed), "estimator": name, "params": data["params"][name],
                       "n_images": int(x.size), "n_measurable": int(np.isfinite(x).sum())}
                try:
                    fit = fit_inverse(v, x, degree=degree, max_velocity=None)
                    row.update(cv_rmse_mps=fit.cv_rmse, cv_mae_mps=fit.cv_mae, max_error_mps=fit.max_error,
                               p95_error_mps=fit.p95_error, monotonic=fit.monotonic)
                except CalibrationError as exc:
                    row.update(cv_rmse_mps=math.nan, cv_mae_mps=math.nan, max_error_mps=math.nan,
                               p95_error_mps=math.nan, monotonic=False, error=str(exc))
                if est.unit == "px" and not est.pipeline_value:
                    ok = np.isfinite(x)
                    row["value_error_px_rms"] = float(np.sqrt(np.mean((x[ok] - blur[ok]) ** 2))) if ok.any() else math.nan
                rows.append(row)
    return rows
