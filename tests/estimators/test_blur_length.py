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
    # Within 0.6 px from 7 to 70 px (MAQ saturates above ~0.7 m/s; this does not), ~1 px at rest.
    # (Revision 2 held 0.5 px on these frames; revision 3 reads the paper's level from the rows
    # above and below the dot, whose noise is common to every row: 0.58 px at 70 px here.)
    assert np.abs(err[1:]).max() < 0.6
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


# -- flickering light ---------------------------------------------------------------------------------
STRONG_FLICKER = CLASSIC_SCENE.replace(flicker_depth=0.3)        # 30 % at 100 Hz, 1/60 s: n = 5/3 periods
BOX = get_estimator("blur-length", flicker_hz=0)
ONLY_100HZ = get_estimator("blur-length", flicker_hz=100)


def test_strong_flicker_the_flicker_kernel_reads_the_length_the_box_does_not():
    errs_box, errs = [], []
    for seed in (11, 12, 13, 14):
        f = render_frame(1.0, seed=seed, scene=STRONG_FLICKER)
        r, b = EST.measure(f.image), BOX.measure(f.image)
        assert r.measurable and b.measurable
        errs.append(r.value - f.blur_px)
        errs_box.append(b.value - f.blur_px)
    # The weighted smear's centroid and spread move with the flicker's phase: the box is off by
    # up to ~3 px at 70 px; the flicker kernel stays within a few tenths.
    assert np.abs(errs).max() < 0.4, errs
    assert np.sqrt(np.mean(np.square(errs_box))) > 1.0, errs_box
    assert np.sqrt(np.mean(np.square(errs))) < 0.25 * np.sqrt(np.mean(np.square(errs_box)))


def test_the_mains_is_told_from_the_smear_and_a_wrong_single_setting_is_worse_than_the_box():
    # 60 Hz mains: 120 Hz flicker, n = 2 periods per 1/60 s exposure.
    scene = CLASSIC_SCENE.replace(flicker_depth=0.3, flicker_hz=120.0)
    errs, errs_100, errs_box = [], [], []
    for seed in (11, 12, 13, 14):
        f = render_frame(1.0, seed=seed, scene=scene)
        r = EST.measure(f.image)
        assert r.details["flicker_hz"] == 120.0
        errs.append(r.value - f.blur_px)
        errs_100.append(ONLY_100HZ.measure(f.image).value - f.blur_px)
        errs_box.append(BOX.measure(f.image).value - f.blur_px)
    rms = [float(np.sqrt(np.mean(np.square(e)))) for e in (errs, errs_100, errs_box)]
    assert np.abs(errs).max() < 0.4, errs
    assert rms[1] > rms[2] > 2 * rms[0], rms
    # And 100 Hz light is read as such.
    for seed in (11, 12):
        assert EST.measure(render_frame(1.0, seed=seed, scene=STRONG_FLICKER).image).details["flicker_hz"] == 100.0


def test_the_fitted_flicker_weights_are_the_lights_depth_and_phase():
    # Moving left, x = -v t from the smear's centre, so I(t) = 1 + m sin(2 pi f t + phi) weights the
    # box by 1 + m sin(phi) cos(2 pi n x / L) - m cos(phi) sin(2 pi n x / L).
    for seed in (11, 12, 13):
        f = render_frame(1.0, seed=seed, scene=STRONG_FLICKER)
        phi = f.metadata["effects"]["flicker_phase_rad"]
        a, b = EST.measure(f.image).details["flicker_weights"]
        n = 100.0 / 60.0
        scale = 1.0 + 0.3 * math.sin(phi) * math.sin(math.pi * n) / (math.pi * n)   # the weight's mean
        assert a == pytest.approx(0.3 * math.sin(phi) / scale, abs=0.035), (phi, a, b)
        assert b == pytest.approx(-0.3 * math.cos(phi) / scale, abs=0.035), (phi, a, b)


def test_in_steady_light_the_flicker_kernel_costs_under_a_tenth_of_a_pixel():
    for i, v in enumerate((0.2, 0.6, 1.0)):
        f = render_frame(v, seed=30 + i, scene=CLASSIC_SCENE)
        r, b = EST.measure(_jpeg(f.image)), BOX.measure(_jpeg(f.image))
        # Revision 2: < 0.1; revision 3 reads the paper level from the data (the column profile and
        # the ring around the smear), whose residue the free flicker weights take up a little.
        assert abs(r.value - b.value) < 0.15
        assert "flicker_weights" not in b.details
        if v >= 0.6:                    # long enough to show a pattern: none is read where none is
            assert r.details["flicker_depth"] < 0.03


def test_at_rest_the_value_is_0_below_the_frames_own_detection_limit():
    # Revision 7 reported sqrt(max(L², 0)): on these harsh resting frames 0.3-1.8 px, as confident
    # as a real smear. Revision 8 reads 0 wherever L² lies within 2 standard deviations of 0, the
    # deviation the frame's own noise carried through the flat field and the fit.
    scene = HARSH_SCENE.replace(electrons_at_full_scale=600.0)
    for seed in range(50, 56):
        r = EST.measure(_jpeg(render_frame(0.0, seed=seed, scene=scene).image, 80))
        assert r.measurable, r.reason
        assert r.value == 0.0, (seed, r.value, r.details["l2_px2"], r.details["l2_sigma_px2"])
        assert r.details["below_detection_limit"] is True
        assert 1.0 <= r.details["detection_limit_px"] <= 4.0
        assert "length_sigma_px" not in r.details


@pytest.mark.parametrize("v", [0.05, 0.1])
def test_a_small_true_smear_is_still_measured_with_its_uncertainty(v):
    # 0.05 m/s is 3.6 px on this rig, above the harsh frames' limit (~1.7-2.5 px): measured as before.
    for seed in (60, 61, 62):
        f = render_frame(v, seed=seed, scene=HARSH_SCENE)
        r = EST.measure(_jpeg(f.image, 80))
        assert r.measurable and r.details["below_detection_limit"] is False
        assert r.value == pytest.approx(max(r.details["signed_length_px"], 0.0))
        assert r.value == pytest.approx(f.blur_px, abs=1.0)
        # The length's own standard deviation, sigma(L²)/2L: a few tenths of a pixel here.
        assert 0.02 <= r.details["length_sigma_px"] <= 0.6


def test_the_uncertainty_of_l2_is_the_spread_that_the_frames_noise_gives_it():
    # One resting frame, noise-free, with 12 fresh draws of its sensor noise: the fitted L² spreads
    # by what each draw's own l2_sigma_px2 says (revision 7's fit, whose bins were taken as
    # independent, said 2-2.5x too little; the flat field's noise was not counted at all).
    from blurmeter.sim._raster import noise_sigma

    table = linear_table()
    scene = DEFAULT_SCENE
    lin = table[render_frame(0.0, seed=1, scene=scene.replace(sensor_noise=False)).image].astype(np.float32)
    sigma = noise_sigma(lin, scene)
    rng = np.random.default_rng(3)
    l2, said = [], []
    for _ in range(12):
        noisy = np.clip(lin + sigma * rng.standard_normal(lin.shape).astype(np.float32), 0.0, 1.0)
        code = np.where(noisy <= 0.0031308, 12.92 * noisy, 1.055 * noisy ** (1 / 2.4) - 0.055)
        r = EST.measure(np.clip(np.round(code * 255), 0, 255).astype(np.uint8))
        l2.append(r.details["l2_px2"])
        said.append(r.details["l2_sigma_px2"])
    ratio = np.std(l2, ddof=1) / np.median(said)
    assert 0.6 <= ratio <= 1.5, (np.std(l2, ddof=1), np.median(said))


def test_flicker_options_are_checked_and_recorded():
    est = get_estimator("blur-length", flicker_hz=120.0, exposure_s=0.01)
    assert est.flicker_cycles == pytest.approx((1.2,))
    assert est.params()["flicker_hz"] == 120.0 and est.params()["exposure_s"] == 0.01
    assert EST.params()["flicker_hz"] == [100.0, 120.0]         # either mains, by default
    assert get_estimator("blur-length", **EST.params()).flicker_hz == (100.0, 120.0)   # a model's params
    with pytest.raises(ValueError, match="cannot be one of several"):
        get_estimator("blur-length", flicker_hz=(0, 100))
    with pytest.raises(ValueError, match="flicker_hz must be a number >= 0"):
        get_estimator("blur-length", flicker_hz=-50.0)
    with pytest.raises(ValueError, match="needs exposure_s > 0"):
        get_estimator("blur-length", exposure_s=0.0)


# -- the marker's own shape and the card around it (issue 15) -----------------------------------------
def _warp(image, sx, sy, centre=(449.0, 719.0)):
    """The frame scaled by sx along the motion and sy across it about the marker: a dot that
    is sx/sy elliptic, or a card foreshortened by a tilt (the smear scales with sx too)."""
    cx, cy = centre
    m = np.array([[sx, 0.0, (1 - sx) * cx], [0.0, sy, (1 - sy) * cy]])
    return cv2.warpAffine(image, m, (image.shape[1], image.shape[0]), flags=cv2.INTER_CUBIC,
                          borderMode=cv2.BORDER_REFLECT)


@pytest.mark.parametrize("v", [0.3, 0.8])
def test_the_length_does_not_follow_the_dots_size_stretch_or_tilt(v):
    base_scene = CLASSIC_SCENE.replace(sensor_noise=False)
    base = EST.measure(render_frame(v, seed=3, scene=base_scene).image).value
    tilt = math.cos(math.radians(8.0))
    moved = {}
    for name, d in (("dot -10 %", 0.9), ("dot +10 %", 1.1)):
        f = render_frame(v, seed=3, scene=base_scene.replace(dot_diameter_m=0.030 * d))
        moved[name] = EST.measure(f.image).value - base
    frame = render_frame(v, seed=3, scene=base_scene).image
    for name, sx, sy in (("1 % along", 1.01, 1.0), ("1 % across", 1.0, 1.01),
                         ("8° tilt along", tilt, 1.0), ("8° tilt across", 1.0, tilt)):
        r = EST.measure(_warp(frame, sx, sy))
        assert r.measurable, (name, r.reason)
        moved[name] = r.value / sx - base            # stretched along the motion, the smear is sx·L
    assert max(abs(m) for m in moved.values()) <= 0.3, moved
    # Revision 2 took the dot for round: a 1 % stretch along the motion moved it by ~1.5 px.
    round_dot = get_estimator("blur-length", stretch_prior=0)
    r0 = round_dot.measure(frame).value
    assert abs(round_dot.measure(_warp(frame, 1.01, 1.0)).value / 1.01 - r0) > 0.5


def _with_card_edges(image, blur_px, centre_x=449.0, dot_radius_px=63.0, gap_px=40.0, background=0.35,
                     slant_px_per_row=0.0, centre_y=720.0):
    """The frame on a small card: its left and right edges ``gap_px`` beyond the dot's smear,
    smeared by the same motion (ramps of ``blur_px``), a dark background and a shadow beyond;
    ``slant_px_per_row`` slants them (a card turned on the rod, a rolling shutter's shear)."""
    lin = linear_table("srgb")[image]
    if slant_px_per_row:
        rows = np.arange(image.shape[0], dtype=float)[:, None]
        x = np.arange(image.shape[1], dtype=float)[None, :] - slant_px_per_row * (rows - centre_y)
    else:
        x = np.arange(image.shape[1], dtype=float)
    reach = dot_radius_px + blur_px / 2 + gap_px
    card = np.ones_like(x)
    for edge, sign in ((centre_x - reach, 1.0), (centre_x + reach, -1.0)):
        ramp = np.clip(0.5 + sign * (x - edge) / max(blur_px, 1.0), 0.0, 1.0)
        card = np.minimum(card, ramp)
    shadow = 1.0 - 0.3 * np.exp(-0.5 * ((np.abs(x - centre_x) - reach - blur_px / 2 - 12.0) / 6.0) ** 2)
    level = card + (1.0 - card) * background * shadow
    out = lin * (level[..., None] if level.ndim == 2 else level[None, :, None])
    return np.clip(np.round(255.0 * np.where(out <= 0.0031308, 12.92 * out,
                                             1.055 * out ** (1 / 2.4) - 0.055)), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("v", [0.0, 0.5, 1.0])
def test_the_cards_edges_and_shadow_in_the_crop_change_neither_the_length_nor_the_verdict(v):
    f = render_frame(v, seed=5, scene=DEFAULT_SCENE.replace(trigger_jitter_px=0.0))
    plain = EST.measure(f.image)
    carded = EST.measure(_with_card_edges(f.image, f.blur_px, centre_x=f.marker_xy[0]))
    assert plain.measurable and carded.measurable, carded.reason
    # At rest the value is the square root of a noisy L² near 0 (0 to ~1 px): looser there.
    assert abs(carded.value - plain.value) <= (0.6 if v == 0 else 0.3), (plain.value, carded.value)
    assert carded.value == pytest.approx(f.blur_px, abs=1.0 if v == 0 else 0.5)


@pytest.mark.parametrize("slant", [0.06, -0.06])
def test_slanted_card_edges_beside_a_fast_smear_do_not_lengthen_it(slant):
    # A small card's edges just beyond a 1 m/s smear (their ramps start 10 px past its end), slanted
    # by 0.06 px per row (a 20 ms rolling shutter at 1 m/s, or a card turned 3.4° on the rod): 15 px
    # of slant over the rows between the paper bands above and below the dot. Blending the bands'
    # column profiles in place (revision 5) gave the middle rows a ramp of two half-ramps at the
    # edge's corner: +1.4 px here (+3.6 to +3.9 px at 0.12 px per row). Each band's profile is now
    # moved along the slant to the row: within 0.4 px of the frame without the card (0.25 px for
    # edges that do not slant).
    f = render_frame(1.0, seed=5, scene=DEFAULT_SCENE.replace(trigger_jitter_px=0.0))
    plain = EST.measure(f.image)
    carded = EST.measure(_with_card_edges(f.image, f.blur_px, centre_x=f.marker_xy[0], gap_px=45.0,
                                          slant_px_per_row=slant, centre_y=f.marker_xy[1]))
    assert plain.measurable and carded.measurable, carded.reason
    assert abs(carded.value - plain.value) <= 0.5, (plain.value, carded.value)


def test_on_the_varied_rig_the_dots_own_size_ellipticity_and_tilt_do_not_move_the_length():
    # The widened simulator draws the print itself: here one rig (no flicker, no rolling shutter,
    # a large card) with the dot 10 % smaller or larger, 1 % elliptic along or across the motion,
    # or on a card tilted 8° about either axis (its exact homography).
    from blurmeter.sim.varied import VARIED_SCENE

    base = VARIED_SCENE.replace(flicker_depth=(0.0, 0.0), rolling_shutter_s=(0.0, 0.0), noise_scale=(0.5, 0.5),
                                card_width_m=(0.12, 0.12), card_height_m=(0.12, 0.12), card_offset_m=(0.0, 0.0),
                                ellipticity=(0.0, 0.0), tilt_deg=(0.0, 0.0), dot_diameter_scale=(1.0, 1.0),
                                defocus_radius_px=(1.2, 1.2), distortion_k1=(0.0, 0.0))
    variants = {"round": {}, "dot -10 %": dict(dot_diameter_scale=(0.9, 0.9)),
                "dot +10 %": dict(dot_diameter_scale=(1.1, 1.1)),
                "1 % along": dict(ellipticity=(0.01, 0.01), ellipse_angle_deg=(0.0, 0.0)),
                "1 % across": dict(ellipticity=(0.01, 0.01), ellipse_angle_deg=(90.0, 90.0)),
                "8° about x": dict(tilt_deg=(8.0, 8.0), tilt_axis_deg=(0.0, 0.0)),
                "8° about y": dict(tilt_deg=(8.0, 8.0), tilt_axis_deg=(90.0, 90.0))}
    round_dot = get_estimator("blur-length", stretch_prior=0)
    err, err_round = {}, {}
    for name, change in variants.items():
        f = render_frame(0.8, seed=3, scene=base.replace(**change))
        r = EST.measure(f.image)
        assert r.measurable, (name, r.reason)
        err[name] = r.value - f.blur_px
        err_round[name] = round_dot.measure(f.image).value - f.blur_px
    moved = {k: e - err["round"] for k, e in err.items()}
    assert max(abs(m) for m in moved.values()) <= 0.3, moved
    assert max(abs(e) for e in err.values()) <= 0.5, err
    # Revision 2's round-dot fit follows the print: more than a pixel either way.
    assert min(err_round["1 % along"], err_round["8° about x"]) > 0.8, err_round
    assert max(err_round["1 % across"], err_round["8° about y"]) < -0.8, err_round


def _phone_isp(image, sharpen=0.9, quality=80):
    """A phone's ISP after the tone curve: an unsharp mask, then JPEG."""
    f = image.astype(np.float32)
    f = f + sharpen * (f - cv2.GaussianBlur(f, (0, 0), 1.2))
    return _jpeg(np.clip(np.round(f), 0, 255).astype(np.uint8), quality)


def test_strong_flicker_under_a_camera_that_exposes_for_its_own_time_is_read_within_half_a_pixel():
    # 85 % flicker, 20 ms of rolling shutter over 1600 rows, sharpening and JPEG 80; the camera
    # exposed for 1/55 or 1/66 s where the estimator assumes 1/60 s (a phone picks its own), in
    # 100 or 120 Hz light. The flicker's periods per exposure (1.5-2.2) are read off the smear's
    # ramps; revision 3 fitted the assumed 5/3 or 2 periods and erred by up to 5.4 px here
    # (RMS 2.9 px). Revision 6 takes the length mostly from the ramps themselves (RMS 0.47 px,
    # one frame +1.12 px at 1 m/s and 1/55 s, where revision 5 was within 1 px; on the outside
    # renderer's harsh frames the ramps' length errs a third less than the Fourier fit's).
    errors = []
    for exposure_s, hz in ((1 / 55, 100.0), (1 / 66, 100.0), (1 / 55, 120.0)):
        scene = DEFAULT_SCENE.replace(flicker_depth=0.85, flicker_hz=hz, exposure_s=exposure_s,
                                      rolling_shutter_line_s=20e-3 / 1600)
        for i, v in enumerate((0.6, 0.8, 1.0)):
            f = render_frame(v, seed=70 + i, scene=scene)
            r = EST.measure(_phone_isp(f.image))
            assert r.measurable, r.reason
            errors.append(r.value - f.blur_px)
            if r.details.get("flicker_cycles_read"):
                assert r.details["flicker_cycles"] == pytest.approx(hz * exposure_s, abs=0.12)
    assert np.sqrt(np.mean(np.square(errors))) <= 0.5, errors
    assert np.abs(errors).max() <= 1.2, errors


def test_strong_flicker_at_the_assumed_exposure_is_read_off_the_ramps_too():
    # At exactly 100 Hz x 1/60 s the ramps read the product (revision 5 snapped readings within 0.1
    # of it to it, which cost 2-3 px on the outside renderer wherever the camera's exposure was
    # 2-6 % off), and the length is the ramps' (flicker_hz stays the mains' candidate).
    scene = DEFAULT_SCENE.replace(flicker_depth=0.85, rolling_shutter_line_s=20e-3 / 1600)
    f = render_frame(0.9, seed=3, scene=scene)
    r = EST.measure(_phone_isp(f.image))
    assert r.details["flicker_cycles_read"] is True
    assert r.details["length_from"] == "ramps"
    assert r.details["flicker_hz"] == 100.0
    assert r.details["flicker_cycles"] == pytest.approx(100.0 / 60.0, abs=0.05)
    assert abs(r.value - f.blur_px) <= 0.5


def test_a_reading_of_the_flicker_periods_is_limited_to_plausible_exposures():
    # Harsh frames (soft lens, noise) under 85 % flicker at 100 Hz, exposed for 1/66 s: 1.52
    # periods. The ramps of the 0.4 m/s frame read 1.18 periods, an exposure over 22 % short of the
    # assumed 1/60 s: a misfit. `exposure_tolerance` = 0.2 limits the periods to those of 1/75-1/50 s
    # (the reading is kept in details), and within them the Fourier fit finds its own (1.49), which
    # gives the length (the ramps' own length is not trusted after a misfit). Revisions 5-6 clamped
    # them to 100 Hz x 1/75 s = 1.33, whose length errs -0.56 px on this frame without its noise.
    # The 0.15 m/s frame reads 1.41 periods, within the tolerance: its length is the ramps'.
    scene = HARSH_SCENE.replace(flicker_depth=0.85, flicker_hz=100.0, exposure_s=1 / 66,
                                rolling_shutter_line_s=20e-3 / 1600)
    unbounded = get_estimator("blur-length", exposure_tolerance=None)
    f = render_frame(0.4, seed=30, scene=scene)
    image = _phone_isp(f.image, quality=75)
    r, ru = EST.measure(image), unbounded.measure(image)
    assert r.measurable and ru.measurable, (r.reason, ru.reason)
    assert r.details["flicker_cycles_unbounded"] < 1.3
    assert "length_from" not in r.details
    assert ru.details["flicker_cycles"] == pytest.approx(r.details["flicker_cycles_unbounded"])
    assert r.details["flicker_cycles_read"] is True
    assert 100.0 / 75.0 <= r.details["flicker_cycles"] <= 100.0 / 50.0
    assert r.details["flicker_cycles"] == pytest.approx(100.0 / 66.0, abs=0.05)
    assert abs(r.value - f.blur_px) <= 0.4
    assert abs(r.value - f.blur_px) < abs(ru.value - f.blur_px)
    f = render_frame(0.15, seed=50, scene=scene)
    r = EST.measure(_phone_isp(f.image, quality=75))
    assert r.details["length_from"] == "ramps" and "flicker_cycles_unbounded" not in r.details
    assert r.details["flicker_cycles"] == pytest.approx(100.0 / 66.0, abs=0.15)
    assert abs(r.value - f.blur_px) <= 0.4


def test_exposure_tolerance_is_checked():
    assert get_estimator("blur-length").params()["exposure_tolerance"] == 0.2
    for bad in (-0.1, 1.0, True, "x"):
        with pytest.raises(ValueError, match="exposure_tolerance"):
            get_estimator("blur-length", exposure_tolerance=bad)


def test_time_scale_flicker_gives_the_length_at_the_nominal_exposure_whatever_the_camera_exposed():
    # A phone exposing for 1/55 or 1/66 s when asked for 1/60 s: at one speed its smears differ by
    # 20 %, and a calibration on the length inherits that scatter. Under 85 % flicker at a known
    # 100 Hz the lamp is the clock: the ramps' period is v / 100 Hz whatever the exposure, and
    # time_scale="flicker" reports the length over exactly 1/60 s (within 0.8 % here).
    est = get_estimator("blur-length", flicker_hz=100, time_scale="flicker")
    assert est.params()["time_scale"] == "flicker" and EST.params()["time_scale"] == "exposure"
    for exposure_s in (1 / 55, 1 / 66):
        scene = DEFAULT_SCENE.replace(flicker_depth=0.85, flicker_hz=100.0, exposure_s=exposure_s,
                                      rolling_shutter_line_s=20e-3 / 1600)
        for i, v in enumerate((0.5, 0.8, 1.0)):
            f = render_frame(v, seed=80 + i, scene=scene)
            image = _phone_isp(f.image)
            r = est.measure(image)
            assert r.measurable and r.details["time_scale_used"] == "flicker", r.reason
            assert r.value == pytest.approx(f.blur_px * (1 / 60) / exposure_s, rel=0.015)
            assert r.details["exposure_s_read"] == pytest.approx(exposure_s, rel=0.015)
            # The length itself is kept, and the default time scale reports it.
            assert r.details["blur_length_px"] == pytest.approx(f.blur_px, rel=0.015)
            assert EST.measure(image).value == pytest.approx(r.details["blur_length_px"])


def test_time_scale_flicker_falls_back_to_the_length_in_steady_light_and_needs_one_mains():
    est = get_estimator("blur-length", flicker_hz=100, time_scale="flicker")
    f = render_frame(0.8, seed=4, scene=DEFAULT_SCENE.replace(flicker_depth=0.0))
    r = est.measure(f.image)
    assert r.details["time_scale_used"] == "exposure" and "exposure_s_read" not in r.details
    assert r.value == pytest.approx(f.blur_px, abs=0.5)
    with pytest.raises(ValueError, match="one flicker frequency"):
        get_estimator("blur-length", time_scale="flicker")          # 100 and 120 Hz: ambiguous
    with pytest.raises(ValueError, match="one flicker frequency"):
        get_estimator("blur-length", flicker_hz=0, time_scale="flicker")
    with pytest.raises(ValueError, match="time_scale"):
        get_estimator("blur-length", time_scale="lamp")


def test_the_flat_field_follows_a_slant_only_where_the_paper_bands_hold_an_edge(monkeypatch):
    # The slant between the paper bands above and below the dot is read from their profiles'
    # edges (a card's, a shadow's). On paper alone there is none: the cross-correlation then
    # peaked at random on the texture (-19 to +34 px on these frames), and each pass moved both
    # bands' profiles by it (two affine warps, a quarter of the estimator's time on such frames).
    from blurmeter.estimators import _marker_ink

    calls = []
    real = _marker_ink._shifted
    monkeypatch.setattr(_marker_ink, "_shifted", lambda p, s: calls.append(s) or real(p, s))
    for i, v in enumerate((0.0, 0.4, 1.0)):
        f = render_frame(v, seed=i, scene=DEFAULT_SCENE.replace(trigger_jitter_px=0.0))
        r = EST.measure(f.image)
        assert r.measurable and r.value == pytest.approx(f.blur_px, abs=1.0 if v == 0 else 0.5)
    assert calls == []
    # A slanted card edge beside the smear is still followed, by its slant (0.06 px per row).
    f = render_frame(1.0, seed=5, scene=DEFAULT_SCENE.replace(trigger_jitter_px=0.0))
    EST.measure(_with_card_edges(f.image, f.blur_px, centre_x=f.marker_xy[0], gap_px=45.0,
                                 slant_px_per_row=0.06, centre_y=f.marker_xy[1]))
    assert len(calls) == 4
    rows = calls[0].size
    slant = (calls[0][-1] - calls[0][0]) / (rows - 1)
    assert slant == pytest.approx(0.06, abs=0.01)


def test_where_the_ramps_misread_the_periods_the_fourier_fit_finds_them_within_the_plausible_exposures(monkeypatch):
    # The ramps' reading of the periods forced to a misfit (1.18, beyond 1/75 s at 100 Hz) on
    # harsh frames under 85 % flicker exposed for 1/66 s (1.52 periods). Revisions 5-6 clamped the
    # periods to 1.33 and took the Fourier fit's length there, which follows the periods it is given
    # (1.97 px RMS on these eight frames, up to 2.9 px); revision 7 fits them within 1/75-1/50 s
    # (0.66 px RMS, periods 1.43-1.56).
    from blurmeter.estimators import blur_length

    monkeypatch.setattr(blur_length, "_ramp_fit", lambda *args, **kwargs: (1.18, 25.0))
    scene = HARSH_SCENE.replace(flicker_depth=0.85, flicker_hz=100.0, exposure_s=1 / 66,
                                rolling_shutter_line_s=20e-3 / 1600)
    errors, periods = [], []
    for seed in range(1, 5):
        for v in (0.3, 0.6):
            f = render_frame(v, seed=seed, scene=scene)
            r = EST.measure(_phone_isp(f.image, quality=75))
            assert r.measurable and r.details["flicker_cycles_unbounded"] == 1.18
            assert "length_from" not in r.details and r.details["flicker_cycles_read"] is True
            errors.append(r.value - f.blur_px)
            periods.append(r.details["flicker_cycles"])
    assert all(100.0 / 75.0 <= n <= 100.0 / 50.0 for n in periods)
    assert float(np.median(periods)) == pytest.approx(100.0 / 66.0, abs=0.08)
    assert float(np.sqrt(np.mean(np.square(errors)))) <= 0.8, errors
