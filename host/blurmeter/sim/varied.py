"""The varied rig: every image draws its own print, card, lens, light, sensor and ISP.

:data:`DEFAULT_SCENE` is one rig, always the same; real rigs differ in what
their print, card, lens, lamp and phone do. :class:`VariedScene` holds a
documented range for each of those (``docs/simulation.md`` §9) and
:func:`render_varied` draws one value of each per image from the image's seed,
then renders the frame from the physics: a rigid layer (card, elliptic dot,
rod, shadow) turning about the axle, integrated over the exposure with a
rolling shutter under flickering light, a defocused and distorted lens with
vignetting, shot and read noise, a white-balance error, a tone curve, and
(when written) JPEG at the drawn quality. The frame's ground truth lists every
drawn value.

``render_frame(v, seed=s, scene=VARIED_SCENE)`` calls it, so datasets,
accuracy sweeps and the simulated camera take the varied rig like any scene.
The paper-default scenes are untouched by it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import cv2
import numpy as np

from . import _raster, _varied
from .scene import DEFAULT_SCENE, SceneConfig

__all__ = ["VariedScene", "VARIED_SCENE", "draw_rig", "render_varied"]

_RANGES = (
    "dot_diameter_scale", "ellipticity", "ellipse_angle_deg", "tilt_deg", "tilt_axis_deg", "card_width_m", "card_height_m", "card_offset_m",
    "card_rotation_deg", "card_corner_m", "rod_width_m", "trigger_jitter_px", "mount_jitter_y_px",
    "paper_reflectance", "ink_reflectance", "rod_reflectance", "background_reflectance", "background_texture",
    "shadow_offset_px", "shadow_sigma_px", "shadow_strength", "distortion_k1", "vignetting",
    "defocus_radius_px", "background_blur_px", "lcd_blur_px", "lcd_offset_x_px", "lcd_y_px", "lcd_rotation_deg",
    "lcd_scale", "white_balance_error", "illumination_gradient", "white_level", "exposure_gain", "gamma",
    "contrast", "jpeg_quality", "noise_scale", "flicker_depth", "rolling_shutter_s",
)


@dataclass(frozen=True)
class VariedScene:
    """Ranges of the per-image draws of the varied rig (each ``(low, high)``, uniform).

    The fixed rig (scale, rod radius, exposure, speed gate, noise at full
    scale) comes from ``base``; sizes are in the unit their name carries.

    Attributes
    ----------
    base : SceneConfig
        Camera and rig constants: ``px_per_m`` (4200), ``rod_radius_m``,
        ``camera_distance_m``, ``exposure_s``, ``speed_tolerance_mps``,
        ``dot_diameter_m`` (nominal), ``electrons_at_full_scale``, ``read_noise_electrons``.
    dot_diameter_scale : the printed dot's diameter / ``base.dot_diameter_m`` (±10 %).
    ellipticity : 1 - minor/major axis of the dot (area kept); ``ellipse_angle_deg`` is its
        major axis from the image x axis.
    tilt_deg : card tilt out of the rotation plane (perspective), about the in-plane axis at
        ``tilt_axis_deg`` from the image x axis.
    card_width_m, card_height_m : card size; below ~0.095 m its edges fall inside the 401 px crop.
    card_offset_m : dot centre off the card centre, each axis.
    card_rotation_deg : card turned on the rod.
    psf_kinds : lens defocus shapes drawn from ("disc", "gaussian"); ``defocus_radius_px`` is
        the disc radius or twice the Gaussian sigma.
    tone_curves : drawn from ("srgb", "gamma", "contrast"); ``gamma`` for "gamma",
        ``contrast`` (S-curve blend) for "contrast".
    flicker_hz_choices : mains flicker frequency (100 or 120 Hz), depth ``flicker_depth``.
    rolling_shutter_s : readout time of the whole frame height (0 = global shutter).
    jpeg_quality : JPEG quality of the written image (integers, inclusive).
    noise_scale : multiplies the shot + read noise sigma of ``base``.
    substep_px : most marker travel per exposure piece (numerics).
    """

    base: SceneConfig = DEFAULT_SCENE
    dot_diameter_scale: tuple = (0.90, 1.10)
    ellipticity: tuple = (0.0, 0.01)
    ellipse_angle_deg: tuple = (0.0, 180.0)
    tilt_deg: tuple = (0.0, 8.0)
    tilt_axis_deg: tuple = (0.0, 180.0)
    card_width_m: tuple = (0.065, 0.140)
    card_height_m: tuple = (0.065, 0.140)
    card_offset_m: tuple = (-0.004, 0.004)
    card_rotation_deg: tuple = (-3.0, 3.0)
    card_corner_m: tuple = (0.001, 0.006)
    rod_width_m: tuple = (0.010, 0.020)
    trigger_jitter_px: tuple = (-6.0, 6.0)
    mount_jitter_y_px: tuple = (-5.0, 5.0)
    paper_reflectance: tuple = (0.78, 0.90)
    ink_reflectance: tuple = (0.03, 0.07)
    rod_reflectance: tuple = (0.20, 0.45)
    background_reflectance: tuple = (0.10, 0.55)
    background_texture: tuple = (0.0, 0.15)
    shadow_offset_px: tuple = (3.0, 16.0)
    shadow_sigma_px: tuple = (2.0, 8.0)
    shadow_strength: tuple = (0.10, 0.45)
    distortion_k1: tuple = (0.0, 0.02)
    vignetting: tuple = (0.05, 0.35)
    psf_kinds: tuple = ("disc", "gaussian")
    defocus_radius_px: tuple = (0.6, 3.0)
    background_blur_px: tuple = (0.5, 2.5)
    lcd_blur_px: tuple = (0.8, 2.5)
    lcd_offset_x_px: tuple = (250.0, 280.0)
    lcd_y_px: tuple = (1150.0, 1400.0)
    lcd_rotation_deg: tuple = (-3.0, 3.0)
    lcd_scale: tuple = (0.75, 0.90)
    white_balance_error: tuple = (-0.06, 0.06)
    illumination_gradient: tuple = (-0.08, 0.08)
    white_level: tuple = (0.60, 0.85)
    exposure_gain: tuple = (0.90, 1.10)
    tone_curves: tuple = ("srgb", "gamma", "contrast")
    gamma: tuple = (1.8, 2.6)
    contrast: tuple = (0.0, 0.4)
    jpeg_quality: tuple = (70, 95)
    noise_scale: tuple = (0.5, 3.0)
    flicker_depth: tuple = (0.0, 0.60)
    flicker_hz_choices: tuple = (100.0, 120.0)
    rolling_shutter_s: tuple = (0.0, 0.030)
    substep_px: float = 1.0
    name: str = field(default="varied", compare=False)

    def __post_init__(self):
        if not isinstance(self.base, SceneConfig):
            raise ValueError(f"VariedScene.base must be a SceneConfig, got {type(self.base).__name__}")
        for n in _RANGES:
            value = getattr(self, n)
            try:
                lo, hi = (float(x) for x in value)
            except (TypeError, ValueError):
                raise ValueError(f"VariedScene.{n} must be a (low, high) pair, got {value!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"VariedScene.{n} must be finite with low <= high, got {value!r}")
            object.__setattr__(self, n, (lo, hi) if n != "jpeg_quality" else (int(lo), int(hi)))
        if not 1 <= self.jpeg_quality[0] <= self.jpeg_quality[1] <= 100:
            raise ValueError(f"VariedScene.jpeg_quality must lie in 1..100, got {self.jpeg_quality}")
        if self.flicker_depth[1] >= 1 or self.flicker_depth[0] < 0:
            raise ValueError(f"VariedScene.flicker_depth must lie in [0, 1), got {self.flicker_depth}")
        if not set(self.psf_kinds) <= {"disc", "gaussian"} or not self.psf_kinds:
            raise ValueError(f"VariedScene.psf_kinds must be drawn from ('disc', 'gaussian'), got {self.psf_kinds}")
        if not set(self.tone_curves) <= {"srgb", "gamma", "contrast"} or not self.tone_curves:
            raise ValueError(f"VariedScene.tone_curves must be drawn from ('srgb', 'gamma', 'contrast'), "
                             f"got {self.tone_curves}")
        if not (self.substep_px > 0 and math.isfinite(self.substep_px)):
            raise ValueError(f"VariedScene.substep_px must be > 0, got {self.substep_px}")

    def replace(self, **changes) -> "VariedScene":
        """A copy with some ranges changed (validated again); ``tilt_deg=(8, 8)`` fixes a value."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"unknown VariedScene parameter(s): {', '.join(sorted(unknown))}")
        return replace(self, **changes)

    # The properties a dataset summary reads from any scene.
    @property
    def px_per_m(self) -> float:
        return self.base.px_per_m

    @property
    def exposure_s(self) -> float:
        return self.base.exposure_s

    @property
    def dot_diameter_px(self) -> float:
        return self.base.dot_diameter_px

    def blur_px(self, velocity_mps: float) -> float:
        return self.base.blur_px(velocity_mps)

    def ranges(self) -> dict:
        """Every drawn range by name (for documentation and JSON)."""
        out = {n: list(getattr(self, n)) for n in _RANGES}
        out.update(psf_kinds=list(self.psf_kinds), tone_curves=list(self.tone_curves),
                   flicker_hz_choices=list(self.flicker_hz_choices))
        return out


VARIED_SCENE = VariedScene()
"""The varied rig with the ranges of docs/simulation.md §9."""

_MARGIN_PX = 24        # ideal canvas beyond the frame: barrel distortion samples up to k1 * r_n outside
_SPAWN_PARAMS, _SPAWN_TEXTURE, _SPAWN_NOISE = 0x7A41ED, 0x7A41EE, 0x7A41EF


def _stream(seed, key: int) -> np.random.Generator:
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=tuple(ss.spawn_key) + (key,)))


def draw_rig(velocity_mps: float, seed, scene: VariedScene = VARIED_SCENE) -> dict:
    """The image's drawn rig: every parameter of :class:`VariedScene`, one value each (JSON-ready).

    The draws come from a stream of their own (the seed plus a fixed spawn
    key), in a fixed order, so equal seeds draw equal rigs.
    """
    rng = _stream(seed, _SPAWN_PARAMS)

    def u(name):
        lo, hi = getattr(scene, name)
        return float(rng.uniform(lo, hi))

    p = {}
    tol = scene.base.speed_tolerance_mps
    dv = float(rng.uniform(-tol, tol))
    p["velocity_actual_mps"] = max(velocity_mps + dv, 0.0) if velocity_mps > 0 else 0.0
    p["direction"] = ("left", "right")[int(rng.integers(2))]
    p["trigger_jitter_px"] = u("trigger_jitter_px")
    p["mount_jitter_y_px"] = u("mount_jitter_y_px")
    p["dot_diameter_m"] = scene.base.dot_diameter_m * u("dot_diameter_scale")
    p["ellipticity"] = u("ellipticity")
    p["ellipse_angle_deg"] = u("ellipse_angle_deg")
    p["tilt_deg"] = u("tilt_deg")
    p["tilt_axis_deg"] = u("tilt_axis_deg")
    p["card_width_m"] = u("card_width_m")
    p["card_height_m"] = u("card_height_m")
    p["card_offset_x_m"] = u("card_offset_m")
    p["card_offset_y_m"] = u("card_offset_m")
    p["card_rotation_deg"] = u("card_rotation_deg")
    p["card_corner_m"] = u("card_corner_m")
    p["rod_width_m"] = u("rod_width_m")
    p["paper_reflectance"] = u("paper_reflectance")
    p["ink_reflectance"] = u("ink_reflectance")
    p["rod_reflectance"] = u("rod_reflectance")
    p["background_reflectance"] = u("background_reflectance")
    p["background_tint"] = [float(x) for x in rng.uniform(0.85, 1.15, 3)]
    p["background_texture"] = u("background_texture")
    p["shadow_offset_px"] = u("shadow_offset_px")
    p["shadow_angle_deg"] = float(rng.uniform(0.0, 360.0))
    p["shadow_sigma_px"] = u("shadow_sigma_px")
    p["shadow_strength"] = u("shadow_strength")
    p["distortion_k1"] = u("distortion_k1")
    p["vignetting"] = u("vignetting")
    p["psf"] = scene.psf_kinds[int(rng.integers(len(scene.psf_kinds)))]
    p["defocus_radius_px"] = u("defocus_radius_px")
    p["background_blur_px"] = u("background_blur_px")
    p["lcd_side"] = ("left", "right")[int(rng.integers(2))]
    p["lcd_offset_x_px"] = u("lcd_offset_x_px")
    p["lcd_y_px"] = u("lcd_y_px")
    p["lcd_rotation_deg"] = u("lcd_rotation_deg")
    p["lcd_scale"] = u("lcd_scale")
    p["lcd_blur_px"] = u("lcd_blur_px")
    p["lcd_rows"] = (2, 4)[int(rng.integers(2))]
    p["white_balance_gains"] = [1.0 + u("white_balance_error"), 1.0, 1.0 + u("white_balance_error")]
    p["illumination_gradient"] = [u("illumination_gradient"), u("illumination_gradient")]
    p["white_level"] = u("white_level")
    p["exposure_gain"] = u("exposure_gain")
    p["tone_curve"] = scene.tone_curves[int(rng.integers(len(scene.tone_curves)))]
    p["gamma"] = u("gamma")
    p["contrast"] = u("contrast")
    lo, hi = scene.jpeg_quality
    p["jpeg_quality"] = int(rng.integers(lo, hi + 1))
    p["noise_scale"] = u("noise_scale")
    p["flicker_depth"] = u("flicker_depth")
    p["flicker_hz"] = float(scene.flicker_hz_choices[int(rng.integers(len(scene.flicker_hz_choices)))])
    p["flicker_phase_rad"] = float(rng.uniform(0.0, 2.0 * math.pi))
    p["rolling_shutter_s"] = u("rolling_shutter_s")
    return p


def _geometry(p: dict, scene: VariedScene) -> dict:
    base = scene.base
    ppm = base.px_per_m
    radius_px = base.rod_radius_px
    sign = 1.0 if p["direction"] == "right" else -1.0
    mx = base.marker_center_px[0] + _MARGIN_PX + p["trigger_jitter_px"]
    my = base.marker_center_px[1] + _MARGIN_PX + p["mount_jitter_y_px"]
    phi0 = math.asin(p["trigger_jitter_px"] / radius_px)
    e = p["ellipticity"]
    r = 0.5 * p["dot_diameter_m"]
    v = p["velocity_actual_mps"]
    sa = math.radians(p["shadow_angle_deg"])
    return {
        "px_per_m": ppm, "focal_px": ppm * base.camera_distance_m, "distance_m": base.camera_distance_m,
        "marker_xy": (mx, my), "axle_xy": (base.marker_center_px[0] + _MARGIN_PX, my + radius_px * math.cos(phi0)),
        "radius_px": radius_px, "sign": sign,
        "tilt_rot": _varied.tilt_rotation(math.radians(p["tilt_deg"]), math.radians(p["tilt_axis_deg"])),
        "card_center_m": (-p["card_offset_x_m"], -p["card_offset_y_m"]),
        "card_half_m": (0.5 * p["card_width_m"], 0.5 * p["card_height_m"]),
        "card_corner_m": p["card_corner_m"], "card_rot_rad": math.radians(p["card_rotation_deg"]),
        "ellipse_rad": math.radians(p["ellipse_angle_deg"]),
        "dot_axes_m": (r / math.sqrt(1.0 - e), r * math.sqrt(1.0 - e)),
        "rod_half_px": 0.5 * p["rod_width_m"] * ppm,
        "paper_rgb": (p["paper_reflectance"],) * 3, "ink_rgb": (p["ink_reflectance"],) * 3,
        "rod_rgb": (p["rod_reflectance"],) * 3,
        "shadow_offset_px": (p["shadow_offset_px"] * math.cos(sa), p["shadow_offset_px"] * math.sin(sa)),
        "shadow_sigma_px": p["shadow_sigma_px"], "shadow_strength": p["shadow_strength"],
        "exposure_s": base.exposure_s, "speed_px_s": v * ppm, "omega_rad_s": v / base.rod_radius_m,
        "line_s": p["rolling_shutter_s"] / base.frame_height_px,
        "flicker_depth": p["flicker_depth"], "flicker_hz": p["flicker_hz"], "flicker_phase": p["flicker_phase_rad"],
    }


def _background(p: dict, rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """The static wall behind the card: a level, a tint, broad blotches and a fine grain."""
    h, w = shape
    coarse = cv2.resize(rng.standard_normal((10, 6)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(_raster.standard_normal_field(rng, (h, w)), (0, 0), 1.2)
    tex = 1.0 + p["background_texture"] * (0.6 * coarse + 0.8 * fine)
    level = p["background_reflectance"] * np.asarray(p["background_tint"], np.float32)
    return np.clip(tex[:, :, None] * level[None, None, :], 0.0, 1.0).astype(np.float32)


def _patch_boxes(geo: dict, p: dict, canvas: tuple[int, int]) -> list[tuple[int, int, int, int, float]]:
    """Output boxes of the moving layer (card part, rod part), each with the largest travel inside it."""
    H, W = canvas
    ppm = geo["px_per_m"]
    mx, my = geo["marker_xy"]
    ax, ay = geo["axle_xy"]
    reach = (math.hypot(*geo["card_half_m"]) + math.hypot(p["card_offset_x_m"], p["card_offset_y_m"])) * ppm * 1.03 + 2
    shadow = p["shadow_offset_px"] + 3.0 * p["shadow_sigma_px"] + 2
    T = geo["exposure_s"]
    travel = geo["omega_rad_s"] * (T / 2 + (reach + shadow + 60) * geo["line_s"]) * (geo["radius_px"] + reach) + 3
    ext = reach + shadow + travel
    y0, split = max(int(my - ext), 0), min(int(math.ceil(my + ext)), H)
    boxes = [(y0, split, max(int(mx - ext), 0), min(int(math.ceil(mx + ext)), W), travel)]
    if split < H:
        rod_travel = geo["omega_rad_s"] * (T / 2 + (H - my) * geo["line_s"]) * (ay - split) + 3
        half = geo["rod_half_px"] + shadow + rod_travel
        boxes.append((split, H, max(int(ax - half), 0), min(int(math.ceil(ax + half)), W), rod_travel))
    return boxes


def _lcd_lines(p: dict, velocity_mps: float) -> list[str]:
    v = p["velocity_actual_mps"]
    if p["lcd_rows"] == 2:
        return ["Speed:", f"{v:.2f} m/s"]
    return [f"Speed: {v:.2f} m/s", f"Set: {velocity_mps:.2f} m/s", "Tol: 0.01 m/s", "STABLE"]


def _truth(geo: dict, p: dict, scene: VariedScene) -> tuple[tuple[float, float], float]:
    """Marker centre at mid-exposure and the chord it travels in the exposure, in output px."""
    W, H = scene.base.frame_width_px, scene.base.frame_height_px
    ax, ay = geo["axle_xy"]
    mx, my = geo["marker_xy"]

    def out(alpha):
        c, s = math.cos(alpha), math.sin(alpha)
        x = ax + c * (mx - ax) - s * (my - ay)
        y = ay + s * (mx - ax) + c * (my - ay)
        return _varied.distort_point(x - _MARGIN_PX, y - _MARGIN_PX, W, H, p["distortion_k1"])

    half = geo["sign"] * geo["omega_rad_s"] * geo["exposure_s"] / 2
    (x0, y0), (x1, y1) = out(-half), out(half)
    return out(0.0), math.hypot(x1 - x0, y1 - y0)


def render_varied(velocity_mps: float, *, seed=0, scene: VariedScene = VARIED_SCENE):
    """Render one frame of the varied rig (see :func:`blurmeter.sim.render_frame`).

    Returns
    -------
    SimFrame
        ``image`` before JPEG; ``metadata["params"]`` holds every drawn value,
        ``metadata["jpeg_quality"]`` the drawn quality the dataset writer uses.
    """
    from .render import SimFrame, _check_velocity

    v_req = _check_velocity(velocity_mps)
    base = scene.base
    W, H = base.frame_width_px, base.frame_height_px
    p = draw_rig(v_req, seed, scene)
    geo = _geometry(p, scene)
    tex_rng = _stream(seed, _SPAWN_TEXTURE)
    Hc, Wc = H + 2 * _MARGIN_PX, W + 2 * _MARGIN_PX

    bg = _background(p, tex_rng, (Hc, Wc))
    emissive = np.zeros_like(bg)
    side = 1.0 if p["lcd_side"] == "right" else -1.0
    lcd_xy = (base.marker_center_px[0] + _MARGIN_PX + side * p["lcd_offset_x_px"], p["lcd_y_px"] + _MARGIN_PX)
    # The LCD sits nearer or farther than the card (its own scale) and out of the focal plane.
    lcd_box = _varied.draw_lcd(bg, emissive, _lcd_lines(p, v_req), lcd_xy, p["lcd_rotation_deg"],
                               base.px_per_m * p["lcd_scale"], p["lcd_blur_px"])
    bg = cv2.GaussianBlur(bg, (0, 0), p["background_blur_px"])

    rows = np.arange(Hc, dtype=np.float64)
    lin = bg * _varied.row_light(rows, geo)[:, None, None].astype(np.float32)
    for y0, y1, x0, x1, travel in _patch_boxes(geo, p, (Hc, Wc)):
        if y1 <= y0 or x1 <= x0:
            continue
        m = int(math.ceil(travel)) + 2
        ty0, tx0 = y0 - m, x0 - m
        tex = _varied.layer_texture(np.arange(tx0, x1 + m), np.arange(ty0, y1 + m), geo)
        acc = _varied.accumulate(tex, (tx0, ty0), (y0, y1, x0, x1), geo, scene.substep_px)
        lin[y0:y1, x0:x1] = acc[:, :, :1] + acc[:, :, 1:] * bg[y0:y1, x0:x1]

    gx, gy = p["illumination_gradient"]
    xs = (np.arange(Wc, dtype=np.float32) - Wc / 2) / Wc
    ys = (np.arange(Hc, dtype=np.float32) - Hc / 2) / Hc
    light = (1.0 + gx * xs[None, :] + gy * ys[:, None]) * (p["white_level"] * p["exposure_gain"] / p["paper_reflectance"])
    lin = lin * light[:, :, None] + emissive
    lin *= np.asarray(p["white_balance_gains"], np.float32)
    lin = _varied.psf(lin, p["psf"], p["defocus_radius_px"])
    map_x, map_y = _varied.distortion_maps(W, H, _MARGIN_PX, p["distortion_k1"])
    lin = cv2.remap(lin, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
    r2 = ((np.arange(W, dtype=np.float32) - cx)[None, :] ** 2 + (np.arange(H, dtype=np.float32) - cy)[:, None] ** 2)
    lin *= (1.0 - p["vignetting"] * r2 / (cx * cx + cy * cy))[:, :, None]

    fs, read = base.electrons_at_full_scale, base.read_noise_electrons
    sigma = p["noise_scale"] * np.sqrt(np.maximum(lin, 0.0) * fs + read * read) / fs
    noise_rng = _stream(seed, _SPAWN_NOISE)
    lin += sigma * _raster.standard_normal_field(noise_rng, lin.shape)
    codes = np.clip(lin * 4095.0 + 0.5, 0, 4095).astype(np.uint16)
    image = _varied.tone_lut(p["tone_curve"], p["gamma"], p["contrast"])[codes]

    marker_xy, blur = _truth(geo, p, scene)
    ly0, ly1, lx0, lx1 = lcd_box
    metadata = {
        "scene": scene.name,
        "velocity_requested_mps": v_req,
        "velocity_actual_mps": p["velocity_actual_mps"],
        "blur_px": blur,
        "marker_xy_px": [float(marker_xy[0]), float(marker_xy[1])],
        "px_per_m": base.px_per_m,
        "dot_diameter_px": p["dot_diameter_m"] * base.px_per_m,
        "exposure_s": base.exposure_s,
        "direction": p["direction"],
        "jpeg_quality": p["jpeg_quality"],
        "lcd_box_px": [ly0 - _MARGIN_PX, ly1 - _MARGIN_PX, lx0 - _MARGIN_PX, lx1 - _MARGIN_PX],
        "seed": seed if isinstance(seed, (int, np.integer)) else None,
        "params": p,
    }
    return SimFrame(image=image, blur_px=blur, velocity_mps=p["velocity_actual_mps"],
                    marker_xy=(float(marker_xy[0]), float(marker_xy[1])), metadata=metadata)
