"""Physically based renderer of the paper's rig: one camera frame of the moving dot.

:func:`render_frame` is a pure function of (velocity, seed, scene). The image is
formed in this order, all in linear light until the tone curve:

1. geometry: the dot centre moves along the circle of radius ``rod_radius_m``
   about an axle below it; at mid-exposure it is at ``marker_center_px`` plus
   a trigger jitter along the motion;
2. exposure: the ink coverage of every pixel is integrated exactly over the
   pixel's area and the shutter time (three-box convolution per sub-row, the arc
   split into ``arc_segments`` straight pieces; optional trapezoidal shutter);
3. scene radiance: reflectance (paper / ink / optional rod) x uneven
   illumination x vignetting x white-balance tint, plus the optional LCD;
4. optics: the lens PSF (Gaussian or disc) around the marker;
5. sensor: photon shot noise + read noise (Gaussian approximation of the
   Poisson count, per channel), then the tone curve and 8-bit quantisation.

JPEG encoding is separate (:func:`encode_jpeg`), so :attr:`SimFrame.image` is
the camera's pre-compression frame. Only the patches around the marker and the
LCD are rendered per frame; the bare-paper frame and its noise level are
computed once per scene and cached.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import cv2
import numpy as np

from . import _lcd, _raster
from .scene import DEFAULT_SCENE, SceneConfig


@dataclass(frozen=True)
class SimFrame:
    """One simulated camera frame and its ground truth.

    Attributes
    ----------
    image : ndarray, shape (H, W, 3), uint8
        RGB frame before JPEG compression.
    blur_px : float
        True blur length at the marker along the motion (px):
        ``velocity_mps * exposure_s * px_per_m``.
    velocity_mps : float
        Actual tangential speed of the marker during the exposure (m/s), i.e.
        the requested speed plus the rig's stability-gate jitter.
    marker_xy : tuple of float
        Dot centre (x, y) at mid-exposure (px, 0-based, pixel centres on integers).
    metadata : dict
        Everything else worth recording (units in the key names).
    """

    image: np.ndarray
    blur_px: float
    velocity_mps: float
    marker_xy: tuple
    metadata: dict = field(default_factory=dict)


def _check_velocity(velocity_mps) -> float:
    if isinstance(velocity_mps, bool) or not isinstance(velocity_mps, numbers.Real):
        raise ValueError(f"velocity must be a number in m/s, got {velocity_mps!r}")
    v = float(velocity_mps)
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"velocity must be a finite speed >= 0 m/s (set SceneConfig.direction for "
                         f"the direction of motion), got {velocity_mps!r}")
    return v


def _arc_xy(u: np.ndarray, axle: tuple[float, float], radius: float, sign: float):
    """Dot centre at arc length ``u`` (px) from the top of the circle, ``u`` along the motion."""
    phi = u / radius
    return axle[0] + sign * radius * np.sin(phi), axle[1] - radius * np.cos(phi)


def _arc_mean_y(ua: np.ndarray, ub: np.ndarray, axle_y: float, radius: float) -> np.ndarray:
    """Mean y of the dot centre over arc pieces [ua, ub] (exact integral of -R cos(u/R))."""
    du = ub - ua
    safe = np.where(np.abs(du) > 1e-9, du, 1.0)
    mean_cos = np.where(np.abs(du) > 1e-9,
                        radius * (np.sin(ub / radius) - np.sin(ua / radius)) / safe,
                        np.cos(ua / radius))
    return axle_y - radius * mean_cos


def _clip_box(y0, y1, x0, x1, scene: SceneConfig):
    y0 = max(int(math.floor(y0)), 0)
    x0 = max(int(math.floor(x0)), 0)
    y1 = min(int(math.ceil(y1)) + 1, scene.frame_height_px)
    x1 = min(int(math.ceil(x1)) + 1, scene.frame_width_px)
    return y0, max(y1, y0), x0, max(x1, x0)


@dataclass(frozen=True)
class _Effects:
    """The frame's draws of the camera and light effects (``SceneConfig.FRAME_EFFECTS``)."""

    flicker_phase_rad: float = 0.0
    exposure_gain: float = 1.0
    psf_size_px: float | None = None

    def to_dict(self) -> dict:
        return {"flicker_phase_rad": self.flicker_phase_rad, "exposure_gain": self.exposure_gain,
                "psf_size_px": self.psf_size_px}


def _effects_rng(seed) -> np.random.Generator:
    """A random stream of its own, so the effects leave the frame's other draws unchanged."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return np.random.default_rng(np.random.SeedSequence(ss.entropy,
                                                        spawn_key=tuple(ss.spawn_key) + (0xEFFEC7,)))


def _draw_effects(scene: SceneConfig, seed) -> _Effects:
    rng = _effects_rng(seed)
    phase = float(rng.uniform(0.0, 2.0 * math.pi))
    gain = float(rng.uniform(1.0 - scene.exposure_gain_jitter, 1.0 + scene.exposure_gain_jitter))
    dpsf = float(rng.uniform(-scene.defocus_jitter_px, scene.defocus_jitter_px))
    size = None
    if scene.defocus_jitter_px > 0 and scene.psf != "none":
        base = scene.psf_sigma_px if scene.psf == "gaussian" else scene.psf_disc_radius_px
        size = max(base + dpsf, 0.0)
    return _Effects(flicker_phase_rad=phase if scene.flicker_depth > 0 else 0.0,
                    exposure_gain=gain if scene.exposure_gain_jitter > 0 else 1.0, psf_size_px=size)


def _flicker_factor(scene: SceneConfig, fx: _Effects, t0, t1):
    """Mean of I(t) = 1 + m sin(2 pi f t + phi) over [t0, t1] (arrays broadcast)."""
    m = scene.flicker_depth
    if m <= 0:
        return np.ones(np.broadcast(t0, t1).shape)
    w = 2.0 * math.pi * scene.flicker_hz
    dt = t1 - t0
    safe = np.where(np.abs(dt) > 1e-12, dt, 1.0)
    mean_sin = np.where(np.abs(dt) > 1e-12,
                        (np.cos(w * t0 + fx.flicker_phase_rad) - np.cos(w * t1 + fx.flicker_phase_rad)) / (w * safe),
                        np.sin(w * t0 + fx.flicker_phase_rad))
    return 1.0 + m * mean_sin


def _row_gain(scene: SceneConfig, fx: _Effects) -> np.ndarray | None:
    """Light collected by each frame row relative to steady light: exposure level x flicker bands."""
    if scene.flicker_depth <= 0 and fx.exposure_gain == 1.0:
        return None
    t0, t1, weight = _raster.exposure_pieces(scene, _pieces(scene, 1))
    delay = (np.arange(scene.frame_height_px) - scene.marker_center_px[1]) * scene.rolling_shutter_line_s
    flick = _flicker_factor(scene, fx, t0[:, None] + delay[None, :], t1[:, None] + delay[None, :])
    return fx.exposure_gain * (weight[:, None] * flick).sum(axis=0)


def _pieces(scene: SceneConfig, arc_pieces: int) -> int:
    """Exposure pieces: enough for the arc and, in flickering light, 8 per flicker period."""
    if scene.flicker_depth > 0:
        return max(arc_pieces, int(math.ceil(8.0 * scene.exposure_s * scene.flicker_hz)))
    return arc_pieces


def _marker_patch(scene: SceneConfig, v_actual: float, offset_px: float, fx: _Effects = _Effects()):
    """Linear radiance of the patch holding the moving dot (and the rod, if drawn)."""
    radius_arc = scene.rod_radius_px
    sign = -1.0 if scene.direction == "left" else 1.0
    mx, my = scene.marker_center_px
    axle = (mx, my + radius_arc)
    n_pieces = _pieces(scene, _raster.arc_pieces_needed(scene, scene.blur_px(v_actual)))
    t0, t1, weight = _raster.exposure_pieces(scene, n_pieces)
    speed_px_s = v_actual * scene.px_per_m
    ua = offset_px + speed_px_s * t0
    ub = offset_px + speed_px_s * t1
    xa, _ = _arc_xy(ua, axle, radius_arc, sign)
    xb, _ = _arc_xy(ub, axle, radius_arc, sign)
    x_lo, x_hi = np.minimum(xa, xb), np.maximum(xa, xb)
    y_c = _arc_mean_y(ua, ub, axle[1], radius_arc)
    r = 0.5 * scene.dot_diameter_px
    margin = _raster.psf_radius(scene, fx.psf_size_px) + 2
    # Rolling shutter: a row read later sees the dot further along (a shear of
    # shear_px per row); flicker: each row weights the exposure pieces by its own light.
    line = scene.rolling_shutter_line_s
    shear_px = sign * speed_px_s * line
    reach = abs(shear_px) * (r + margin + 2)
    row_effects = None
    if line > 0 or scene.flicker_depth > 0:
        def row_effects(sub_y):
            delay = (sub_y - my) * line
            flick = _flicker_factor(scene, fx, t0[:, None] + delay[None, :], t1[:, None] + delay[None, :])
            w = weight[:, None] * flick
            return shear_px * (sub_y - my), w / w.sum(axis=0, keepdims=True)

    dot_box = _clip_box(y_c.min() - r - margin, y_c.max() + r + margin,
                        x_lo.min() - r - margin - reach, x_hi.max() + r + margin + reach, scene)
    box = dot_box
    rod_box = None
    if scene.rod:
        end_lever = radius_arc - r - scene.rod_gap_m * scene.px_per_m
        phi0 = offset_px / radius_arc
        end_y = axle[1] - end_lever * math.cos(phi0)
        phis = np.concatenate([ua, ub]) / radius_arc
        reach = end_lever * np.abs(np.tan(phis)).max() + 0.5 * scene.rod_width_m * scene.px_per_m + margin
        rod_box = _clip_box(end_y - margin, min(axle[1], scene.frame_height_px),
                            axle[0] - reach, axle[0] + reach, scene)
        box = (min(box[0], rod_box[0]), max(box[1], rod_box[1]),
               min(box[2], rod_box[2]), max(box[3], rod_box[3]))
    y0, y1, x0, x1 = box
    if y1 <= y0 or x1 <= x0:
        return None
    paper = np.asarray(scene.paper_reflectance_rgb, dtype=np.float32)
    ink_occ = np.zeros((y1 - y0, x1 - x0), dtype=np.float64)
    rod_occ = np.zeros_like(ink_occ)
    dy0, dy1, dx0, dx1 = dot_box
    if dy1 > dy0 and dx1 > dx0:
        ink_occ[dy0 - y0:dy1 - y0, dx0 - x0:dx1 - x0] = _raster.disc_occupancy(
            np.arange(dy0, dy1), np.arange(dx0, dx1), x_lo, x_hi, y_c, weight, r, scene.subrows,
            row_effects)
    if rod_box is not None:
        ry0, ry1, rx0, rx1 = rod_box
        if ry1 > ry0 and rx1 > rx0:
            rod_occ[ry0 - y0:ry1 - y0, rx0 - x0:rx1 - x0] = _raster.rod_occupancy(
                np.arange(ry0, ry1), np.arange(rx0, rx1), axle, ua / radius_arc, ub / radius_arc,
                weight, sign, 0.5 * scene.rod_width_m * scene.px_per_m, end_y, scene.subrows)
    # The rod starts below the dot, so the two only meet in sub-pixel slivers; cap the sum.
    rod_occ = np.minimum(rod_occ, 1.0 - ink_occ)
    ink = np.asarray(scene.ink_reflectance_rgb, dtype=np.float32)
    rod = np.asarray(scene.rod_reflectance_rgb, dtype=np.float32)
    refl = (paper + (ink - paper) * ink_occ[:, :, None].astype(np.float32)
            + (rod - paper) * rod_occ[:, :, None].astype(np.float32))
    radiance = _raster.background(scene)["radiance"][y0:y1, x0:x1] * refl
    return (y0, y1, x0, x1), _raster.apply_psf(np.ascontiguousarray(radiance, dtype=np.float32), scene,
                                               fx.psf_size_px)


def _lcd_lines(set_mps: float, v_actual: float, tol_mps: float) -> list[str]:
    return [
        f"SET  {set_mps:5.2f} m/s",
        f"v    {v_actual:5.3f} m/s",
        f"TOL  {tol_mps:5.2f} m/s",
        "STABLE  FIRE",
    ]


def render_frame(velocity_mps: float, *, seed=0, scene: SceneConfig | None = None,
                 lcd_set_mps: float | None = None, lcd_tol_mps: float | None = None) -> SimFrame:
    """Render one RGB camera frame of the dot moving at ``velocity_mps``.

    Parameters
    ----------
    velocity_mps : float
        Requested (gate-passing measured) tangential speed of the dot, m/s, >= 0.
        0 means the motor is off: the rod is at rest and no speed jitter applies.
    seed : int or numpy.random.SeedSequence, optional
        Seed of the frame's random draws, in this order: speed jitter
        (uniform within ``scene.speed_tolerance_mps``), trigger jitter (normal,
        ``scene.trigger_jitter_px``), sensor noise. The frame effects
        (flicker phase, exposure gain, focus error) draw from a stream of their
        own derived from the same seed, so switching them off leaves the other
        draws unchanged. Equal seeds give equal frames.
    scene : SceneConfig or VariedScene, optional
        Physical parameters; the paper's rig (:data:`DEFAULT_SCENE`) by default.
        A :class:`~blurmeter.sim.varied.VariedScene` draws a rig per image
        (:func:`~blurmeter.sim.varied.render_varied`).
    lcd_set_mps, lcd_tol_mps : float, optional
        What the rig's LCD shows as its target and stability tolerance (m/s), when the caller
        knows them (the simulated camera: the shot's target and the board's ``tol``); default
        ``velocity_mps`` and ``scene.speed_tolerance_mps``.

    Returns
    -------
    SimFrame
        The uint8 RGB frame (H x W x 3, before JPEG) and its ground truth.

    Raises
    ------
    ValueError
        If the velocity is negative, not finite or not a number.
    """
    scene = DEFAULT_SCENE if scene is None else scene
    from .varied import VariedScene, render_varied

    if isinstance(scene, VariedScene):
        return render_varied(velocity_mps, seed=seed, scene=scene)
    if not isinstance(scene, SceneConfig):
        raise ValueError(f"scene must be a SceneConfig or a VariedScene, got {type(scene).__name__}")
    v_req = _check_velocity(velocity_mps)
    rng = np.random.default_rng(seed)
    dv = rng.uniform(-scene.speed_tolerance_mps, scene.speed_tolerance_mps)
    offset_px = float(rng.standard_normal() * scene.trigger_jitter_px)
    v_actual = max(v_req + dv, 0.0) if v_req > 0 else 0.0
    fx = _draw_effects(scene, seed)

    patches = []
    marker = _marker_patch(scene, v_actual, offset_px, fx)
    if marker is not None:
        patches.append(marker)
    if scene.lcd:
        lines = _lcd_lines(v_req if lcd_set_mps is None else float(lcd_set_mps), v_actual,
                           scene.speed_tolerance_mps if lcd_tol_mps is None else float(lcd_tol_mps))
        box, lcd = _lcd.render_lcd(scene, lines)
        if lcd.size:
            patches.append((box, _raster.apply_psf(lcd, scene, fx.psf_size_px)))
    image = _raster.sensor_frame(scene, rng, patches, _row_gain(scene, fx))

    sign = -1.0 if scene.direction == "left" else 1.0
    mx, my = scene.marker_center_px
    cx, cy = _arc_xy(np.float64(offset_px), (mx, my + scene.rod_radius_px), scene.rod_radius_px, sign)
    blur = scene.blur_px(v_actual)
    marker_xy = (float(cx), float(cy))
    metadata = {
        "velocity_requested_mps": v_req,
        "velocity_actual_mps": v_actual,
        "blur_px": blur,
        "marker_xy_px": list(marker_xy),
        "trigger_offset_px": offset_px,
        "px_per_m": scene.px_per_m,
        "dot_diameter_px": scene.dot_diameter_px,
        "exposure_s": scene.exposure_s,
        "direction": scene.direction,
        "seed": seed if isinstance(seed, numbers.Integral) else None,
        "effects": fx.to_dict(),
    }
    return SimFrame(image=image, blur_px=blur, velocity_mps=v_actual, marker_xy=marker_xy,
                    metadata=metadata)


def encode_jpeg(rgb: np.ndarray, quality: int = 92) -> bytes:
    """Encode an RGB (or grey) uint8 image as JPEG bytes.

    Parameters
    ----------
    rgb : ndarray
        (H, W, 3) RGB or (H, W) grey, dtype uint8.
    quality : int
        JPEG quality 1..100 (OpenCV/libjpeg scale; default 92).

    Returns
    -------
    bytes
        The JPEG file contents.
    """
    if isinstance(quality, bool) or not isinstance(quality, numbers.Integral) or not 1 <= quality <= 100:
        raise ValueError(f"JPEG quality must be an integer 1..100, got {quality!r}")
    arr = np.asarray(rgb)
    if arr.dtype != np.uint8 or arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] != 3):
        raise ValueError(f"encode_jpeg needs an (H, W, 3) or (H, W) uint8 image, got shape "
                         f"{arr.shape} dtype {arr.dtype}")
    bgr = cv2.cvtColor(arr, cv2.COLOR_RGB2BGR) if arr.ndim == 3 else arr
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - libjpeg refuses only absurd sizes
        raise ValueError("OpenCV failed to encode the image as JPEG")
    return buf.tobytes()
