import numpy as np
import pytest

from blurmeter.pipeline import CropBox, apply_crop, crop_box, find_marker, resolve_options

from ._frames import disc_image, rig_frame


def test_reference_crop_of_a_900_wide_frame_is_columns_250_to_650_rows_520_to_920():
    box = crop_box(900, 1600)
    # 1-based inclusive 250..650 and 520..920 -> 0-based offsets 249 and 519.
    assert box == CropBox(left=249, top=519, width=401, height=401)
    assert box.describe() == "columns 250…650, rows 520…920 (1-based)"


def test_half_centre_rounds_away_from_zero():
    # W = 901: c = 450.5, round(250.5) = 251 (MATLAB), numpy's round would give 250.
    assert crop_box(901, 1600).left == 250
    assert crop_box(901, 1600).width == 401


def test_exact_400_half_open_and_top_anchor():
    opts = resolve_options(crop_size=400, crop_ends="half-open")
    box = crop_box(900, 1600, opts)
    assert (box.left, box.width, box.top, box.height) == (249, 400, 519, 400)
    paper = resolve_options("paper-text")
    box = crop_box(900, 1600, paper)
    assert (box.top, box.height) == (720, 400)  # "offset of 720 px from the top edge"


def test_explicit_centre_and_rectangular_size():
    opts = resolve_options(crop_center=(31, 21), crop_size=(21, 11))
    box = crop_box(100, 100, opts)
    assert box == CropBox(left=20, top=15, width=21, height=11)


def test_apply_crop_returns_the_box_and_refuses_to_clamp():
    img = np.arange(20 * 30).reshape(20, 30)
    box = CropBox(left=5, top=2, width=4, height=3)
    assert np.array_equal(apply_crop(img, box), img[2:5, 5:9])
    with pytest.raises(ValueError, match="runs outside"):
        apply_crop(img, CropBox(left=28, top=0, width=4, height=3))
    assert not CropBox(-1, 0, 3, 3).fits(30, 20)


def test_auto_centre_finds_a_dark_disc():
    img = disc_image(blur=20, seed=1, shape=(300, 400), center=(250.0, 120.0), diameter=60)
    x, y = find_marker(img)
    assert x == pytest.approx(251.0, abs=1.5) and y == pytest.approx(121.0, abs=1.5)


def test_auto_centre_ignores_a_coloured_dark_panel_and_a_hollow_frame():
    frame = rig_frame(blur=10, seed=2)
    frame[1100:1250, 200:700] = (40, 60, 200)          # a big dark blue panel, darker in sum
    frame[1300:1304, 100:800] = 0                     # thin black lines: a hollow frame
    frame[1450:1454, 100:800] = 0
    frame[1300:1454, 100:104] = 0
    frame[1300:1454, 796:800] = 0
    x, y = find_marker(frame)
    assert x == pytest.approx(450, abs=3) and y == pytest.approx(720, abs=3)


def test_no_marker_on_a_blank_frame():
    assert find_marker(np.full((200, 200), 200, dtype=np.uint8)) is None


def test_auto_needs_a_centre_when_called_directly():
    with pytest.raises(ValueError, match="auto"):
        crop_box(900, 1600, resolve_options(crop_center="auto"))


@pytest.mark.parametrize("blur", [1, 21, 41, 61])
def test_trailing_end_is_where_the_marker_was_when_the_shutter_opened(blur):
    from tests.pipeline._frames import disc_image

    # A box blur of width L centred on x_mid: the marker (moving left) started at x_mid + L/2.
    img = disc_image(blur=blur, seed=3, shape=(400, 600), center=(300.0, 200.0), diameter=100)
    x, y = find_marker(img, anchor="trailing-end", motion="left")
    start = 300.0 + (blur - 1) / 2 + 1.0          # 1-based
    assert x == pytest.approx(start, abs=3.5) and y == pytest.approx(201.0, abs=1.0)
    x_right, _ = find_marker(img, anchor="trailing-end", motion="right")
    assert x_right == pytest.approx(301.0 - (blur - 1) / 2, abs=3.5)
    cx, _ = find_marker(img)  # the centroid stays on the smear's middle whatever the blur
    assert cx == pytest.approx(301.0, abs=1.0)


def test_auto_crop_options_are_named_and_recorded():
    opts = resolve_options("reference", crop_center="auto")
    # Since issue 15 the auto crop centres the dot at mid-exposure by default (the rig's trigger
    # centres it there; docs/method.md §2.1); the trailing end is a named option.
    assert (opts.crop_auto, opts.crop_motion) == ("centroid", "left")
    assert resolve_options("reference", crop_auto="trailing-end").crop_auto == "trailing-end"
    with pytest.raises(ValueError, match="crop_auto"):
        resolve_options("reference", crop_auto="middle")
    # A model written before these options existed was made with the centroid.
    from blurmeter.pipeline import PipelineOptions

    old = {k: v for k, v in PipelineOptions().to_dict().items() if k not in ("crop_auto", "crop_motion")}
    assert PipelineOptions.from_dict(old, strict=True).crop_auto == "centroid"
    with pytest.raises(ValueError, match="missing pipeline option"):
        PipelineOptions.from_dict({k: v for k, v in old.items() if k != "theta"}, strict=True)


def test_centroid_mode_crops_where_it_always_did():
    # Pinned from blurmeter before crop_auto existed (449.963, 719.932): models read with
    # crop_auto="centroid" must crop exactly where they did. The finder of issue 15 measures
    # the centre from the half-contrast crossings, 0.07 px nearer the true (450, 720); the
    # crop, which is what a model's MAQ depends on, is the same box.
    from blurmeter.pipeline import crop_box, resolve_options

    x, y = find_marker(rig_frame(blur=25, seed=4))
    assert (x, y) == (pytest.approx(450.0, abs=0.1), pytest.approx(720.0, abs=0.1))
    opts = resolve_options("reference", crop_center="auto", crop_auto="centroid")
    assert crop_box(900, 1600, opts, (x, y)) == crop_box(900, 1600, opts, (449.963199938848, 719.932015675462))


@pytest.mark.parametrize("anchor", ["centroid", "trailing-end"])
def test_auto_finds_the_marker_in_12_bit_data_stored_in_16_bits(anchor):
    from blurmeter.sim import render_frame

    rgb8 = render_frame(0.5, seed=4).image
    rgb12 = rgb8.astype(np.uint16) * 16  # 0..4080: a 12-bit camera's range in a 16-bit file
    grey8 = rgb8.mean(axis=2).astype(np.uint8)
    grey12 = grey8.astype(np.uint16) * 16
    for frame8, frame12 in ((rgb8, rgb12), (grey8, grey12)):
        expected = find_marker(frame8, anchor=anchor)
        assert expected is not None
        found = find_marker(frame12, anchor=anchor)
        assert found is not None, "12-bit data: the marker was not found"
        assert found == pytest.approx(expected, abs=0.5)
    # A frame that really has no marker stays without one, at any depth.
    flat = np.full((600, 600), 2000, dtype=np.uint16) + \
        np.random.default_rng(0).integers(0, 8, (600, 600)).astype(np.uint16)
    assert find_marker(flat, anchor=anchor) is None
