"""Physical description of the simulated rig: geometry, camera, light and sensor.

Every parameter carries its unit in its name (``_m``, ``_s``, ``_px``, ``_mps``,
``_electrons``) or, for dimensionless ones, in its docstring. The defaults
describe the paper's rig (Nonsakhoo & Saiyod 2026, §2.2, Appendices F, H and
I): a 0.5 m rod, a camera 1.0 m away, a 1/60 s exposure, a printed black dot on
white paper, and a phone-class camera whose pinhole scale at the marker plane is

    px_per_m = focal_length_m / (pixel_pitch_m * camera_distance_m)
             = 4.2e-3 / (1.0e-6 * 1.0) = 4200 px/m,

so a 30 mm dot is 126 px across and the blur length at 1.0 m/s is
1.0 * (1/60) * 4200 = 70 px. See ``docs/simulation.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

_DIRECTIONS = ("left", "right")
_PSFS = ("gaussian", "disc", "none")
_TONE_CURVES = ("srgb", "gamma", "linear")


def _rgb(name: str, value) -> tuple[float, float, float]:
    try:
        triple = tuple(float(v) for v in value)
    except TypeError as exc:
        raise ValueError(f"SceneConfig.{name} must be three numbers (R, G, B), got {value!r}") from exc
    if len(triple) != 3:
        raise ValueError(f"SceneConfig.{name} must be three numbers (R, G, B), got {value!r}")
    return triple


@dataclass(frozen=True)
class SceneConfig:
    """All physical parameters of a simulated rig frame (frozen, hashable).

    Image coordinates are 0-based pixel indices with pixel centres on integers
    (OpenCV convention): x to the right, y down. The default marker position
    (449, 719) is the centre of the analysis crop, which the paper states in
    MATLAB's 1-based convention as (W/2, 720) = (450, 720).

    Attributes
    ----------
    frame_width_px, frame_height_px : int
        Frame size; portrait 900 x 1600 like the paper's aligned images.
    marker_center_px : tuple of float
        Nominal (x, y) of the dot centre at mid-exposure, before trigger jitter.
    rod_radius_m : float
        Distance from the axle to the dot centre (paper: 0.5 m). The axle is
        straight below the dot, so at mid-exposure the dot moves horizontally.
    dot_diameter_m : float
        Diameter of the printed black dot.
    camera_distance_m : float
        Pinhole-to-marker-plane distance (paper: 1.0 m).
    focal_length_m, pixel_pitch_m : float
        Pinhole focal length and sensor pixel pitch; together with the distance
        they give :attr:`px_per_m`.
    exposure_s : float
        Shutter time (paper: 1/60 s). With a trapezoidal shutter this is the
        full width at half maximum of the shutter efficiency.
    shutter_ramp_s : float
        Opening and closing time of the shutter; 0 is an ideal box shutter.
        Must not exceed ``exposure_s``.
    direction : {"left", "right"}
        Direction of the marker's motion in the image. "left" matches the drift
        term -v t of the paper's trajectory model.
    speed_tolerance_mps : float
        Actual speed = requested speed + U(-tol, +tol): the rig only fires when
        the measured speed is inside this gate (paper: 0.01 m/s). A requested
        speed of 0 means the motor is off and the rod is at rest.
    trigger_jitter_px : float
        Standard deviation of the marker position along the motion at
        mid-exposure (trigger latency and manual alignment residue).
    psf : {"gaussian", "disc", "none"}
        Lens point-spread function (mild defocus / lens softness).
    psf_sigma_px : float
        Standard deviation of the Gaussian PSF.
    psf_disc_radius_px : float
        Radius of the disc (pillbox) PSF.
    paper_reflectance_rgb, ink_reflectance_rgb, rod_reflectance_rgb : tuple of float
        Diffuse reflectance (0..1) of the paper, the printed ink and the rod.
    white_level : float
        Linear sensor value (0..1 of full scale) of the paper at the frame
        centre, green channel, before vignetting: the exposure setting.
    illumination_tilt : tuple of float
        Relative change of the illumination across the frame width and height
        (dimensionless; (0.04, -0.06) is 4 % brighter on the right, 6 % darker
        at the bottom).
    illumination_hotspot : float
        Relative extra illumination at the centre of a broad Gaussian lobe.
    illumination_hotspot_px : tuple of float
        (x, y) of that lobe's centre.
    illumination_hotspot_radius_px : float
        Standard deviation of that lobe.
    vignetting : float
        Relative light fall-off at the frame corners (gain 1 - k r^2, r = 1 at
        a corner); 0 disables it.
    sensor_noise : bool
        Add photon shot noise and read noise (on by default: the analysis
        needs noisy background rows, see docs/simulation.md).
    electrons_at_full_scale : float
        Photo-electrons collected at a linear value of 1.0 (sets the shot-noise
        level; lower means higher ISO).
    read_noise_electrons : float
        Gaussian read noise in electrons (standard deviation).
    tone_curve : {"srgb", "gamma", "linear"}
        Camera transfer curve applied after the noise, before 8-bit quantisation.
    gamma : float
        Exponent of the "gamma" tone curve (output = linear ** (1 / gamma)).
    channel_gains_rgb : tuple of float
        Residual white-balance tint: per-channel gains applied in linear light.
    rod : bool
        Draw the rod as a grey bar from below the dot towards the axle. It
        crosses the analysis crop's lowest rows, so it is off by default.
    rod_width_m, rod_gap_m : float
        Rod width and the white gap between the dot's edge and the rod's end.
    lcd : bool
        Draw the 16x4 speed-readout LCD (paper: the velocity was shown on an
        LCD in the scene). It sits outside the analysis crop.
    lcd_center_px : tuple of float
        (x, y) of the LCD module's centre.
    arc_segments : int
        Most straight pieces the exposure is split into to follow the circular
        arc (each piece is integrated analytically).
    arc_tolerance_px : float
        Largest allowed gap between those pieces and the true arc; fewer pieces
        are used when the arc is short (at 1 m/s the arc's sagitta is 0.29 px).
    subrows : int
        Vertical supersampling of the marker (sub-rows per pixel row).
    flicker_depth : float
        Modulation depth m of the room light, I(t) = 1 + m sin(2 pi f t + phi),
        with a random phase phi per frame (0 disables). Mains-driven lamps
        flicker at twice the mains frequency; 0.03 is a good LED panel.
    flicker_hz : float
        Flicker frequency f (100 Hz on 50 Hz mains, 120 Hz on 60 Hz).
    rolling_shutter_line_s : float
        Rolling shutter: row y starts its exposure ``(y - marker row) * line``
        seconds after the marker's row, so a moving dot is sheared and a
        flickering light draws bands (0 is a global shutter). 10 us per line is
        typical of phone CMOS sensors.
    exposure_gain_jitter : float
        Frame-to-frame change of the exposure level (auto-exposure / ISO
        steps): the whole frame is scaled by U(1 - j, 1 + j). The exposure time,
        and so the blur length, does not change.
    defocus_jitter_px : float
        Frame-to-frame focus error: the PSF size (Gaussian sigma or disc radius)
        is the configured one plus U(-j, +j) px, clipped at 0.
    """

    frame_width_px: int = 900
    frame_height_px: int = 1600
    marker_center_px: tuple = (449.0, 719.0)
    rod_radius_m: float = 0.5
    dot_diameter_m: float = 0.030
    camera_distance_m: float = 1.0
    focal_length_m: float = 4.2e-3
    pixel_pitch_m: float = 1.0e-6
    exposure_s: float = 1.0 / 60.0
    shutter_ramp_s: float = 0.0
    direction: str = "left"
    speed_tolerance_mps: float = 0.01
    trigger_jitter_px: float = 2.0
    psf: str = "gaussian"
    psf_sigma_px: float = 1.0
    psf_disc_radius_px: float = 1.5
    paper_reflectance_rgb: tuple = (0.86, 0.85, 0.83)
    ink_reflectance_rgb: tuple = (0.045, 0.042, 0.050)
    rod_reflectance_rgb: tuple = (0.30, 0.31, 0.33)
    white_level: float = 0.80
    illumination_tilt: tuple = (0.04, -0.06)
    illumination_hotspot: float = 0.05
    illumination_hotspot_px: tuple = (380.0, 600.0)
    illumination_hotspot_radius_px: float = 700.0
    vignetting: float = 0.12
    sensor_noise: bool = True
    electrons_at_full_scale: float = 2500.0
    read_noise_electrons: float = 3.0
    tone_curve: str = "srgb"
    gamma: float = 2.2
    channel_gains_rgb: tuple = (1.00, 1.00, 0.97)
    rod: bool = False
    rod_width_m: float = 0.012
    rod_gap_m: float = 0.010
    lcd: bool = True
    lcd_center_px: tuple = (449.0, 1190.0)
    arc_segments: int = 4
    arc_tolerance_px: float = 0.02
    subrows: int = 4
    flicker_depth: float = 0.03
    flicker_hz: float = 100.0
    rolling_shutter_line_s: float = 1.0e-5
    exposure_gain_jitter: float = 0.05
    defocus_jitter_px: float = 0.3

    def __post_init__(self):
        # Normalise sequences to tuples so the config stays hashable (it keys caches).
        for name in ("paper_reflectance_rgb", "ink_reflectance_rgb", "rod_reflectance_rgb",
                     "channel_gains_rgb"):
            object.__setattr__(self, name, _rgb(name, getattr(self, name)))
        for name in ("marker_center_px", "illumination_tilt", "illumination_hotspot_px", "lcd_center_px"):
            value = getattr(self, name)
            try:
                pair = tuple(float(v) for v in value)
            except TypeError as exc:
                raise ValueError(f"SceneConfig.{name} must be two numbers, got {value!r}") from exc
            if len(pair) != 2:
                raise ValueError(f"SceneConfig.{name} must be two numbers, got {value!r}")
            object.__setattr__(self, name, pair)
        positive = ("rod_radius_m", "dot_diameter_m", "camera_distance_m", "focal_length_m",
                    "pixel_pitch_m", "exposure_s", "white_level", "illumination_hotspot_radius_px",
                    "gamma", "rod_width_m", "arc_tolerance_px",
                    "electrons_at_full_scale")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"SceneConfig.{name} must be a positive number, got {value!r}")
        non_negative = ("shutter_ramp_s", "speed_tolerance_mps", "trigger_jitter_px", "psf_sigma_px",
                        "psf_disc_radius_px", "illumination_hotspot", "vignetting",
                        "read_noise_electrons", "rod_gap_m", "flicker_depth", "flicker_hz",
                        "rolling_shutter_line_s", "exposure_gain_jitter", "defocus_jitter_px")
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"SceneConfig.{name} must be a number >= 0, got {value!r}")
        if self.shutter_ramp_s > self.exposure_s:
            raise ValueError(f"SceneConfig.shutter_ramp_s ({self.shutter_ramp_s} s) must not exceed "
                             f"exposure_s ({self.exposure_s} s)")
        if self.flicker_depth >= 1:
            raise ValueError(f"SceneConfig.flicker_depth must be < 1, got {self.flicker_depth}")
        if self.exposure_gain_jitter >= 1:
            raise ValueError(f"SceneConfig.exposure_gain_jitter must be < 1, got {self.exposure_gain_jitter}")
        if self.vignetting >= 1:
            raise ValueError(f"SceneConfig.vignetting must be < 1, got {self.vignetting}")
        if self.direction not in _DIRECTIONS:
            raise ValueError(f"SceneConfig.direction must be one of {_DIRECTIONS}, got {self.direction!r}")
        if self.psf not in _PSFS:
            raise ValueError(f"SceneConfig.psf must be one of {_PSFS}, got {self.psf!r}")
        if self.tone_curve not in _TONE_CURVES:
            raise ValueError(f"SceneConfig.tone_curve must be one of {_TONE_CURVES}, got {self.tone_curve!r}")
        for name in ("frame_width_px", "frame_height_px", "arc_segments", "subrows"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"SceneConfig.{name} must be an integer >= 1, got {value!r}")
        if self.frame_width_px < 16 or self.frame_height_px < 16:
            raise ValueError("SceneConfig frame must be at least 16 x 16 px")
        x, y = self.marker_center_px
        if not (0 <= x < self.frame_width_px and 0 <= y < self.frame_height_px):
            raise ValueError(f"SceneConfig.marker_center_px {self.marker_center_px} lies outside the "
                             f"{self.frame_width_px} x {self.frame_height_px} frame")
        for name in ("paper_reflectance_rgb", "ink_reflectance_rgb", "rod_reflectance_rgb"):
            if not all(0 <= c <= 1 for c in getattr(self, name)):
                raise ValueError(f"SceneConfig.{name} must lie in [0, 1], got {getattr(self, name)}")
        if not all(c > 0 for c in self.channel_gains_rgb):
            raise ValueError(f"SceneConfig.channel_gains_rgb must be positive, got {self.channel_gains_rgb}")

    # -- derived quantities -------------------------------------------------------------------------
    @property
    def px_per_m(self) -> float:
        """Image scale at the marker plane in px/m (pinhole: f / (pitch * distance))."""
        return self.focal_length_m / (self.pixel_pitch_m * self.camera_distance_m)

    @property
    def dot_diameter_px(self) -> float:
        """Dot diameter in the image, px."""
        return self.dot_diameter_m * self.px_per_m

    @property
    def rod_radius_px(self) -> float:
        """Axle-to-dot distance in the image, px."""
        return self.rod_radius_m * self.px_per_m

    def blur_px(self, velocity_mps: float) -> float:
        """Blur length in px at the marker for a tangential speed in m/s: v * exposure * px_per_m."""
        return float(velocity_mps) * self.exposure_s * self.px_per_m

    @property
    def frame_effects(self) -> dict:
        """The per-frame camera and light effects and their strengths (0 = off)."""
        return {name: getattr(self, name) for name in FRAME_EFFECTS}

    def without_effects(self, *names: str) -> "SceneConfig":
        """A copy with the named frame effects (default: all of :data:`FRAME_EFFECTS`) off.

        ``DEFAULT_SCENE.without_effects()`` renders the frames of blurmeter 0.1
        byte for byte: the effects draw from their own random stream, so the
        speed jitter, trigger jitter and sensor noise are unchanged.
        """
        names = names or FRAME_EFFECTS
        unknown = set(names) - set(FRAME_EFFECTS)
        if unknown:
            raise ValueError(f"unknown frame effect(s): {', '.join(sorted(unknown))}; "
                             f"choose from {', '.join(FRAME_EFFECTS)}")
        return self.replace(**{n: 0.0 for n in names})

    def replace(self, **changes) -> "SceneConfig":
        """A copy with some parameters changed (validated again)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"unknown SceneConfig parameter(s): {', '.join(sorted(unknown))}")
        return replace(self, **changes)

    def to_dict(self) -> dict:
        """Parameters as a plain dict (for metadata and JSON)."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in fields(self)}


#: Frame-to-frame effects of a real camera and room light, each on by default at a realistic
#: strength; 0 switches one off (``SceneConfig.without_effects``).
FRAME_EFFECTS = ("flicker_depth", "rolling_shutter_line_s", "exposure_gain_jitter", "defocus_jitter_px")

DEFAULT_SCENE = SceneConfig()
"""The paper's rig with the project's default camera (4200 px/m at the marker)."""

CLASSIC_SCENE = DEFAULT_SCENE.without_effects()
"""The default rig without the frame effects: the frames of blurmeter 0.1, byte for byte."""

HARSH_SCENE = DEFAULT_SCENE.replace(flicker_depth=0.10, rolling_shutter_line_s=3.0e-5,
                                    exposure_gain_jitter=0.15, psf_sigma_px=1.5, defocus_jitter_px=0.6,
                                    electrons_at_full_scale=1000.0)
"""A harsher rig for robustness studies, every effect at once: 10 % flicker, a 30 us/line rolling
shutter, +-15 % exposure, a softer lens (sigma 1.5 +- 0.6 px) and 1.6x the sensor noise (higher ISO)."""

__all__ = ["SceneConfig", "DEFAULT_SCENE", "CLASSIC_SCENE", "HARSH_SCENE", "FRAME_EFFECTS"]

