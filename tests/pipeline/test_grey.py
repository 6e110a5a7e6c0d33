import numpy as np
import pytest

from blurmeter.pipeline import RGB2GRAY_WEIGHTS, to_grey


def test_weights_are_matlab_rgb2gray():
    assert RGB2GRAY_WEIGHTS == (0.298936021293775, 0.587043074451121, 0.114020904255103)


def test_uint8_rounds_half_away_from_zero_with_exact_weights():
    img = np.array([[[255, 255, 255], [1, 0, 0], [0, 1, 0], [0, 0, 5], [10, 20, 30], [2, 0, 0]]],
                   dtype=np.uint8)
    g = to_grey(img)
    assert g.dtype == np.uint8
    # 0.2989*2 = 0.598 -> 1; 0.114*5 = 0.570 -> 1; 10*.2989+20*.5870+30*.1140 = 18.1 -> 18
    assert g.tolist() == [[255, 0, 1, 1, 18, 1]]


def test_rounding_boundary_uses_the_exact_sum():
    # R=G=B=x gives x*(sum of weights), just below x: must still round to x.
    img = np.repeat(np.arange(256, dtype=np.uint8)[None, :, None], 3, axis=2)
    assert np.array_equal(to_grey(img)[0], np.arange(256))


def test_matches_termwise_arithmetic_on_random_pixels():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    w = RGB2GRAY_WEIGHTS
    f = img.astype(float)
    expect = np.floor(w[0] * f[..., 0] + w[1] * f[..., 1] + w[2] * f[..., 2] + 0.5)
    assert np.array_equal(to_grey(img), expect)


def test_float_input_keeps_unrounded_values_on_255_scale():
    img = np.zeros((1, 1, 3))
    img[0, 0] = (1.0, 0.0, 0.0)           # max <= 1: read as [0, 1]
    assert to_grey(img)[0, 0] == pytest.approx(255 * RGB2GRAY_WEIGHTS[0])
    img2 = np.full((1, 2, 3), 100.5)      # max > 1: read as [0, 255]
    assert to_grey(img2)[0, 0] == pytest.approx(100.5 * sum(RGB2GRAY_WEIGHTS))


def test_rgba_drops_alpha_and_grey_passes_through():
    img = np.zeros((2, 2, 4), dtype=np.uint8)
    img[..., 1] = 100
    img[..., 3] = 7
    assert np.all(to_grey(img) == 59)
    grey = np.arange(6, dtype=np.uint8).reshape(2, 3)
    assert np.array_equal(to_grey(grey), grey)


@pytest.mark.parametrize("bad, exc", [
    (np.zeros((4, 4, 2), dtype=np.uint8), ValueError),
    (np.zeros(5, dtype=np.uint8), ValueError),
    (np.array([["a", "b"]]), TypeError),
    (np.zeros((3, 3), dtype=bool), TypeError),
    (np.full((3, 3), np.nan), ValueError),
    (np.full((3, 3), 300.0), ValueError),
    (np.full((3, 3), 300, dtype=np.int32), ValueError),
    (np.zeros((0, 3), dtype=np.uint8), ValueError),
])
def test_bad_input_is_rejected_with_a_clear_error(bad, exc):
    with pytest.raises(exc):
        to_grey(bad)


def test_uint16_rgb_is_rounded_at_16_bits_then_put_on_the_0_255_scale():
    import numpy as np

    from blurmeter.pipeline import RGB2GRAY_WEIGHTS, to_grey

    rgb = np.array([[[65535, 65535, 65535], [1000, 2000, 3000], [0, 1, 0]]], dtype=np.uint16)
    w = RGB2GRAY_WEIGHTS
    g16 = np.floor(np.array([65535.0, w[0] * 1000 + w[1] * 2000 + w[2] * 3000, w[1]]) + 0.5)
    np.testing.assert_array_equal(to_grey(rgb), (g16 / 257.0)[None, :])
    assert to_grey(rgb).dtype == np.float64 and to_grey(rgb)[0, 0] == 255.0
    np.testing.assert_array_equal(to_grey(rgb[:, :, 0]), rgb[:, :, 0] / 257.0)
