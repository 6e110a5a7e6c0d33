"""--crop-center auto corrects trigger jitter without removing the smear's displacement (issue 11 §5).

A simulated sweep is calibrated four ways; the frames of the second copy are shifted by
up to ±20 px (trigger jitter, a misaligned camera). The numbers are compared as the
restricted calibration (v <= 0.7 m/s) that models use by default.
"""

import numpy as np
import pytest

from blurmeter import analyze, calibrate
from blurmeter.pipeline import resolve_options
from blurmeter.sim import render_frame


@pytest.fixture(scope="module")
def sweep():
    rng = np.random.default_rng(7)
    velocities, plain, shifted = [], [], []
    for v in np.round(np.arange(0.0, 1.01, 0.1), 1):
        for k in range(4):
            frame = render_frame(float(v), seed=int(1000 * v) + k).image
            dx, dy = (int(d) for d in rng.integers(-20, 21, 2))
            velocities.append(float(v))
            plain.append(frame)
            shifted.append(np.roll(frame, (dy, dx), axis=(0, 1)))
    return np.array(velocities), plain, shifted


def _restricted(velocity, frames, **options):
    opts = resolve_options("reference", **options)
    maq = np.array([analyze(f, options=opts).maq for f in frames])
    assert np.all(np.isfinite(maq))
    return calibrate(velocity, maq, degree=2, max_velocity=0.7).restricted


def test_shifted_sweep_with_auto_calibrates_as_well_as_the_unshifted_fixed_crop(sweep):
    v, plain, shifted = sweep
    fixed = _restricted(v, plain)
    jittered = _restricted(v, shifted)
    auto = _restricted(v, shifted, crop_center="auto")
    # The shifts matter: with the fixed crop they ruin the calibration ...
    assert jittered.cv_mae > 3 * fixed.cv_mae and jittered.r2 < fixed.r2
    # ... and auto undoes them: at least as good as the unshifted sweep with the fixed crop.
    assert auto.r2 >= fixed.r2
    assert auto.cv_mae <= fixed.cv_mae
    assert auto.max_error <= fixed.max_error * 1.1
    # It still measures blur: the MAQ span grows with speed as with the fixed crop.
    assert auto.maq_range[1] - auto.maq_range[0] > 0.8 * (fixed.maq_range[1] - fixed.maq_range[0])


# Known shifts, two of them purely along the motion (x), one purely across it (y).
KNOWN_SHIFTS = ((-20, 0), (20, 0), (-10, 15), (10, -20), (0, 20))


@pytest.mark.parametrize("velocity", [0.0, 0.2, 0.4, 0.6])
def test_auto_follows_known_shifts_exactly_where_the_fixed_crop_does_not(velocity):
    frame = render_frame(velocity, seed=11).image
    auto = resolve_options("reference", crop_center="auto")
    fixed = resolve_options("reference")
    a0, f0 = analyze(frame, options=auto), analyze(frame, options=fixed)
    fixed_moves = []
    for dx, dy in KNOWN_SHIFTS:
        shifted = np.roll(frame, (dy, dx), axis=(0, 1))
        a = analyze(shifted, options=auto)
        # The crop moves with the frame, so the measurement does not move at all.
        assert (a.crop.left - a0.crop.left, a.crop.top - a0.crop.top) == (dx, dy)
        assert a.maq == pytest.approx(a0.maq, abs=1e-9)
        fixed_moves.append(abs(analyze(shifted, options=fixed).maq - f0.maq))
    # The same shifts move the fixed crop's MAQ by several px (along the motion).
    assert max(fixed_moves) > 5.0


def test_auto_registers_the_trailing_side_not_the_centroid():
    # The rig moves the marker left, so the trailing end is the smear's right end. Centring
    # on the smear (the former 'auto') puts the crop at its middle whatever the blur, which
    # removes the displacement that carries the signal; the trailing-end registration moves
    # the crop towards the trailing end as the blur grows (on the simulated rig by ~0.25 of
    # the blur length; a perfect registration would be 0.5, docs/method.md §2.1).
    auto = resolve_options("reference", crop_center="auto", crop_auto="trailing-end")
    centroid = resolve_options("reference", crop_center="auto")      # the default since issue 15
    offsets = []
    for v in (0.3, 0.5, 0.7):
        sim = render_frame(v, seed=11)
        centre = analyze(sim.image, options=auto).crop.left + 200  # 401-px crop, 0-based
        mid = analyze(sim.image, options=centroid).crop.left + 200
        assert abs(mid - sim.marker_xy[0]) <= 1.5
        offsets.append((centre - sim.marker_xy[0]) / sim.blur_px)
    assert all(0.15 < k < 0.55 for k in offsets), offsets
