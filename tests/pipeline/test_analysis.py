"""End-to-end behaviour of analyze(): presets, degenerate input, the spec §7 sanity check."""

import math
import warnings

import numpy as np
import pytest

from blurmeter import analyze as top_level_analyze
from blurmeter.pipeline import REJECTION_CODES, AnalysisResult, analyze, resolve_options, to_grey

from ._frames import disc_image, rig_frame

CENTRE = (201, 201)  # 1-based centre of a 401×401 test image: the crop is the whole image


def mean_maq(blur, seeds=(0, 1, 2), **kw):
    res = [analyze(disc_image(blur, s), crop_center=CENTRE, **kw) for s in seeds]
    return float(np.mean([r.maq for r in res])), float(np.mean([r.valid["maq"] for r in res]))


def test_spec_section_7_sanity_check_reference_preset():
    # Spec §7: MAQ ≈ 0.35·L, monotone up to L ≈ 60–70, validity ≈ 0.30.
    blurs = (1, 5, 10, 20, 30, 40, 60)
    table = {b: mean_maq(b) for b in blurs}
    maqs = [table[b][0] for b in blurs]
    assert maqs[0] == pytest.approx(0.0, abs=0.5)
    assert 5.0 <= table[20][0] <= 12.0
    assert all(b > a for a, b in zip(maqs, maqs[1:]))
    assert all(0.25 <= table[b][1] <= 0.35 for b in blurs)
    assert table[60][0] == pytest.approx(0.35 * 60, rel=0.2)


def test_maq_saturates_beyond_70_px():
    big = [mean_maq(b, seeds=(0,))[0] for b in (80, 100)]
    assert all(15 <= m <= 35 for m in big)


def test_without_noise_the_filter_degenerates():
    # Spec §7: background rows are flat, σ has a single lower peak and the trend lines
    # coincide. With exact comparisons only rows with σ <= that minimum survive (here the
    # lower-peak row itself); a floating-point movmean can lose even that one.
    res = analyze(disc_image(20, noise=0.0), crop_center=CENTRE)
    peaks = np.flatnonzero(np.isfinite(res.rows.sigma_filled))
    assert np.unique(res.rows.sigma_filled[peaks]).size == 1
    assert np.allclose(res.rows.trend_slow, res.rows.trend_fast)
    assert res.valid["maq"] <= 2 / 401


def test_position_dependence_off_centre_disc():
    # Spec §7: moving the disc 30 px off centre gives MAQ ≈ 32 px at L = 1.
    res = analyze(disc_image(1, 0, offset=30), crop_center=CENTRE)
    assert 20 <= res.maq <= 45


def test_paper_text_rejects_nearly_all_rows():
    img = disc_image(20, 0)
    res = analyze(img, "paper-text", crop_center=CENTRE, crop_size=400)
    assert res.valid["maq"] <= 0.02
    assert res.options.preset == "paper-text"


def test_paper_rope_rule_alone_kills_nearly_every_row():
    res = analyze(disc_image(20, 0), crop_center=CENTRE, rope_rule="paper")
    assert res.valid["rope"] < 0.1 and res.valid["maq"] < 0.05


def test_first_tie_with_script_complement_gives_no_valid_rows():
    res = analyze(disc_image(20, 0), crop_center=CENTRE, tie_rule="first")
    assert res.valid["maq"] == 0.0 and math.isnan(res.maq)


def test_random_tie_halves_validity():
    ref = analyze(disc_image(20, 0), crop_center=CENTRE)
    rnd = analyze(disc_image(20, 0), crop_center=CENTRE, tie_rule="random", tie_seed=1)
    assert 0.3 * ref.valid["maq"] < rnd.valid["maq"] < 0.75 * ref.valid["maq"]


def test_result_fields_and_row_codes():
    res = analyze(rig_frame(20, 1))
    assert isinstance(res, AnalysisResult) and res.ok
    m = 401
    for name in ("p", "p_bar", "j_hat", "v_hat", "q", "sigma", "sigma_filled", "trend_slow",
                 "trend_fast", "rejected_by"):
        assert getattr(res.rows, name).shape == (m,)
    assert set(res.rows.rejected_by) <= set(REJECTION_CODES)
    kept = res.rows.rejected_by == ""
    assert np.array_equal(kept, np.isfinite(res.rows.q))
    assert res.maq == pytest.approx(np.mean(np.abs(res.rows.q[kept])))
    assert res.valid["maq"] == pytest.approx(kept.mean())
    assert res.crop.to_dict() == {"left": 249, "top": 519, "width": 401, "height": 401}
    assert res.crop_grey.shape == (401, 401) and res.crop_grey.dtype == np.uint8
    d = res.to_dict()
    assert set(d) >= {"maq_px", "maq_std_px", "valid", "stats", "crop", "reason", "preset"}
    assert "rows" not in d and len(res.to_dict(rows=True)["rows"]["q"]) == m


def test_crop_first_equals_grey_first():
    frame = rig_frame(15, 3)
    res = analyze(frame)
    res2 = analyze(to_grey(frame))
    assert np.array_equal(res.crop_grey, res2.crop_grey)
    assert np.array_equal(res.rows.q, res2.rows.q, equal_nan=True)


def test_float_and_rgba_inputs_give_the_same_result_as_uint8():
    img = disc_image(20, 4, size=201, diameter=64)
    ref = analyze(img, crop_center=(101, 101), crop_size=201)
    as_float = analyze(img / 255.0 * 1.0, crop_center=(101, 101), crop_size=201)
    rgba = np.dstack([img, img, img, np.zeros_like(img)])
    as_rgba = analyze(rgba, crop_center=(101, 101), crop_size=201)
    assert as_rgba.maq == ref.maq
    assert as_float.maq == pytest.approx(ref.maq, abs=1.0)


def test_auto_centre_on_an_off_centre_marker():
    frame = rig_frame(20, 2)
    shifted = np.roll(frame, (-150, 60), axis=(0, 1))   # marker now at (510, 570)
    res = analyze(shifted, crop_center="auto", crop_auto="trailing-end")
    # The trailing (right) end of the 20 px smear is registered: the crop sits ~10 px right.
    assert abs(res.crop.left + 200 - (510 + 10)) <= 3 and abs(res.crop.top + 200 - 570) <= 3
    assert res.ok
    # The fixed crop's geometry is recovered: same MAQ as the unshifted frame, and the
    # default centroid registration centres the smear instead.
    assert res.maq == pytest.approx(analyze(frame, crop_center="auto", crop_auto="trailing-end").maq, abs=0.5)
    centred = analyze(shifted, crop_center="auto")
    assert abs(centred.crop.left + 200 - 510) <= 3 and abs(centred.crop.top + 200 - 570) <= 3


@pytest.mark.parametrize("image, kw, reason", [
    (np.full((200, 300), 128, dtype=np.uint8), {}, "image 300×200 is smaller than the 401×401 crop"),
    (np.full((1600, 900), 128, dtype=np.uint8), {}, "all rows flat"),
    (np.full((500, 500), 128, dtype=np.uint8), {}, "runs outside"),
    (np.full((500, 500), 128, dtype=np.uint8), {"crop_center": "auto"}, "no marker found"),
])
def test_degenerate_inputs_give_nan_with_a_reason_and_no_warnings(image, kw, reason):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = analyze(image, **kw)
    assert math.isnan(res.maq) and reason in res.reason
    assert 0.0 <= res.valid["maq"] <= 1.0


def test_partly_flat_image_is_analysed_with_degenerate_rows_marked():
    img = disc_image(20, 0)
    img[:50] = 200
    res = analyze(img, crop_center=CENTRE)
    assert np.all(res.rows.rejected_by[:50] == "degenerate") and res.ok


def test_wrong_input_types_raise():
    with pytest.raises(ValueError):
        analyze(np.zeros((10, 10, 2), dtype=np.uint8))
    with pytest.raises(ValueError):
        analyze(np.zeros(10))
    with pytest.raises(TypeError):
        analyze("frame.jpg")
    with pytest.raises(TypeError):
        analyze(np.zeros((5, 5)), options={"theta": 3})


def test_options_object_with_overrides_and_top_level_export():
    opts = resolve_options(crop_center=CENTRE)
    res = top_level_analyze(disc_image(20, 0), options=opts, theta=5)
    assert res.options.theta == 5.0 and np.nanmax(np.abs(res.rows.q)) <= 5


def test_reason_names_the_filter_when_it_removes_the_last_rows():
    res = analyze(disc_image(20, noise=0.0), crop_center=CENTRE, rope_rule="paper")
    assert math.isnan(res.maq) and res.reason == "no row survived the adaptive filter"
    codes = set(res.rows.rejected_by)
    assert "filter-sigma" in codes and "" not in codes


def test_repr_is_a_short_summary():
    import numpy as np

    from blurmeter.pipeline import analyze

    rng = np.random.default_rng(0)
    img = np.full((1000, 900), 220, dtype=np.uint8)
    img[650:790, 380:540] = 40
    img = np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    result = analyze(img)
    text = repr(result)
    assert len(text) < 300
    assert text.startswith(f"AnalysisResult(maq={result.maq:.2f} px") and "rows=401" in text
    assert "reason" not in text
    small = repr(analyze(np.zeros((50, 50), dtype=np.uint8)))
    assert "maq=nan" in small and "smaller than the 401×401 crop" in small


def test_a_path_is_refused_with_the_reader_to_use(tmp_path):
    from pathlib import Path

    import pytest

    from blurmeter.pipeline import analyze

    for given in ("frame.jpg", Path("frame.jpg")):
        with pytest.raises(TypeError, match=r"blurmeter\.read_image\(path\)") as info:
            analyze(given)
        assert "'frame.jpg'" in str(info.value)


def test_marker_facts_are_computed_once_when_read(monkeypatch):
    # The finder is the costliest part of the facts: analyze() alone must not run it, the
    # first reader runs it once, every later reader gets the same values.
    from blurmeter.pipeline import marker as marker_module
    from blurmeter.pipeline.marker import crop_clutter
    from blurmeter.pipeline.measurability import locate_marker_in_crop, marker_contrast, marker_offset

    calls = []
    real = marker_module.locate_marker

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(marker_module, "locate_marker", counting)
    frame = rig_frame(30, seed=3)
    result = analyze(frame)
    assert calls == [] and result.ok
    offset = result.marker_offset_px
    assert len(calls) == 1
    d = result.to_dict()
    assert (result.marker, result.marker_clutter, result.marker_offset_px) == (
        result.marker, result.marker_clutter, offset)
    assert len(calls) == 1
    grey = to_grey(frame[result.crop.top:result.crop.bottom, result.crop.left:result.crop.right])
    found = real(grey, step=4)
    assert found is not None and math.isfinite(offset)
    assert offset == marker_offset(grey, result.options, locate_marker_in_crop(grey))
    assert result.marker == marker_contrast(grey)
    assert d["marker"] == marker_contrast(grey).to_dict()
    assert result.marker_clutter == crop_clutter(grey, locate_marker_in_crop(grey))


def test_marker_facts_are_those_of_the_image_as_analysed():
    # A grey frame's crop is a view of it: a caller reusing its buffer after analyze() must
    # not change facts read later.
    frame = to_grey(rig_frame(20, seed=4))
    expected = analyze(frame.copy())
    result = analyze(frame)
    frame[:] = 230                      # the buffer now holds a blank card
    assert result.marker == expected.marker and result.marker.ratio > 10
    assert result.marker_offset_px == expected.marker_offset_px
    assert math.isfinite(result.marker_offset_px)
    assert result.marker_clutter == expected.marker_clutter


def test_a_result_without_a_crop_has_no_marker_facts():
    result = analyze(np.full((100, 100), 200, dtype=np.uint8))
    assert result.reason and result.marker is None
    assert math.isnan(result.marker_offset_px) and math.isnan(result.marker_clutter)


def test_a_result_sent_to_another_process_reads_the_same_facts():
    # The window's analysis process pickles results: unread facts travel with their crop.
    import pickle

    frame = rig_frame(40, seed=5)
    expected = analyze(frame)
    offset = expected.marker_offset_px
    sent = pickle.loads(pickle.dumps(analyze(frame)))
    assert math.isfinite(offset) and sent.marker_offset_px == offset
    assert sent.marker == expected.marker and sent.marker_clutter == expected.marker_clutter
    read = pickle.loads(pickle.dumps(expected))       # facts read before: no crop copy needed
    assert read.facts_grey is None and read.marker_offset_px == offset
