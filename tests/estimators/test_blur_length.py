"""blur-length: accuracy, monotonicity, position and direction independence, refusals."""

import math

import numpy as np
import pytest

from blurmeter.estimators import get_estimator
from blurmeter.estimators.blur_length import linear_table
from blurmeter.sim import CLASSIC_SCENE, DEFAULT_SCENE, HARSH_SCENE, encode_jpeg, render_frame

import cv2

EST = get_estimator("blur-length")


def _jpeg(image, quality=92):
    data = np.frombuffer(encode_jpeg(image, quality), np.uint8)
    return cv2.cvtColor(cv2.imdecode(data, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


@pytest.mark.parametrize("scene", [DEFAULT_SCENE, CLASSIC_SCENE], ids=["effects", "classic"])
def test_reads_the_true_smear_length_over_the_whole_range(scene):
    values, truth = [], []
    for i, v in enumerate(np.arange(0.0, 1.01, 0.1)):
        f = render_frame(round(v, 1), seed=20 + i, scene=scene)
        r = EST.measure(_jpeg(f.image))
        assert r.measurable, r.reason
        values.append(r.value)
        truth.append(f.blur_px)
    err = np.array(values) - np.array(truth)
    # Within 0.5 px from 7 to 70 px (MAQ saturates above ~0.7 m/s; this does not), ~1 px at rest.
    assert np.abs(err[1:]).max() < 0.5
    assert abs(err[0]) < 1.5
    assert np.all(np.diff(values) > 5.0)          # monotonic: every 0.1 m/s step adds ~7 px


@pytest.mark.parametrize("v, noise", [(0.0, False), (0.1, True), (0.5, True), (1.0, True)])
def test_moving_the_marker_30_px_in_the_crop_changes_the_value_by_under_half_a_pixel(v, noise):
    # At rest the value is pure noise (about +-0.6 px, the square root of a noisy L²), and the
    # noise seen by the marker changes with its position; there the sensor noise is off.
    base = DEFAULT_SCENE.replace(sensor_noise=noise)
    values = []
    for dx, dy in ((0, 0), (-30, 0), (30, 0), (0, -30), (0, 30), (30, 30)):
        scene = base.replace(marker_center_px=(449.0 + dx, 719.0 + dy))
        values.append(EST.measure(render_frame(v, seed=4, scene=scene).image).value)
    assert max(values) - min(values) <= 0.5, (v, values)


def test_either_direction_of_motion_gives_the_same_length():
    for v in (0.3, 0.9):
        left = EST.measure(render_frame(v, seed=6, scene=DEFAULT_SCENE.replace(direction="left")).image)
        right = EST.measure(render_frame(v, seed=6, scene=DEFAULT_SCENE.replace(direction="right")).image)
        assert abs(left.value - right.value) <= 0.3
        assert left.details["shear_px_per_row"] == pytest.approx(-right.details["shear_px_per_row"], abs=0.004)


def test_rolling_shutter_shear_is_measured_and_removed():
    scene = CLASSIC_SCENE.replace(rolling_shutter_line_s=3e-5)
    f = render_frame(1.0, seed=2, scene=scene)
    r = EST.measure(f.image)
    assert r.details["shear_px_per_row"] == pytest.approx(-f.velocity_mps * scene.px_per_m * 3e-5, rel=0.05)
    assert r.value == pytest.approx(f.blur_px, abs=0.5)


def test_harsh_frames_stay_within_a_pixel():
    for i, v in enumerate((0.2, 0.6, 1.0)):
        f = render_frame(v, seed=40 + i, scene=HARSH_SCENE)
        r = EST.measure(_jpeg(f.image, 75))
        assert r.measurable and r.value == pytest.approx(f.blur_px, abs=1.0)


def test_refuses_a_smear_that_leaves_the_crop_and_a_vertical_smear():
    scene = DEFAULT_SCENE.replace(marker_center_px=(449.0 + 140, 719.0))
    r = EST.measure(render_frame(0.8, seed=1, scene=scene).image)
    assert not r.measurable and "edge of the 401×401 crop" in r.reason
    # Motion along the columns: the row marginal is not the column marginal smeared along x.
    img = render_frame(0.8, seed=1).image.copy()
    crop = img[519:920, 249:650]
    img[519:920, 249:650] = crop.transpose(1, 0, 2)
    r = EST.measure(img)
    assert not r.measurable and "not moving along the rows" in r.reason


def test_linear_table_inverts_the_srgb_curve():
    t = linear_table("srgb")
    assert t[0] == 0 and t[255] == pytest.approx(1.0)
    assert t[128] == pytest.approx(((128 / 255 + 0.055) / 1.055) ** 2.4)
    assert linear_table("gamma", 2.0)[51] == pytest.approx(0.04)


def test_additive_noise_a_moderate_level_is_read_an_extreme_one_refused():
    from blurmeter.evaluation import perturb
    from blurmeter.pipeline import resolve_options

    f = render_frame(0.5, seed=8)
    rng = np.random.default_rng(0)
    moderate, _ = perturb(f.image, "noise", 0.05, rng, resolve_options("reference"))
    r = EST.measure(moderate)
    assert r.measurable and r.value == pytest.approx(f.blur_px, abs=1.0)
    extreme, _ = perturb(f.image, "noise", 0.4, rng, resolve_options("reference"))
    r = EST.measure(extreme)
    assert not r.measurable and "too noisy to find the marker" in r.reason
