"""The rival estimators: hand-checked values and the direction of their response to blur."""

import cv2
import numpy as np
import pytest
from skimage.measure import blur_effect

from blurmeter.estimators import get_estimator
from blurmeter.sim import render_frame

CROP = (slice(519, 920), slice(249, 650))   # the reference crop, 0-based


@pytest.fixture(scope="module")
def frames():
    return {v: render_frame(v, seed=5).image for v in (0.0, 0.3, 0.6)}


def test_laplacian_is_the_variance_of_the_3x3_laplacian():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (1600, 900), dtype=np.uint8)
    crop = img[CROP].astype(float)
    # 4-neighbour Laplacian by hand, borders reflected like OpenCV's default (BORDER_REFLECT_101).
    p = np.pad(crop, 1, mode="reflect")
    lap = p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:] - 4 * crop
    assert get_estimator("laplacian").measure(img).value == pytest.approx(lap.var(), rel=1e-12)


def test_laplacian_falls_and_blur_effect_rises_with_blur(frames):
    lap = [get_estimator("laplacian").measure(frames[v]).value for v in (0.0, 0.3, 0.6)]
    be = [get_estimator("blur-effect").measure(frames[v]).value for v in (0.0, 0.3, 0.6)]
    assert lap[0] > lap[1] > lap[2]
    assert be[0] < be[1] < be[2]


def test_blur_effect_is_scikit_image_on_the_grey_crop(frames):
    grey = cv2.cvtColor(frames[0.3], cv2.COLOR_RGB2GRAY)   # close to the pipeline's grey
    r = get_estimator("blur-effect").measure(frames[0.3])
    ref = blur_effect(grey[CROP] / 255.0, h_size=11, reduce_func=None)
    assert r.details["per_axis"] == pytest.approx(list(ref), abs=0.01)
    assert r.value == r.details["per_axis"][1]
    assert get_estimator("blur-effect", axis=None).measure(frames[0.3]).value == pytest.approx(max(ref), abs=0.01)


def test_cepstrum_finds_the_box_length_of_a_row_blurred_texture():
    rng = np.random.default_rng(3)
    sharp = rng.uniform(0, 255, (1600, 900))
    sharp[700:760, 430:470] = 0                      # a dark patch, so there is a "marker"
    blurred = cv2.blur(sharp, (25, 1), borderType=cv2.BORDER_REFLECT)
    r = get_estimator("cepstrum").measure(np.clip(blurred, 0, 255).astype(np.uint8))
    assert r.measurable and r.value == pytest.approx(25, abs=1)


def test_cepstrum_reads_the_smear_of_a_simulated_frame_or_says_it_cannot():
    r = get_estimator("cepstrum").measure(render_frame(0.5, seed=3).image)
    assert r.measurable and r.value == pytest.approx(35, abs=2)
    rest = get_estimator("cepstrum", min_depth=50).measure(render_frame(0.0, seed=3).image)
    assert not rest.measurable and "no cepstral peak" in rest.reason
