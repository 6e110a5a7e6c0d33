import math

import cv2
import numpy as np
import pytest

from blurmeter.sim import DEFAULT_SCENE, SceneConfig, encode_jpeg, render_frame
from blurmeter.sim import _raster

# A flat, noise-free, perfectly focused scene in steady light with a global shutter isolates
# the geometry of the exposure (the frame effects have tests of their own in test_effects.py).
CLEAN = SceneConfig(sensor_noise=False, trigger_jitter_px=0.0, speed_tolerance_mps=0.0, lcd=False,
                    psf="none", vignetting=0.0, illumination_tilt=(0.0, 0.0),
                    illumination_hotspot=0.0).without_effects()
MX, MY = DEFAULT_SCENE.marker_center_px
D = DEFAULT_SCENE.dot_diameter_px


def _srgb_decode(v):
    v = np.asarray(v, dtype=np.float64) / 255.0
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def _coverage(image, scene, centre=(MX, MY)):
    """Ink fraction per pixel from the green channel, undoing the tone curve.

    The paper level is taken beside the marker (same rows, both sides), since
    the light is uneven across the frame.
    """
    lin = _srgb_decode(image[..., 1])
    cx, cy = int(centre[0]), int(centre[1])
    rows = slice(max(cy - 150, 0), cy + 150)
    side = np.concatenate([lin[rows, max(cx - 390, 0):max(cx - 250, 1)].ravel(),
                           lin[rows, cx + 250:cx + 390].ravel()])
    paper = np.median(side)
    ink = paper * scene.ink_reflectance_rgb[1] / scene.paper_reflectance_rgb[1]
    return (paper - lin) / (paper - ink)


def _width(profile, level):
    """Distance between the first and last sub-pixel crossings of ``level``."""
    above = np.nonzero(profile > level)[0]
    a, b = above[0], above[-1]

    def cross(i0, i1):
        p0, p1 = profile[i0], profile[i1]
        return i0 + (level - p0) / (p1 - p0) * (i1 - i0)

    return cross(b, b + 1) - cross(a - 1, a)


def _row_profile(cov, y, half=4):
    r = int(round(y))
    return cov[r - half:r + half + 1].mean(axis=0)


def _centroid(cov, box=(550, 900, 250, 650)):
    y0, y1, x0, x1 = box
    c = np.clip(cov[y0:y1, x0:x1], 0, None)
    ys, xs = np.mgrid[y0:y1, x0:x1]
    return float((c * xs).sum() / c.sum()), float((c * ys).sum() / c.sum())


def test_frame_format():
    f = render_frame(0.4, seed=3)
    assert f.image.shape == (1600, 900, 3) and f.image.dtype == np.uint8
    assert f.metadata["px_per_m"] == pytest.approx(4200.0)
    assert f.metadata["velocity_actual_mps"] == f.velocity_mps


def test_static_dot_has_the_configured_diameter():
    f = render_frame(0.0, scene=CLEAN)
    cov = _coverage(f.image, CLEAN)
    # Area-integrated ink equals the disc area (8-bit rounding aside).
    assert cov[500:950, 300:600].sum() == pytest.approx(math.pi * (D / 2) ** 2, rel=0.003)
    assert _width(cov[int(MY)], 0.5) == pytest.approx(D, abs=0.5)
    assert _width(cov[:, int(MX)], 0.5) == pytest.approx(D, abs=0.5)

    # The default camera (noise, lens blur) still shows the same diameter at half contrast.
    g = render_frame(0.0, seed=2, scene=DEFAULT_SCENE.replace(trigger_jitter_px=0.0))
    cov = _coverage(g.image, DEFAULT_SCENE)
    assert _width(_row_profile(cov, MY), 0.5) == pytest.approx(D, abs=1.5)
    column = cov[500:950, int(MX) - 4:int(MX) + 5].mean(axis=1)
    assert _width(column, 0.5) == pytest.approx(D, abs=1.5)


@pytest.mark.parametrize("velocity", [0.3, 0.7, 1.0])
def test_smear_support_is_diameter_plus_blur_length(velocity):
    f = render_frame(velocity, scene=CLEAN)
    cov = _coverage(f.image, CLEAN)
    assert f.blur_px == pytest.approx(velocity * CLEAN.exposure_s * CLEAN.px_per_m)
    # Any ink at all (8-bit: about 1 grey level) marks the support of the smear.
    assert _width(cov[int(MY)], 0.004) == pytest.approx(D + f.blur_px, abs=1.5)


@pytest.mark.parametrize("velocity, seed", [(0.0, 1), (0.5, 2), (1.0, 3)])
def test_measured_smear_extent_in_a_default_frame(velocity, seed):
    # Noisy, lens-blurred frame: the extent is read from mid-contrast levels,
    # width(50 %) + width(25 %) - width(75 %) = D + L for a trapezoidal row profile.
    # The focus error is held at the scene's PSF: a wider PSF moves this mid-level
    # measure by ~0.5 px, which the 3 px tolerance (already 2.7 px used at rest) cannot absorb.
    f = render_frame(velocity, seed=seed, scene=DEFAULT_SCENE.without_effects("defocus_jitter_px"))
    cov = _coverage(f.image, DEFAULT_SCENE)
    prof = _row_profile(cov, f.marker_xy[1])
    extent = _width(prof, 0.5) + _width(prof, 0.25) - _width(prof, 0.75)
    assert extent == pytest.approx(D + f.blur_px, abs=3.0)


def test_blur_scales_linearly_with_velocity_and_exposure():
    lengths = {}
    for exposure in (1 / 60, 1 / 30):
        scene = CLEAN.replace(exposure_s=exposure)
        for v in (0.2, 0.4):
            f = render_frame(v, scene=scene)
            assert f.blur_px == pytest.approx(v * exposure * 4200.0)
            prof = _coverage(f.image, scene)[int(MY)]
            # Ramp length of the trapezoidal row profile.
            lengths[(exposure, v)] = _width(prof, 0.25) - _width(prof, 0.75)
    assert lengths[(1 / 60, 0.2)] == pytest.approx(14.0, abs=0.5)
    assert lengths[(1 / 60, 0.4)] == pytest.approx(2 * lengths[(1 / 60, 0.2)], abs=0.5)
    assert lengths[(1 / 30, 0.2)] == pytest.approx(2 * lengths[(1 / 60, 0.2)], abs=0.5)
    assert lengths[(1 / 30, 0.4)] == pytest.approx(4 * lengths[(1 / 60, 0.2)], abs=1.0)


@pytest.mark.parametrize("centre", [(449.0, 719.0), (300.5, 650.25)])
def test_dot_centre_at_mid_exposure_is_the_configured_position(centre):
    scene = CLEAN.replace(marker_center_px=centre)
    f = render_frame(0.7, scene=scene)
    assert f.marker_xy == pytest.approx(centre, abs=1e-9)
    cov = _coverage(f.image, scene, centre)
    cx, cy = _centroid(cov, (int(centre[1]) - 150, int(centre[1]) + 150,
                             int(centre[0]) - 150, int(centre[0]) + 150))
    assert cx == pytest.approx(centre[0], abs=0.05)
    # The arc bows by a twentieth of a pixel here: the centroid sits that much lower.
    assert cy == pytest.approx(centre[1], abs=0.1)


def test_trigger_jitter_moves_the_reported_and_the_rendered_centre():
    scene = CLEAN.replace(trigger_jitter_px=6.0)
    offsets = []
    for seed in (1, 2):
        f = render_frame(0.5, seed=seed, scene=scene)
        cx, cy = _centroid(_coverage(f.image, scene))
        assert (cx, cy) == pytest.approx(f.marker_xy, abs=0.1)
        offsets.append(f.marker_xy[0] - MX)
    assert offsets[0] != offsets[1]
    assert max(abs(o) for o in offsets) > 0.5


def test_the_marker_follows_the_circular_arc():
    # On a short rod the arc's curvature is visible: the ends of the smear lie
    # lower than its middle, by R (1 - sin(a)/a) on average, a = L / (2R).
    scene = CLEAN.replace(rod_radius_m=0.05)
    f = render_frame(1.0, scene=scene)
    R = scene.rod_radius_px
    a = f.blur_px / (2 * R)
    expected_drop = R * (1 - math.sin(a) / a)
    assert expected_drop == pytest.approx(0.97, abs=0.01)
    cx, cy = _centroid(_coverage(f.image, scene))
    assert cx == pytest.approx(MX, abs=0.05)
    assert cy - MY == pytest.approx(expected_drop, abs=0.15)


def test_direction_sets_the_sign_of_the_jitter_along_the_motion():
    left = render_frame(0.5, seed=4, scene=CLEAN.replace(trigger_jitter_px=5.0))
    right = render_frame(0.5, seed=4, scene=CLEAN.replace(trigger_jitter_px=5.0, direction="right"))
    assert left.marker_xy[0] - MX == pytest.approx(-(right.marker_xy[0] - MX))
    assert left.metadata["trigger_offset_px"] == right.metadata["trigger_offset_px"]


def _second_moment(profile):
    x = np.arange(profile.size)
    c = np.clip(profile, 0, None)
    mean = (c * x).sum() / c.sum()
    return float((c * (x - mean) ** 2).sum() / c.sum())


def test_trapezoidal_shutter_adds_the_ramp_to_the_sweep():
    # Row profile = chord * sweep: variances add, and a trapezoidal shutter's
    # sweep has variance (L^2 + L_ramp^2) / 12 against L^2 / 12 for a box.
    ramp = 0.004
    box = render_frame(1.0, scene=CLEAN)
    trap = render_frame(1.0, scene=CLEAN.replace(shutter_ramp_s=ramp))
    assert trap.blur_px == box.blur_px
    m_box = _second_moment(_coverage(box.image, CLEAN)[int(MY)])
    m_trap = _second_moment(_coverage(trap.image, CLEAN)[int(MY)])
    assert math.sqrt(12 * (m_trap - m_box)) == pytest.approx(ramp * 4200.0, abs=1.0)
    # And the box shutter's own sweep: chord variance D^2/12 plus L^2/12.
    assert math.sqrt(12 * m_box - D ** 2) == pytest.approx(box.blur_px, abs=1.5)


def test_same_seed_same_frame_other_seed_other_noise():
    a = render_frame(0.6, seed=11)
    b = render_frame(0.6, seed=11)
    c = render_frame(0.6, seed=12)
    assert np.array_equal(a.image, b.image)
    assert a.velocity_mps == b.velocity_mps and a.marker_xy == b.marker_xy
    assert not np.array_equal(a.image, c.image)
    assert a.velocity_mps != c.velocity_mps


def test_speed_jitter_stays_inside_the_stability_gate():
    speeds = [render_frame(0.5, seed=s, scene=DEFAULT_SCENE.replace(sensor_noise=False)).velocity_mps
              for s in range(8)]
    assert all(abs(v - 0.5) <= 0.01 for v in speeds)
    assert len(set(speeds)) == len(speeds)
    assert min(speeds) < 0.5 < max(speeds)
    rest = render_frame(0.0, seed=5)
    assert rest.velocity_mps == 0.0 and rest.blur_px == 0.0


def _predicted_noise_grey(scene, region):
    y0, y1, x0, x1 = region
    S = _raster.background(scene)["linear"][y0:y1, x0:x1, 1].astype(np.float64)
    sigma_lin = np.sqrt(S * scene.electrons_at_full_scale + scene.read_noise_electrons ** 2) \
        / scene.electrons_at_full_scale
    slope = 255 * 1.055 / 2.4 * S ** (1 / 2.4 - 1)   # d(sRGB)/d(linear)
    # Both compared frames are rounded to integers: add the quantisation variance.
    return float(np.sqrt(np.mean((slope * sigma_lin) ** 2) + 1 / 6))


@pytest.mark.parametrize("electrons", [2500.0, 10000.0])
def test_noise_level_matches_the_sensor_model(electrons):
    scene = DEFAULT_SCENE.replace(electrons_at_full_scale=electrons)
    noisy = render_frame(0.3, seed=9, scene=scene).image
    clean = render_frame(0.3, seed=9, scene=scene.replace(sensor_noise=False)).image
    region = (100, 400, 100, 800)
    y0, y1, x0, x1 = region
    diff = noisy[y0:y1, x0:x1, 1].astype(float) - clean[y0:y1, x0:x1, 1]
    assert abs(diff.mean()) < 0.05
    assert diff.std() == pytest.approx(_predicted_noise_grey(scene, region), rel=0.06)


def test_every_crop_row_is_noisy_by_default():
    # With flat background rows the method's adaptive filter degenerates (method spec §7).
    img = render_frame(0.5, seed=1).image
    grey = img[519:920, 249:650].astype(float) @ np.array([0.2989, 0.5870, 0.1140])
    background_cols = np.r_[0:40, 361:401]
    assert grey[:, background_cols].std(axis=1, ddof=1).min() > 1.0


def test_shot_noise_is_larger_on_paper_than_on_ink():
    img = render_frame(0.0, seed=3, scene=DEFAULT_SCENE.replace(trigger_jitter_px=0.0, psf="none")).image
    lin = _srgb_decode(img[..., 1])
    ink = lin[int(MY) - 20:int(MY) + 20, int(MX) - 20:int(MX) + 20]
    paper = lin[100:140, 100:140]
    # Poisson: relative noise falls as 1/sqrt(signal), absolute noise rises.
    assert ink.std() < paper.std()
    assert ink.std() / ink.mean() > paper.std() / paper.mean()


def test_lcd_and_rod_stay_out_of_the_analysis_crop():
    base = DEFAULT_SCENE.replace(lcd=False)
    plain = render_frame(0.5, seed=6, scene=base).image
    with_lcd = render_frame(0.5, seed=6, scene=base.replace(lcd=True)).image
    with_rod = render_frame(0.5, seed=6, scene=base.replace(rod=True)).image
    crop = (slice(519, 920), slice(249, 650))
    assert np.array_equal(plain[crop], with_lcd[crop])
    assert not np.array_equal(plain[1100:1300], with_lcd[1100:1300])
    # The rod starts below the dot: the crop above the dot's bottom edge is untouched ...
    assert np.array_equal(plain[519:800, 249:650], with_rod[519:800, 249:650])
    # ... and it darkens the column under the dot further down.
    assert with_rod[1000:1040, 440:458].mean() < plain[1000:1040, 440:458].mean() - 60


def test_jpeg_round_trip():
    f = render_frame(0.8, seed=1)
    data = encode_jpeg(f.image, 92)
    assert data[:2] == b"\xff\xd8"
    back = cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert back.shape == (1600, 900, 3)
    assert np.abs(back.astype(int) - f.image).mean() < 2.0
    assert len(encode_jpeg(f.image, 40)) < len(data) < len(encode_jpeg(f.image, 100))


@pytest.mark.parametrize("bad", [np.zeros((10, 10, 3), np.float32), np.zeros((10, 10, 4), np.uint8)])
def test_encode_jpeg_rejects_bad_images(bad):
    with pytest.raises(ValueError, match="uint8"):
        encode_jpeg(bad)


@pytest.mark.parametrize("quality", [0, 101, 92.5, True])
def test_encode_jpeg_rejects_bad_quality(quality):
    with pytest.raises(ValueError, match="quality"):
        encode_jpeg(np.zeros((8, 8, 3), np.uint8), quality)


@pytest.mark.parametrize("velocity", [-0.1, float("nan"), float("inf"), "0.5", None])
def test_render_rejects_bad_velocity(velocity):
    with pytest.raises(ValueError, match="velocity"):
        render_frame(velocity)


def _linear_frame(scene, velocity=0.0, seed=0):
    img = render_frame(velocity, seed=seed, scene=scene).image
    return _srgb_decode(img)


def test_vignetting_and_tint_follow_their_parameters():
    flat = CLEAN.replace(marker_center_px=(449.0, 200.0))
    lin = _linear_frame(flat.replace(vignetting=0.2))
    # Gain 1 - k r^2 with r = 1 at the corners: the corner is 20 % darker than the centre.
    corner = lin[1590:1600, 890:900, 1].mean()
    centre = lin[795:805, 445:455, 1].mean()
    assert corner / centre == pytest.approx(0.8, abs=0.01)
    # White level: the paper at the centre reads white_level in linear green.
    assert centre == pytest.approx(flat.white_level, abs=0.004)
    tinted = _linear_frame(flat.replace(channel_gains_rgb=(1.0, 1.0, 0.8)))
    paper = np.array(flat.paper_reflectance_rgb)
    ratio = tinted[700:900, 300:600, 2].mean() / tinted[700:900, 300:600, 1].mean()
    assert ratio == pytest.approx(0.8 * paper[2] / paper[1], abs=0.005)


def test_rod_blur_grows_with_the_distance_from_the_axle():
    scene = CLEAN.replace(rod=True)
    f = render_frame(1.0, scene=scene)
    lin = _srgb_decode(f.image[..., 1])
    paper = lin[1000, 100]
    R = scene.rod_radius_px
    axle_y = MY + R
    ramps = {}
    # Rows where the sweep is shorter than ~1.3 rod widths, so the profile still reaches 75 %.
    for y in (1200, 1550):
        # Rod darkening across the row, normalised to 0 (paper) .. 1 (rod at rest).
        depth = (paper - lin[y]) / (paper * (1 - scene.rod_reflectance_rgb[1] / scene.paper_reflectance_rgb[1]))
        ramps[y] = _width(depth, 0.25) - _width(depth, 0.75)
        # The swept rod keeps its width at half depth ...
        assert _width(depth, 0.5) == pytest.approx(scene.rod_width_m * scene.px_per_m, abs=1.0)
    # ... and its edges smear by L * (distance to the axle) / R.
    for y, ramp in ramps.items():
        assert ramp == pytest.approx(f.blur_px * (axle_y - y) / R, abs=1.0)
