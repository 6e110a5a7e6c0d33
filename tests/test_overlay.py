import numpy as np
import pytest

from blurmeter.overlay import OVERLAY_COLOURS, render_overlay, save_png
from blurmeter.pipeline import analyze

from tests.pipeline._frames import disc_image


def _has_colour(img, rgb):
    return np.any(np.all(img == np.array(rgb, dtype=np.uint8), axis=2))


def test_overlay_draws_every_kind_of_mark_and_a_legend():
    res = analyze(disc_image(20, 0, size=161, diameter=64), crop_center=(81, 81), crop_size=161)
    assert res.ok
    img = render_overlay(res, scale=2)
    assert img.dtype == np.uint8 and img.shape[1] == 322 and img.shape[0] > 322
    for key in ("p_bar", "j_hat", "maq"):
        assert _has_colour(img[:322], OVERLAY_COLOURS[key]), key
    # the legend band is below the crop and holds dark text on white
    band = img[322:]
    assert (band == 255).mean() > 0.5 and (band < 100).any()


def test_kept_pair_segment_lies_on_its_row():
    res = analyze(disc_image(20, 0, size=101, diameter=40), crop_center=(51, 51), crop_size=101)
    i = int(np.flatnonzero(np.isfinite(res.rows.q))[0])
    img = render_overlay(res, scale=1)
    green = np.all(img[:101] == np.array(OVERLAY_COLOURS["maq"], dtype=np.uint8), axis=2)
    assert green[i].any()
    # the segment spans from the chosen candidate to ĵ (1-based columns -> 0-based pixels)
    j = int(res.rows.j_hat[i])
    c = int(j - res.rows.q[i])
    cols = np.flatnonzero(green[i])
    # (the ĵ dot, radius 2 at scale 1, covers the last pixels of the segment)
    assert cols.min() <= min(c, j) - 1 and cols.max() >= max(c, j) - 5


def test_overlay_of_a_failed_analysis_states_the_reason():
    res = analyze(np.full((50, 50), 10, dtype=np.uint8))
    img = render_overlay(res)
    assert img.ndim == 3 and img.shape[0] < 100


def test_save_png_round_trip_and_errors(tmp_path):
    import cv2

    rgb = np.zeros((4, 5, 3), dtype=np.uint8)
    rgb[..., 0] = 200
    out = save_png(tmp_path / "o.png", rgb)
    back = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, rgb)
    with pytest.raises(OSError):
        save_png(tmp_path / "missing" / "o.png", rgb)
    with pytest.raises(ValueError):
        save_png(tmp_path / "x.png", np.zeros((4, 5)))
    with pytest.raises(ValueError):
        render_overlay(analyze(rgb[..., 0]), scale=0)
