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
