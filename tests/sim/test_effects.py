"""The per-frame camera and light effects: flicker, rolling shutter, exposure level, focus error."""

import math

import numpy as np
import pytest

from blurmeter.sim import render_frame
from blurmeter.sim import render as render_mod
from blurmeter.sim.scene import CLASSIC_SCENE, DEFAULT_SCENE, FRAME_EFFECTS, HARSH_SCENE

# Linear tone curve, no noise, flat light: pixel values are proportional to the light collected.
FLAT = DEFAULT_SCENE.replace(sensor_noise=False, tone_curve="linear", vignetting=0.0, lcd=False,
                             illumination_tilt=(0.0, 0.0), illumination_hotspot=0.0, psf="none",
                             trigger_jitter_px=0.0, speed_tolerance_mps=0.0).without_effects()


def test_effects_are_on_by_default_and_switch_off_one_by_one():
    assert all(DEFAULT_SCENE.frame_effects[name] > 0 for name in FRAME_EFFECTS)
    assert all(v == 0 for v in CLASSIC_SCENE.frame_effects.values())
    one = DEFAULT_SCENE.without_effects("flicker_depth")
    assert one.flicker_depth == 0 and one.rolling_shutter_line_s == DEFAULT_SCENE.rolling_shutter_line_s
    with pytest.raises(ValueError, match="unknown frame effect"):
        DEFAULT_SCENE.without_effects("wobble")
    with pytest.raises(ValueError, match="flicker_depth"):
        DEFAULT_SCENE.replace(flicker_depth=1.5)


def test_effects_keep_the_other_random_draws():
    # The effects have a random stream of their own: speed and trigger jitter do not move.
    for seed in (1, 2, 3):
        a, b = render_frame(0.5, seed=seed), render_frame(0.5, seed=seed, scene=CLASSIC_SCENE)
        assert a.velocity_mps == b.velocity_mps and a.marker_xy == b.marker_xy
        assert not np.array_equal(a.image, b.image)
    c = render_frame(0.5, seed=1)
    assert np.array_equal(c.image, render_frame(0.5, seed=1).image)
    assert c.metadata["effects"] != render_frame(0.5, seed=2).metadata["effects"]


def test_exposure_gain_scales_the_whole_frame():
    scene = FLAT.replace(exposure_gain_jitter=0.2)
    f = render_frame(0.3, seed=5, scene=scene)
    gain = f.metadata["effects"]["exposure_gain"]
    assert 0.8 <= gain <= 1.2 and abs(gain - 1) > 0.01
    ref = render_frame(0.3, seed=5, scene=FLAT).image.astype(float)
    paper = ref[100:300, 100:300, 1].mean()
    assert f.image[100:300, 100:300, 1].mean() == pytest.approx(paper * gain, abs=0.6)


def test_rolling_shutter_shears_the_smear_by_speed_times_line_time():
    line = 3e-5
    f = render_frame(1.0, scene=FLAT.replace(rolling_shutter_line_s=line))
    ink = 1.0 - f.image[..., 1].astype(float) / f.image[100, 100, 1]
    ys = np.arange(680, 760)
    xs = np.arange(ink.shape[1])
    cx = np.array([(ink[y] * xs).sum() / ink[y].sum() for y in ys])
    slope = np.polyfit(ys, cx, 1)[0]
    expected = -1.0 * DEFAULT_SCENE.px_per_m * line      # moving left, later rows further left
    assert slope == pytest.approx(expected, rel=0.03)
    still = render_frame(1.0, scene=FLAT)
    ink0 = 1.0 - still.image[..., 1].astype(float) / still.image[100, 100, 1]
    cx0 = np.array([(ink0[y] * xs).sum() / ink0[y].sum() for y in ys])
    assert abs(np.polyfit(ys, cx0, 1)[0]) < 0.002


def test_flicker_draws_bands_with_a_rolling_shutter_and_matches_the_row_gain():
    scene = FLAT.replace(flicker_depth=0.3, rolling_shutter_line_s=2e-5)
    f = render_frame(0.0, seed=7, scene=scene)
    fx = render_mod._draw_effects(scene, 7)
    gain = render_mod._row_gain(scene, fx)
    rows = f.image[:, 50:150, 1].astype(float).mean(axis=1)
    # Bands: the row level follows the predicted gain (1 - 2 % swing), to 8-bit rounding.
    assert gain.max() - gain.min() > 0.02
    ratio = rows[::40] / rows[0]
    assert np.allclose(ratio, gain[::40] / gain[0], atol=0.005)
    # With a global shutter every row sees the same light: no bands.
    flat = render_frame(0.0, seed=7, scene=scene.replace(rolling_shutter_line_s=0.0)).image[:, 50:150, 1]
    assert np.ptp(flat.astype(float).mean(axis=1)) < 0.6


def test_flicker_mean_factor_is_the_exact_time_average():
    scene = FLAT.replace(flicker_depth=0.5, flicker_hz=100.0)
    fx = render_mod._Effects(flicker_phase_rad=0.4)
    t0, t1 = np.array([-0.004]), np.array([0.003])
    t = np.linspace(t0[0], t1[0], 200001)
    brute = np.mean(1 + 0.5 * np.sin(2 * math.pi * 100 * t + 0.4))
    assert render_mod._flicker_factor(scene, fx, t0, t1)[0] == pytest.approx(brute, abs=1e-6)


def test_focus_error_stays_within_its_range():
    sizes = [render_mod._draw_effects(DEFAULT_SCENE, s).psf_size_px for s in range(50)]
    assert min(sizes) >= DEFAULT_SCENE.psf_sigma_px - DEFAULT_SCENE.defocus_jitter_px
    assert max(sizes) <= DEFAULT_SCENE.psf_sigma_px + DEFAULT_SCENE.defocus_jitter_px
    assert np.std(sizes) > 0.1
    harsh = render_frame(0.5, seed=3, scene=HARSH_SCENE)
    assert harsh.metadata["effects"]["psf_size_px"] != DEFAULT_SCENE.psf_sigma_px


def test_simulate_cli_switches_the_effects(tmp_path, capsys):
    import cv2

    from blurmeter.cli import main

    for effects, scene in (("off", CLASSIC_SCENE), ("default", DEFAULT_SCENE), ("harsh", HARSH_SCENE)):
        out = tmp_path / f"{effects}.png"
        assert main(["simulate", "frame", str(out), "--velocity", "0.4", "--seed", "5", "--effects", effects,
                     "--json"]) == 0
        expected = render_frame(0.4, seed=5, scene=scene).image
        assert np.array_equal(cv2.imread(str(out))[:, :, ::-1], expected), effects
    capsys.readouterr()
