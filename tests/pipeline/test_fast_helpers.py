"""The helpers behind the fast path: FFT length and lag aliasing, in-place quantisation,
the one-filter EMA slope and the centred-row factorisation of the z-score."""

import numpy as np
import pytest

from blurmeter.pipeline._numeric import quantize, quantize_inplace, quantize_scaled
from blurmeter.pipeline.mape import acf_length, autocorrelation_half
from blurmeter.pipeline.normalize import center_rows, zscore_rows
from blurmeter.pipeline.rope import ema, ema_slope, slope


def direct_acf(z):
    n = z.shape[1]
    return np.array([[np.dot(row[lag:], row[:n - lag]) for lag in range(n)] for row in z])


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 8, 37, 40, 41, 100, 101, 400, 401, 402])
def test_acf_length_is_even_fast_and_long_enough(n):
    length = acf_length(n)
    assert length % 2 == 0 and length >= 2 * n - 2
    assert length == 2 * n - 2 or length >= 2 * n - 1


def test_the_paper_crop_uses_the_aliased_length_800():
    assert acf_length(401) == 800


@pytest.mark.parametrize("n", [2, 3, 4, 5, 8, 36, 37, 40, 41, 100, 101, 401, 402])
@pytest.mark.parametrize("normalization", ["global", "per-lag"])
def test_fft_acf_matches_direct_sums_for_aliased_and_unaliased_lengths(n, normalization):
    rng = np.random.default_rng(n)
    z = zscore_rows(rng.normal(size=(9, n)))
    a = direct_acf(z)
    if normalization == "global":
        expect = a / a[:, :1]
    else:
        head = np.array([[np.dot(r[:n - l], r[:n - l]) for l in range(n)] for r in z])
        tail = np.array([[np.dot(r[l:], r[l:]) for l in range(n)] for r in z])
        expect = a / np.sqrt(head * tail)
    h = autocorrelation_half(z, normalization, decimals=13)
    # Quantised to 1e-13: the FFT round-off is far below, except where the per-lag
    # denominator is tiny.
    assert np.allclose(h, expect, rtol=0, atol=1e-9 if normalization == "per-lag" else 2e-13)
    if normalization == "global" and acf_length(n) == 2 * n - 2:
        # The aliased lag is recomputed as one product, so it carries no FFT error at all.
        assert np.allclose(h[:, -1], expect[:, -1], rtol=0, atol=1e-13)


def test_aliased_last_lag_is_the_single_end_product():
    # N = 3 -> L = 4 = 2N-2: circular lag 2 would be a[2] + a[-2] = 2 a[2].
    z = np.array([[1.0, -2.0, 3.0]])
    h = autocorrelation_half(z, decimals=12)
    a0 = 1.0 + 4.0 + 9.0
    assert h[0, 2] == quantize(3.0 * 1.0 / a0, 12)
    assert h[0, 1] == quantize((-2.0 * 1.0 + 3.0 * -2.0) / a0, 12)


def test_acf_blocks_do_not_change_the_result():
    from blurmeter.pipeline import mape
    z = zscore_rows(np.random.default_rng(2).normal(size=(150, 61)))
    whole = autocorrelation_half(z)
    saved = mape._ACF_BLOCK_ROWS
    try:
        mape._ACF_BLOCK_ROWS = 7
        assert np.array_equal(autocorrelation_half(z), whole)
    finally:
        mape._ACF_BLOCK_ROWS = saved


def test_flat_and_nan_rows_give_nan_acf():
    z = np.zeros((2, 9))
    z[1] = np.nan
    assert np.all(np.isnan(autocorrelation_half(z)))


@pytest.mark.parametrize("decimals", [0, 3, 10])
def test_quantize_inplace_is_bit_identical_to_quantize(decimals):
    rng = np.random.default_rng(decimals)
    x = np.concatenate([rng.normal(size=5000) * 10.0 ** rng.integers(-12, 6, 5000),
                        [0.0, -0.0, np.nan, np.inf, -np.inf, 0.5, 2.5, -2.5e-10]])
    expect = quantize(x, decimals)
    got = quantize_inplace(x.copy(), decimals)
    assert np.array_equal(got.view(np.int64), expect.view(np.int64))


def test_quantize_scaled_lands_on_the_quantize_grid():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(20, 30))
    scale = rng.uniform(0.1, 3.0, (20, 1))
    got = quantize_scaled(x, scale, 10)
    expect = quantize(x * scale, 10)
    assert np.max(np.abs(got - expect)) <= 1.01e-10      # at most one grid step, at half-way points
    assert np.mean(got == expect) > 0.999
    assert np.array_equal(quantize(got, 10), got)        # already on the grid
    with pytest.raises(ValueError):
        quantize_scaled(x, scale, -1)


def test_ema_slope_equals_slope_of_ema():
    rng = np.random.default_rng(6)
    x = rng.normal(size=(40, 50)) * 30.0
    assert np.array_equal(ema_slope(x, 0.15, 10), slope(ema(x, 0.15), 10))
    assert np.array_equal(ema_slope(x, 0.5, 6), slope(ema(x, 0.5), 6))
    assert ema_slope(x[:, :1]).shape == (40, 0)


def test_ema_slope_scale_is_the_slope_of_the_scaled_rows():
    rng = np.random.default_rng(7)
    x = rng.normal(size=(10, 30))
    scale = rng.uniform(0.5, 2.0, 10)
    got = ema_slope(x, scale=scale)
    expect = slope(ema(x * scale[:, None]))
    assert np.max(np.abs(got - expect)) <= 1.01e-10
    scale[3] = np.nan
    assert np.all(np.isnan(ema_slope(x, scale=scale)[3]))


def test_centred_rows_and_inverse_std_factor_the_zscore():
    rng = np.random.default_rng(8)
    x = rng.integers(0, 256, (12, 25)).astype(np.uint8)
    x[2] = 7
    for ddof in (0, 1):
        centred, inv = center_rows(x, ddof)
        z = zscore_rows(x, ddof)
        live = np.arange(12) != 2
        assert np.allclose(centred[live] * inv[live, None], z[live], rtol=1e-14, atol=1e-14)
        assert np.array_equal(centred, x - x.mean(axis=1, keepdims=True))
        assert np.isnan(inv[2]) and np.all(centred[2] == 0.0)
    assert center_rows(x, 1, "zero")[1][2] == 0.0


@pytest.mark.parametrize("blur, seed, diameter, offset, noise", [(44, 473513, 15.0, -16.0, 2.0),
                                                                  (36, 456110, 37.0, -8.0, 1.0)])
def test_per_lag_acf_at_the_extreme_lags_agrees_with_the_oracle(blur, seed, diameter, offset, noise):
    # The per-lag normalisation divides the last lags by tiny overlap energies, which
    # magnifies FFT round-off to the size of the quantisation grid. These two images
    # (paper-text preset) gave a different p than the direct sums on one row each with the
    # former irfft of length 216; the DCT-I inverse at length 200 with the exact last lag
    # agrees with them.
    from blurmeter.pipeline import analyze_rows, direct, resolve_options

    from ._frames import disc_image

    img = disc_image(blur, seed, size=101, diameter=diameter, offset=offset, noise=noise)
    opts = resolve_options("paper-text")
    fast, slow = analyze_rows(img, opts), direct.analyze_rows(img, opts)
    assert np.array_equal(fast.p, slow.p, equal_nan=True)
    assert np.array_equal(fast.rejected_by, slow.rejected_by)


def test_steepest_step_marks_a_row_with_one_nan_slope():
    from blurmeter.pipeline.rope import steepest_step

    j, v = steepest_step(np.array([[1.0, np.nan, 3.0], [-1.0, 2.0, -4.0], [0.5, 0.5, np.nan]]))
    assert np.isnan(j[0]) and np.isnan(v[0]) and np.isnan(j[2]) and np.isnan(v[2])
    assert j[1] == 3.0 and v[1] == -4.0
