"""The measurability check: a verdict and a reason per image (pipeline/measurability.py)."""

import math

import numpy as np
import pytest

from blurmeter.pipeline import MeasurabilityOptions, analyze, judge, marker_contrast
from blurmeter.pipeline.measurability import MarkerContrast, reference_span
from blurmeter.sim import render_frame


@pytest.fixture(scope="module")
def rig_frame():
    return render_frame(0.6, seed=5).image


def noise_frame(seed=0):
    return np.random.default_rng(seed).integers(0, 256, (1600, 900, 3), dtype=np.uint8)


def test_contrast_of_a_rig_frame_and_of_noise(rig_frame):
    rig = analyze(rig_frame).marker
    noise = analyze(noise_frame()).marker
    assert rig.ratio > 50 and rig.background > 200 and rig.dark < 80
    assert noise.ratio < 2
    # The ratio does not depend on the grey scale: the same grey frame at 16 bits gives the same ratio.
    grey = rig_frame[:, :, 1]
    assert analyze(grey.astype(np.uint16) * 257).marker.ratio == pytest.approx(analyze(grey).marker.ratio)


def test_hand_made_crop_contrast():
    rng = np.random.default_rng(1)
    grey = 200 + rng.normal(0, 2.0, (120, 120))
    grey[40:80, 40:80] = 20 + rng.normal(0, 2.0, (40, 40))
    c = marker_contrast(grey)
    assert c.background == pytest.approx(200, abs=1) and c.dark == pytest.approx(20, abs=2)
    assert c.noise == pytest.approx(2.0, rel=0.2)  # robust: the square's edges do not inflate it
    assert c.ratio == pytest.approx(180 / 2.0, rel=0.2)


def test_noise_frame_is_not_measurable_although_it_has_a_maq():
    result = analyze(noise_frame())
    assert math.isfinite(result.maq) and result.maq > 10  # the plausible wrong number
    verdict = judge(result.maq, result.valid["maq"], result.marker)
    assert not verdict.measurable and verdict.reason.startswith("no marker in the crop: contrast")


def test_crop_that_misses_the_marker_is_not_measurable(rig_frame):
    result = analyze(rig_frame, crop_center=(450, 300))  # 420 px above the marker
    assert math.isfinite(result.maq)
    verdict = judge(result.maq, result.valid["maq"], result.marker, span=(0.28, 0.32))
    assert not verdict.measurable and "no marker" in verdict.reason


def test_validity_outside_the_reference_band(rig_frame):
    result = analyze(rig_frame)
    good = judge(result.maq, result.valid["maq"], result.marker, span=(0.28, 0.32))
    assert good.measurable and good.reason == ""
    low = judge(20.0, 0.07, MarkerContrast(230, 50, 1, 180), span=(0.28, 0.32))
    assert not low.measurable and "MAQ validity 0.070 is below the reference 0.140-0.480" in low.reason
    high = judge(20.0, 0.49, MarkerContrast(230, 50, 1, 180), span=(0.28, 0.32))
    assert not high.measurable and "above" in high.reason
    off = MeasurabilityOptions(min_marker_contrast=0, valid_low=0, valid_high=math.inf)
    assert judge(20.0, 0.07, MarkerContrast(128, 100, 50, 0.5), span=(0.28, 0.32), options=off).measurable


def test_nan_maq_is_never_measurable_and_options_are_checked():
    assert judge(math.nan, 0.0, None) == judge(math.nan, 0.3, None)
    assert not judge(math.nan, 0.3, None).measurable
    with pytest.raises(ValueError, match="valid_high"):
        MeasurabilityOptions(valid_low=2, valid_high=1)
    assert reference_span([0.3, math.nan, 0.1, 0.5]) == (0.3, 0.3)


def test_validity_check_needs_a_well_populated_reference():
    contrast = MarkerContrast(230, 50, 1, 180)
    # paper-text keeps ~0.04 of the rows: one image at 0.005 vs a 0.041 median is counting noise.
    assert judge(8.0, 0.005, contrast, span=(0.041, 0.041)).measurable
    assert not judge(8.0, 0.005, contrast, span=(0.3, 0.3)).measurable
    strict = MeasurabilityOptions(min_reference_valid=0.0)
    assert not judge(8.0, 0.005, contrast, span=(0.041, 0.041), options=strict).measurable


def test_reason_from_the_ratio_alone_names_no_nan_levels():
    # batch and calibrate re-judge rows from results.csv, which stores only the ratio.
    verdict = judge(27.0, 0.04, MarkerContrast(math.nan, math.nan, math.nan, 0.8))
    assert not verdict.measurable
    assert verdict.reason == "no marker in the crop: contrast 0.8× the noise, below 10×"
    full = judge(27.0, 0.04, MarkerContrast(128.0, 86.0, 51.4, 0.8))
    assert "(background 128, darkest 86 grey levels)" in full.reason


def test_marker_offset_follows_a_shift_of_the_frame(rig_frame):
    from blurmeter.pipeline import marker_offset

    centred = analyze(rig_frame).marker_offset_px
    shifted = analyze(np.roll(rig_frame, -40, axis=1)).marker_offset_px
    assert abs(centred) < 15                               # the fixed crop holds it near the centre
    assert shifted - centred == pytest.approx(-40, abs=0.5)
    # With the auto crop the offset is measured after the crop: the registration leaves ~0.
    auto = analyze(np.roll(rig_frame, -40, axis=1), crop_center="auto")
    assert abs(auto.marker_offset_px) < 1.5
    # A crop of bare background: no marker, so no offset (never a number).
    assert math.isnan(marker_offset(np.full((50, 50), 200, np.uint8)))


def test_offset_outside_the_reference_is_not_measurable():
    contrast = MarkerContrast(230, 50, 1, 180)
    args = dict(span=(0.28, 0.32), offset_span=(-1.0, 13.8))
    assert judge(20.0, 0.3, contrast, offset=13.0, **args).measurable
    assert judge(20.0, 0.3, contrast, offset=-6.9, **args).measurable      # 5.9 px below: within 6
    far = judge(20.0, 0.3, contrast, offset=-28.0, **args)
    assert not far.measurable
    assert far.reason.startswith("marker offset -28.0 px is 27.0 px from where the calibration's "
                                 "images had it (-1.0 to 13.8 px), tolerance 6 px")
    wide = MeasurabilityOptions(max_marker_offset_px=30)
    assert judge(20.0, 0.3, contrast, offset=-28.0, options=wide, **args).measurable
    off = MeasurabilityOptions(max_marker_offset_px=math.inf)
    assert judge(20.0, 0.3, contrast, offset=500.0, options=off, **args).measurable
    # No reference (an old model) or no offset (marker not found): the check is skipped.
    assert judge(20.0, 0.3, contrast, offset=-28.0, span=(0.28, 0.32)).measurable
    assert judge(20.0, 0.3, contrast, offset=math.nan, **args).measurable
    with pytest.raises(ValueError, match="max_marker_offset_px"):
        MeasurabilityOptions(max_marker_offset_px=-1)


def _lit(frame, gain):
    """The frame under a brighter or dimmer light (exposure or flicker), clipped to 8 bits."""
    return np.clip(frame.astype(np.float32) * gain, 0, 255).astype(np.uint8)


def test_a_crop_of_the_lcd_instead_of_the_marker_is_not_measurable():
    """450 rows off, the crop holds the rig's LCD panel: its dark pixels pass the contrast
    check and often the validity band, and the MAQ (~1 px) once read as ~0.004 m/s."""
    span, escaped = (0.289, 0.317), 0
    for seed in range(1, 7):
        for gain in (0.8, 1.0, 1.2):
            result = analyze(np.roll(_lit(render_frame(0.5, seed=seed).image, gain), -450, axis=0))
            assert math.isfinite(result.maq) and math.isnan(result.marker_offset_px)
            # Without the marker-found check the verdict is what today's checks give.
            escaped += judge(result.maq, result.valid["maq"], result.marker, span=span).measurable
            verdict = judge(result.maq, result.valid["maq"], result.marker, span=span,
                            marker_found=False)
            assert not verdict.measurable
            assert verdict.reason.startswith("the marker finder finds no marker in the crop")
    assert escaped >= 6  # the hole is real: most rolled frames pass contrast and validity


@pytest.mark.parametrize("direction", ["left", "right"])
def test_the_finder_finds_the_marker_on_every_centred_frame(direction):
    """The check never costs a good frame: every speed 0-1 m/s, both directions, three lights."""
    import dataclasses

    from blurmeter.pipeline import resolve_options
    from blurmeter.sim.scene import DEFAULT_SCENE

    scene = dataclasses.replace(DEFAULT_SCENE, direction=direction)
    options = dataclasses.replace(resolve_options("reference"), crop_motion=direction)
    for v in np.round(np.arange(11) * 0.1, 1):
        for seed, gain in ((0, 0.8), (1, 1.0), (2, 1.2)):
            result = analyze(_lit(render_frame(v, seed=seed, scene=scene).image, gain), options=options)
            assert math.isfinite(result.marker_offset_px), (v, seed, gain)
            assert judge(result.maq, result.valid["maq"], result.marker,
                         marker_found=True).measurable, (v, seed, gain)


def test_marker_found_check_options():
    contrast = MarkerContrast(230, 50, 1, 180)
    assert not judge(20.0, 0.3, contrast, marker_found=False).measurable  # needs no reference
    assert judge(20.0, 0.3, contrast, marker_found=None).measurable        # unknown: skipped
    off = MeasurabilityOptions(max_marker_offset_px=math.inf)
    assert judge(20.0, 0.3, contrast, marker_found=False, options=off).measurable


def test_offset_trend_line_is_scipys_theil_sen_to_the_last_bit():
    # The trend is drawn without importing scipy.stats (a second of a batch's CPU); it must
    # still be the same line, float for float, so verdicts and model files do not move.
    from scipy.stats import theilslopes

    from blurmeter.pipeline.measurability import OffsetTrend

    rng = np.random.default_rng(11)
    for _ in range(40):
        n = int(rng.integers(3, 120))
        v = np.round(rng.uniform(0.0, 1.0, n), 1)
        if np.unique(v).size < 2:
            continue
        x = 20.0 * v + rng.normal(0.0, 3.0, n)
        slope, intercept = theilslopes(x, v)[:2]
        trend = OffsetTrend.fit(v, x)
        assert (trend.slope_px_per_mps, trend.intercept_px) == (float(slope), float(intercept))
