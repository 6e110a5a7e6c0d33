"""The marker finder under mains flicker: the centre at mid-exposure, not at the light's median time.

Under a lamp that flickers by 50-90 % the smear's two ends are drawn under different light, and
the half-contrast crossings' midpoint moves along the motion (up to 4 px on these frames of the
project's simulator at 1 m/s, 9 px on the outside renderer's ``harsh`` frames).
"""

import math

import cv2
import numpy as np
import pytest

from blurmeter.pipeline import locate_marker
from blurmeter.pipeline._smear_centre import smear_centre_x
from blurmeter.sim import DEFAULT_SCENE, encode_jpeg, render_frame

#: 20 ms of rolling shutter over the frame's 1600 rows.
_LINE_S = 20e-3 / 1600


def _phone(image, sharpen=0.9, quality=80):
    """A phone's ISP: unsharp mask on the tone-mapped image, then JPEG."""
    f = image.astype(np.float32)
    f = f + sharpen * (f - cv2.GaussianBlur(f, (0, 0), 1.2))
    img = np.clip(np.round(f), 0, 255).astype(np.uint8)
    data = np.frombuffer(encode_jpeg(img, quality), np.uint8)
    return cv2.cvtColor(cv2.imdecode(data, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _error(frame):
    found = locate_marker(_phone(frame.image))
    assert found is not None
    tx, ty = frame.marker_xy
    return math.hypot(found.x - 1 - tx, found.y - 1 - ty), found


@pytest.mark.parametrize("hz", [100.0, 120.0])
def test_strong_flicker_with_a_rolling_shutter_leaves_the_centre_within_a_pixel_and_a_half(hz):
    # Seeds whose flicker phase put the light's median time far from mid-exposure: the
    # half-contrast midpoint alone was 3.4-4.2 px off at 80 % (100 Hz).
    scene = DEFAULT_SCENE.replace(flicker_depth=0.85, flicker_hz=hz, rolling_shutter_line_s=_LINE_S)
    errors = [_error(render_frame(v, seed=seed, scene=scene))[0] for v, seed in ((1.0, 1), (1.0, 5), (0.7, 3))]
    assert max(errors) <= 1.5, errors


def test_steady_light_keeps_the_half_contrast_centre():
    # Steady light: every quantile's midpoint is the centre, and the ramps are not fitted.
    scene = DEFAULT_SCENE.replace(flicker_depth=0.0, rolling_shutter_line_s=_LINE_S)
    for v in (0.0, 0.5, 1.0):
        err, _ = _error(render_frame(v, seed=2, scene=scene))
        assert err <= 0.5, (v, err)


def _band(length, pc, depth, phase, cycles=5 / 3, radius=60.0, size=360, noise=0.0, seed=0):
    """A linear-light middle-row profile of a dot smeared under light 1 + m·cos(θ + phase)."""
    x = np.arange(size, dtype=float)
    fine = (np.arange(64) + 0.5) / 64 - 0.5
    cov = np.zeros(size)
    # The dot covers |x - p(t)| <= R while its centre moves from pc - L/2 to pc + L/2.
    for u in fine:
        p = pc + u * length
        w = 1.0 + depth * math.cos(2 * math.pi * cycles * u + phase)
        cov += w * np.clip(radius + 0.5 - np.abs(x - p), 0.0, 1.0)
    cov /= sum(1.0 + depth * math.cos(2 * math.pi * cycles * u + phase) for u in fine)
    cov = np.convolve(cov, np.exp(-0.5 * (np.arange(-6, 7) / 1.5) ** 2) / (1.5 * math.sqrt(2 * math.pi)), "same")
    profile = 0.8 - 0.76 * cov + 0.0001 * (x - size / 2)
    return profile + np.random.default_rng(seed).normal(0, noise, size)


@pytest.mark.parametrize("phase", [0.7, 1.3, 2.6, 4.0, 5.3])
def test_the_ramp_fit_places_the_centre_at_mid_exposure(phase):
    profile = _band(80.0, 181.3, 0.8, phase, noise=0.002, seed=int(phase * 10))
    # Start from where the half-coverage midpoint is (the light's median position).
    cov = (0.8 - profile) / 0.76
    inside = np.flatnonzero(cov > 0.5)
    fit = smear_centre_x(profile, 0.5 * (inside[0] + inside[-1]))
    assert fit is not None
    pc, info = fit
    assert pc == pytest.approx(181.3, abs=0.5)
    assert info["length"] == pytest.approx(80.0, abs=1.5)


def test_the_ramp_fit_declines_symmetric_light_and_short_smears():
    # Light symmetric about mid-exposure (steady, or a flicker peak in its middle) leaves every
    # crossing midpoint at the centre: nothing to correct.
    assert smear_centre_x(_band(80.0, 181.3, 0.0, 0.0), 181.3) is None
    assert smear_centre_x(_band(80.0, 181.3, 0.8, 0.0), 181.3) is None
    assert smear_centre_x(_band(4.0, 181.3, 0.8, 1.0), 181.3) is None        # too short to matter
