"""``sim``: the simulated camera, rendering each shot from the simulated rig's ground truth.

For a ``sim://`` rig the driver exposes the in-process simulator, whose
``shot_truth(seq)`` says how fast the marker really moved and where it really was (arc distance
from the optical axis) when the shutter opened. The frame is rendered with
:func:`blurmeter.sim.render_frame` from exactly those values, so the rig's speed error shows as
blur and a wrong trigger delay puts the marker off centre, as on the real rig.

Without simulator truth (``simavr://``, or a real board) the frame is rendered from the speed
the SHOT event reports, with the marker centred; ``meta["truth"]`` says which source was used.
"""

from __future__ import annotations

import math
import time
from dataclasses import fields

import cv2
import numpy as np

from ..sim import SceneConfig
from .base import Camera, CameraError, Frame, register_camera, take_options

class _ShotScene(SceneConfig):
    """A scene whose equality ignores what changes from shot to shot (marker position, image
    direction, the invisible-ink trick).

    The renderer caches the bare-paper frame, its noise map, the PSF and the LCD panel per
    scene; none of those depend on these fields, so every shot reuses them (a fresh cache entry
    costs ~0.3 s, ten times the render itself).
    """

    _PER_SHOT = ("marker_center_px", "direction", "ink_reflectance_rgb")

    def _key(self):
        return tuple(getattr(self, f.name) for f in fields(self) if f.name not in self._PER_SHOT)

    def __eq__(self, other):
        return isinstance(other, _ShotScene) and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())


_OPTIONS = {"exposure_s": float, "seed": int, "quality": int, "cw_motion": str, "lcd": bool,
            "rod": bool, "drop_every": int}


class SimCamera(Camera):
    """Render the frame of each shot with :mod:`blurmeter.sim`.

    Options (spec query or plan ``[camera]``): ``exposure_s`` (default the scene's 1/60 s),
    ``seed`` (sensor-noise seed, default 0), ``quality`` (JPEG, default 92), ``cw_motion``
    (``left`` or ``right``: image direction of a clockwise rod, default ``left``), ``lcd``,
    ``rod``, and the fault injector ``drop_every=N`` (every N-th shot delivers no frame).
    """

    name = "sim"

    def __init__(self, rig=None, *, exposure_s=None, seed=0, quality=92, cw_motion="left", lcd=True,
                 rod=False, drop_every=0):
        super().__init__()
        from ..sim import DEFAULT_SCENE

        if cw_motion not in ("left", "right"):
            raise CameraError(f"sim camera option cw_motion must be left or right, got {cw_motion!r}",
                              "config")
        if not 1 <= int(quality) <= 100:
            raise CameraError(f"sim camera JPEG quality must be 1..100, got {quality}", "config")
        try:
            # The rig's true speed and phase replace render_frame's own jitter draws.
            scene = DEFAULT_SCENE.replace(speed_tolerance_mps=0.0, trigger_jitter_px=0.0, lcd=bool(lcd),
                                          rod=bool(rod))
            if exposure_s is not None:
                scene = scene.replace(exposure_s=float(exposure_s))
            scene = _ShotScene(**{f.name: getattr(scene, f.name) for f in fields(scene)})
        except ValueError as exc:
            raise CameraError(f"sim camera: {exc}", "config") from None
        self.rig = rig
        self.scene = scene
        self.seed = int(seed)
        self.quality = int(quality)
        self.cw_motion = cw_motion
        self.drop_every = int(drop_every)
        self._shots = 0

    def describe(self) -> dict:
        return {"camera": self.name, "exposure_s": self.scene.exposure_s, "seed": self.seed,
                "quality": self.quality, "cw_motion": self.cw_motion, "px_per_m": self.scene.px_per_m}

    def _clock(self) -> float:
        return self.rig.clock() if self.rig is not None else time.monotonic()

    def _truth(self, shot_event):
        sim = getattr(self.rig, "simulator", None) if self.rig is not None else None
        truth = sim.shot_truth(shot_event.seq) if sim is not None else None
        if truth is not None:
            return (float(truth.true_speed_mps), truth.direction, float(truth.marker_arc_mm), "simulator",
                    round(truth.t_s * 1e6))
        direction = getattr(shot_event, "direction", None) or "CW"
        return float(shot_event.measured_mps), direction, None, "shot event", 0

    def capture(self, shot_event, timeout_s: float) -> Frame:
        self._shots += 1
        if self.drop_every and self._shots % self.drop_every == 0:
            # What a real camera does when the shutter line fired but no file ever arrives.
            if self.rig is not None:
                self.rig.sleep(timeout_s)
            raise CameraError(f"no image for shot {shot_event.seq} within {timeout_s:g} s "
                              f"(sim camera drop_every={self.drop_every})", "timeout")
        speed, direction, arc_mm, source, t_us = self._truth(shot_event)
        motion = self.cw_motion if direction == "CW" else ("right" if self.cw_motion == "left" else "left")
        scene = self.scene.replace(direction=motion)
        meta = {"truth": source, "true_speed_mps": speed, "direction": direction}
        if arc_mm is not None and (speed == 0.0 or not math.isfinite(arc_mm)):
            # A rod at rest: the operator parks the marker on the optical axis (the paper's
            # 0 m/s images); the simulator's arc is then just where the last slot left it.
            meta["marker_parked"] = True
        elif arc_mm is not None:
            # The truth is the position when the shutter opened; the renderer wants mid-exposure.
            mid_mm = arc_mm + speed * scene.exposure_s * 1000.0 / 2.0
            meta["marker_arc_mm"] = arc_mm
            meta["marker_mid_exposure_arc_mm"] = mid_mm
            scene, visible = _place_marker(scene, mid_mm)
            meta["marker_in_frame"] = visible
        # The shot's instant is in the seed: seq restarts at 1 after a board reset.
        seed = int(np.random.SeedSequence([self.seed, int(shot_event.seq), t_us]).generate_state(1)[0])
        # The LCD shows what the board's does: the target it was given and its tolerance (the
        # true speed and the scene's zeroed jitter range are neither).
        from ..rig.settings import default

        tol = float((getattr(self.rig, "settings", None) or {}).get("tol", default("tol")))
        image, data, blur_px, marker_xy = self.offload(
            _render_shot, speed, seed, scene, float(getattr(shot_event, "target_mps", speed)), tol,
            self.quality)
        meta.update({"blur_px": blur_px, "marker_xy_px": list(marker_xy),
                     "exposure_s": scene.exposure_s, "seed": seed, "px_per_m": scene.px_per_m})
        return Frame(image=image, path=None, t_s=self._clock(), meta=meta, data=data, suffix=".jpg")


def _render_shot(speed, seed, scene, lcd_set_mps, lcd_tol_mps, quality):
    """Render, JPEG-encode and decode one shot: ``(image, jpeg bytes, blur_px, marker_xy)``.
    Pure (a function of its arguments), so :attr:`Camera.offload` may run it in another process."""
    from ..sim import encode_jpeg, render_frame

    sim_frame = render_frame(speed, seed=seed, scene=scene, lcd_set_mps=lcd_set_mps,
                             lcd_tol_mps=lcd_tol_mps)
    data = encode_jpeg(sim_frame.image, quality)
    # Decode the stored bytes: the session analyses exactly what `blurmeter batch` will read.
    image = cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR),
                         cv2.COLOR_BGR2RGB)
    return image, data, sim_frame.blur_px, tuple(sim_frame.marker_xy)


def _place_marker(scene, arc_mm: float):
    """The scene with the dot ``arc_mm`` along its circle from the optical axis.

    The axle stays where it is, so the dot drops below the top of its circle by
    R(1 - cos(u/R)). The renderer draws the motion horizontal at the dot; off axis the true
    tangent is tilted by u/R (0.02 rad for a 10 mm miss on a 0.5 m rod), a cos error of 2e-4 in
    the blur length, negligible against the speed tolerance. A dot whose centre lies outside the
    frame is not seen: the frame is drawn with invisible ink.
    """
    radius_px = scene.rod_radius_px
    u_px = arc_mm / 1000.0 * scene.px_per_m
    sign = -1.0 if scene.direction == "left" else 1.0
    x0, y0 = scene.marker_center_px
    x = x0 + sign * radius_px * math.sin(u_px / radius_px)
    y = y0 + radius_px * (1.0 - math.cos(u_px / radius_px))
    if 0 <= x < scene.frame_width_px and 0 <= y < scene.frame_height_px and abs(u_px) < radius_px:
        return scene.replace(marker_center_px=(x, y)), True
    return scene.replace(ink_reflectance_rgb=scene.paper_reflectance_rgb), False


def _open(arg: str, options: dict, rig=None) -> SimCamera:
    if arg:
        raise CameraError(f"the sim camera takes no argument (got 'sim:{arg}'); options go after '?'",
                          "config")
    return SimCamera(rig, **take_options(options, _OPTIONS, "sim"))


register_camera("sim", _open, _OPTIONS)
