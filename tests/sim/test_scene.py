import pytest

from blurmeter.sim import DEFAULT_SCENE, SceneConfig


def test_default_camera_scale_matches_documented_numbers():
    # docs/simulation.md promises these; the analysis tests and the demo depend on them.
    s = DEFAULT_SCENE
    assert s.px_per_m == pytest.approx(4200.0)
    assert s.dot_diameter_px == pytest.approx(126.0)
    assert 120 <= s.dot_diameter_px <= 130
    assert s.blur_px(1.0) == pytest.approx(70.0)
    assert 60 <= s.blur_px(1.0) <= 75
    assert s.rod_radius_m == 0.5 and s.camera_distance_m == 1.0
    assert s.exposure_s == pytest.approx(1 / 60)
    assert (s.frame_width_px, s.frame_height_px) == (900, 1600)


def test_scale_follows_the_pinhole_model():
    s = SceneConfig(camera_distance_m=2.0, focal_length_m=6e-3, pixel_pitch_m=1.5e-6)
    assert s.px_per_m == pytest.approx(6e-3 / (1.5e-6 * 2.0))
    assert s.blur_px(0.5) == pytest.approx(0.5 * (1 / 60) * s.px_per_m)


@pytest.mark.parametrize("changes, fragment", [
    ({"exposure_s": 0.0}, "exposure_s"),
    ({"exposure_s": -1 / 60}, "exposure_s"),
    ({"shutter_ramp_s": 0.05}, "shutter_ramp_s"),
    ({"direction": "up"}, "direction"),
    ({"psf": "box"}, "psf"),
    ({"marker_center_px": (950.0, 10.0)}, "outside"),
    ({"ink_reflectance_rgb": (0.1, 0.1)}, "ink_reflectance_rgb"),
    ({"paper_reflectance_rgb": (1.2, 0.8, 0.8)}, "paper_reflectance_rgb"),
    ({"subrows": 0}, "subrows"),
    ({"vignetting": 1.0}, "vignetting"),
    ({"trigger_jitter_px": float("nan")}, "trigger_jitter_px"),
])
def test_bad_parameters_are_rejected_with_their_name(changes, fragment):
    with pytest.raises(ValueError, match=fragment):
        SceneConfig(**changes)


def test_replace_validates_and_rejects_unknown_names():
    s = DEFAULT_SCENE.replace(dot_diameter_m=0.02)
    assert s.dot_diameter_px == pytest.approx(84.0)
    with pytest.raises(ValueError, match="unknown SceneConfig parameter"):
        DEFAULT_SCENE.replace(dot_size=3)


def test_scene_is_hashable_and_lists_become_tuples():
    a = SceneConfig(channel_gains_rgb=[1.0, 1.0, 0.9])
    b = SceneConfig(channel_gains_rgb=(1.0, 1.0, 0.9))
    assert a == b and hash(a) == hash(b)
    assert a.to_dict()["channel_gains_rgb"] == [1.0, 1.0, 0.9]
