"""Both fast paths (compiled kernels, numpy) equal the direct O(M·N²) oracle on every row."""

import numpy as np
import pytest

from blurmeter.pipeline import analyze_rows, apply_crop, crop_box, direct, resolve_options, to_grey

from ._frames import disc_image, rig_frame

# Every test here runs once per row-stage implementation (conftest.row_backend).
pytestmark = pytest.mark.usefixtures("row_backend")

EXACT = ("p", "p_bar", "j_hat", "j_hat_raw", "v_hat", "q", "sigma", "sigma_filled", "trend_slow",
         "trend_fast")


def assert_same_rows(grey, **overrides):
    opts = resolve_options(**overrides)
    fast = analyze_rows(grey, opts)
    slow = direct.analyze_rows(grey, opts)
    for name in EXACT:
        a, b = getattr(fast, name), getattr(slow, name)
        bad = np.flatnonzero(~((a == b) | (np.isnan(a) & np.isnan(b))))
        assert bad.size == 0, f"{name} differs on rows {bad[:10].tolist()}: {a[bad[:3]]} vs {b[bad[:3]]}"
    assert np.array_equal(fast.rejected_by, slow.rejected_by)
    assert np.allclose(fast.rho, slow.rho, rtol=1e-12, equal_nan=True)
    return fast


@pytest.mark.parametrize("blur, seed, offset", [(1, 0, 0), (8, 1, 0), (20, 2, 5), (35, 3, -12),
                                                (12, 4, 20)])
def test_blurred_noisy_discs(blur, seed, offset):
    img = disc_image(blur, seed, size=101, diameter=40, offset=offset)
    rows = assert_same_rows(img)
    assert np.isfinite(rows.q).any()   # the case exercises the whole chain


def test_pure_noise():
    img = np.random.default_rng(9).integers(0, 256, (61, 61)).astype(np.uint8)
    assert_same_rows(img)


@pytest.mark.parametrize("overrides", [
    {"tie_rule": "first"},
    {"tie_rule": "first", "complement_rule": "paper"},
    {"tie_rule": "random", "tie_seed": 5},
    {"acf_normalization": "per-lag"},
    {"prominence_definition": "paper"},
    {"prominence_mode": "fixed", "prominence_fixed": 0.05},
    {"sigma_fill": "nearest", "zscore_ddof": 0, "prominence_ddof": 0},
    {"rope_rule": "paper", "theta": 30},
    {"flat_rows": "zero"},
    {"empty_lower_peaks": "reject-all", "adaptive_filter": False},
    {"trend_window_unit": "pixels", "slow_window": 30, "fast_window": 8},
    {"preset": "paper-text"},
])
def test_option_variants(overrides):
    img = disc_image(15, 7, size=81, diameter=32, offset=3)
    img[:4] = 200    # flat rows take part too
    overrides = dict(overrides)
    preset = overrides.pop("preset", "reference")
    opts = resolve_options(preset, **overrides)
    fast = analyze_rows(img, opts)
    slow = direct.analyze_rows(img, opts)
    for name in EXACT:
        assert np.array_equal(getattr(fast, name), getattr(slow, name), equal_nan=True), name
    assert np.array_equal(fast.rejected_by, slow.rejected_by)


def test_plateaus_in_a_noiseless_image():
    # No noise: many exact ties in the ACF and in the slopes.
    img = disc_image(10, 0, size=61, diameter=30, noise=0.0)
    assert_same_rows(img)
    assert_same_rows(img, tie_rule="first")


def test_rig_like_frame_crop():
    frame = rig_frame(25, 5)
    opts = resolve_options(crop_size=121)
    grey = to_grey(apply_crop(frame, crop_box(frame.shape[1], frame.shape[0], opts)))
    assert_same_rows(grey, crop_size=121)


def test_simulated_rig_frames():
    from blurmeter.sim import render_frame

    for velocity, seed in ((0.0, 3), (0.3, 1), (0.8, 2)):
        frame = render_frame(velocity, seed=seed).image
        opts = resolve_options(crop_size=101)
        grey = to_grey(apply_crop(frame, crop_box(frame.shape[1], frame.shape[0], opts)))
        assert_same_rows(grey, crop_size=101)


def test_one_larger_crop():
    img = disc_image(30, 11, size=161, diameter=64)
    rows = assert_same_rows(img)
    assert 0.15 < np.isfinite(rows.q).mean() < 0.45


def test_full_reference_crop_401():
    # The paper's crop size, once (the oracle needs a few seconds here).
    rows = assert_same_rows(disc_image(20, 12))
    assert np.isfinite(rows.q).sum() > 50
