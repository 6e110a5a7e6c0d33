"""The varied rig: every drawn effect is there, in its documented range, on the pixels and in the truth."""

import json
import math

import numpy as np
import pytest

from blurmeter.sim import (VARIED_MANIFEST_COLUMNS, VARIED_SCENE, VariedScene, draw_rig, encode_jpeg,
                           read_manifest, render_frame, write_dataset)

# Linear output, no noise, steady light, a global shutter, an ideal lens, a big card: what is left
# is the geometry of the print and its motion, which the tests below measure on the pixels.
CLEAN = dict(tone_curves=("gamma",), gamma=(1.0, 1.0), noise_scale=(0.0, 0.0), flicker_depth=(0.0, 0.0),
             rolling_shutter_s=(0.0, 0.0), distortion_k1=(0.0, 0.0), vignetting=(0.0, 0.0),
             illumination_gradient=(0.0, 0.0), white_balance_error=(0.0, 0.0), exposure_gain=(1.0, 1.0),
             white_level=(0.8, 0.8), card_width_m=(0.14, 0.14), card_height_m=(0.14, 0.14),
             card_offset_m=(0.0, 0.0), defocus_radius_px=(1.0, 1.0), psf_kinds=("gaussian",))


def scene(**changes) -> VariedScene:
    return VARIED_SCENE.replace(**{**CLEAN, **changes})


def linear(frame) -> np.ndarray:
    return frame.image.astype(np.float64) / 255.0


def ink_moments(frame, half=140):
    """Ink coverage around the true centre (green channel): mass, centroid, x/y variances."""
    img = linear(frame)[:, :, 1]
    mx, my = frame.marker_xy
    y0, x0 = int(my) - half, int(mx) - half
    patch = img[y0:y0 + 2 * half + 1, x0:x0 + 2 * half + 1]
    paper = np.median(np.concatenate([patch[:4].ravel(), patch[-4:].ravel()]))
    ink = frame.metadata["params"]["ink_reflectance"] / frame.metadata["params"]["paper_reflectance"] * paper
    cov = np.clip((paper - patch) / (paper - ink), 0, None)
    yy, xx = np.mgrid[y0:y0 + patch.shape[0], x0:x0 + patch.shape[1]]
    m = cov.sum()
    cx, cy = (cov * xx).sum() / m, (cov * yy).sum() / m
    return m, cx, cy, (cov * (xx - cx) ** 2).sum() / m, (cov * (yy - cy) ** 2).sum() / m


def test_the_ranges_are_the_documented_ones_and_every_draw_stays_inside_and_spans_them():
    s = VARIED_SCENE
    assert s.dot_diameter_scale == (0.9, 1.1) and s.ellipticity == (0.0, 0.01) and s.tilt_deg == (0.0, 8.0)
    assert s.jpeg_quality == (70, 95) and s.noise_scale == (0.5, 3.0) and s.flicker_depth == (0.0, 0.6)
    assert s.rolling_shutter_s == (0.0, 0.03) and set(s.flicker_hz_choices) == {100.0, 120.0}
    draws = [draw_rig(0.5, seed) for seed in range(300)]
    checks = {"ellipticity": s.ellipticity, "tilt_deg": s.tilt_deg, "noise_scale": s.noise_scale,
              "flicker_depth": s.flicker_depth, "rolling_shutter_s": s.rolling_shutter_s,
              "distortion_k1": s.distortion_k1, "vignetting": s.vignetting, "defocus_radius_px": s.defocus_radius_px,
              "card_width_m": s.card_width_m, "shadow_strength": s.shadow_strength, "gamma": s.gamma}
    for name, (lo, hi) in checks.items():
        values = np.array([d[name] for d in draws])
        assert values.min() >= lo and values.max() <= hi, name
        assert values.min() < lo + 0.1 * (hi - lo) and values.max() > hi - 0.1 * (hi - lo), name
    scale = np.array([d["dot_diameter_m"] for d in draws]) / s.base.dot_diameter_m
    assert 0.9 <= scale.min() < 0.91 and 1.09 < scale.max() <= 1.1
    q = [d["jpeg_quality"] for d in draws]
    assert min(q) == 70 and max(q) == 95 and all(isinstance(x, int) for x in q)
    for name, values in (("flicker_hz", {100.0, 120.0}), ("psf", {"disc", "gaussian"}),
                         ("tone_curve", {"srgb", "gamma", "contrast"}), ("direction", {"left", "right"}),
                         ("lcd_side", {"left", "right"})):
        assert {d[name] for d in draws} == values, name
    # Some cards are small enough for their edges to fall inside the 401 px (95 mm) crop, some are not.
    small = np.mean([min(d["card_width_m"], d["card_height_m"]) < 0.095 for d in draws])
    assert 0.3 < small < 0.8
    speed = np.array([d["velocity_actual_mps"] for d in draws])
    assert np.all(np.abs(speed - 0.5) <= 0.01) and speed.std() > 0.004
    assert draw_rig(0.0, 1)["velocity_actual_mps"] == 0.0


def test_equal_seeds_give_equal_frames_and_other_seeds_other_rigs():
    a = render_frame(0.6, seed=5, scene=VARIED_SCENE)
    b = render_frame(0.6, seed=5, scene=VARIED_SCENE)
    c = render_frame(0.6, seed=6, scene=VARIED_SCENE)
    assert np.array_equal(a.image, b.image) and a.metadata == b.metadata
    assert not np.array_equal(a.image, c.image)
    assert a.metadata["params"]["card_width_m"] != c.metadata["params"]["card_width_m"]
    # A range fixed to one value changes that value and nothing else the seed draws.
    d = draw_rig(0.6, 5, VARIED_SCENE.replace(tilt_deg=(8.0, 8.0)))
    e = draw_rig(0.6, 5)
    assert d["tilt_deg"] == 8.0 and {k: v for k, v in d.items() if k != "tilt_deg"} == \
        {k: v for k, v in e.items() if k != "tilt_deg"}


def test_the_true_centre_and_blur_length_are_those_of_the_pixels():
    # Barrel distortion and trigger/mount jitter on; the print keeps its drawn size, stretch and tilt.
    s = scene(distortion_k1=(0.02, 0.02))
    still = render_frame(0.0, seed=11, scene=s)
    moving = render_frame(1.0, seed=11, scene=s)
    assert still.metadata["params"]["tilt_deg"] > 0 and still.metadata["params"]["ellipticity"] > 0
    _, cx, cy, vx0, _ = ink_moments(still)
    assert math.hypot(cx - still.marker_xy[0], cy - still.marker_xy[1]) < 0.3
    _, cx, cy, vx1, _ = ink_moments(moving)
    assert math.hypot(cx - moving.marker_xy[0], cy - moving.marker_xy[1]) < 0.5
    # A box smear adds L^2/12 to the ink's variance along the motion, whatever the print's shape.
    measured = math.sqrt(12.0 * (vx1 - vx0))
    assert moving.blur_px == pytest.approx(measured, rel=0.01)
    v = moving.velocity_mps
    assert moving.blur_px == pytest.approx(v * VARIED_SCENE.exposure_s * VARIED_SCENE.px_per_m, rel=0.003)


def test_the_print_has_its_drawn_diameter_stretch_and_tilt():
    big = render_frame(0.0, seed=3, scene=scene(dot_diameter_scale=(1.1, 1.1), ellipticity=(0, 0), tilt_deg=(0, 0)))
    mass, *_ = ink_moments(big)
    d = 2.0 * math.sqrt(mass / math.pi)
    assert d == pytest.approx(1.1 * VARIED_SCENE.dot_diameter_px, rel=0.005)
    assert big.metadata["dot_diameter_px"] == pytest.approx(1.1 * VARIED_SCENE.dot_diameter_px)
    oval = render_frame(0.0, seed=3, scene=scene(ellipticity=(0.01, 0.01), ellipse_angle_deg=(0, 0), tilt_deg=(0, 0)))
    _, _, _, vx, vy = ink_moments(oval)
    assert math.sqrt(vx / vy) == pytest.approx(1 / 0.99, abs=0.0015)
    tilted = render_frame(0.0, seed=3, scene=scene(ellipticity=(0, 0), tilt_deg=(8, 8), tilt_axis_deg=(0, 0)))
    _, _, _, vx, vy = ink_moments(tilted)
    assert math.sqrt(vy / vx) == pytest.approx(math.cos(math.radians(8)), abs=0.0015)


def _row_centroids(frame, rows):
    img = linear(frame)[:, :, 1]
    mx = int(frame.marker_xy[0])
    out = []
    for r in rows:
        line = img[r, mx - 150:mx + 151]
        paper = np.median(np.r_[line[:8], line[-8:]])
        cov = np.clip(paper - line, 0, None)
        out.append((cov * np.arange(mx - 150, mx + 151)).sum() / cov.sum())
    return np.array(out)


def test_flicker_draws_the_bands_of_its_frequency_and_the_rolling_shutter_shears_the_smear():
    rs = 0.02
    base = dict(rolling_shutter_s=(rs, rs), flicker_hz_choices=(100.0,))
    steady = render_frame(0.0, seed=4, scene=scene(**base))
    flick = render_frame(0.0, seed=4, scene=scene(**base, flicker_depth=(0.6, 0.6)))
    p = flick.metadata["params"]
    ratio = np.median(linear(flick)[:, :40, 1], axis=1) / np.median(linear(steady)[:, :40, 1], axis=1)
    # Each row collects the mean of 1 + m sin(2 pi f t + phase) over its own exposure window.
    row0 = VARIED_SCENE.base.marker_center_px[1] + p["mount_jitter_y_px"]
    T = VARIED_SCENE.exposure_s
    rows = np.arange(0, 1600, 50)
    expected = []
    for r in rows:
        t = (r - row0) * rs / 1600 + np.linspace(-T / 2, T / 2, 2001)
        expected.append(np.mean(1 + 0.6 * np.sin(2 * np.pi * 100 * t + p["flicker_phase_rad"])))
    assert np.max(np.abs(ratio[rows] - np.array(expected))) < 0.015
    assert np.ptp(expected) > 0.15                    # the bands are there, not only allowed for

    moving = render_frame(1.0, seed=4, scene=scene(**base))
    rows = np.arange(int(moving.marker_xy[1]) - 40, int(moving.marker_xy[1]) + 41, 4)
    shift = _row_centroids(moving, rows) - _row_centroids(steady, rows)
    slope = np.polyfit(rows, shift, 1)[0]
    sign = 1 if moving.metadata["direction"] == "right" else -1
    assert slope == pytest.approx(sign * moving.velocity_mps * VARIED_SCENE.px_per_m * rs / 1600, rel=0.06)


def test_the_frame_holds_the_lcd_the_rod_the_cards_edges_and_its_shadow():
    s = scene(card_width_m=(0.07, 0.07), card_height_m=(0.075, 0.075), rod_reflectance=(0.2, 0.2),
              background_reflectance=(0.5, 0.5), background_texture=(0, 0), shadow_strength=(0.45, 0.45),
              shadow_sigma_px=(3, 3), shadow_offset_px=(10, 10), tilt_deg=(0, 0), card_rotation_deg=(0, 0))
    f = render_frame(0.3, seed=8, scene=s)
    img = f.image.astype(int)
    y0, y1, x0, x1 = f.metadata["lcd_box_px"]
    lcd = img[y0:y1, x0:x1]
    assert np.mean(lcd[:, :, 2] - lcd[:, :, 0] > 60) > 0.05          # its blue backlit window
    assert y0 > 919                                                   # below the paper's crop
    crop = linear(f)[519:920, 249:650, 1]
    paper = np.median(crop[150:250, 150:250][crop[150:250, 150:250] > 0.5])
    row = linear(f)[int(f.marker_xy[1]), 249:650, 1]
    # The card's left and right edges are inside the crop: the wall shows on both sides of the marker row.
    assert row[:20].max() < 0.75 * paper and row[-20:].max() < 0.75 * paper
    # The rod: a darker bar of its drawn width below the card, smeared less than the marker as it
    # is nearer the axle (R = 2100 px below the marker).
    half_w = 0.5 * f.metadata["params"]["rod_width_m"] * VARIED_SCENE.px_per_m
    line = linear(f)[1450, :, 1]
    dark = np.nonzero(line < 0.8 * np.median(line))[0]
    smear = f.blur_px * (f.marker_xy[1] + 2100 - 1450) / 2100
    assert 2 * half_w - 2 < dark.max() - dark.min() + 1 < 2 * half_w + smear + 3
    assert smear < 0.7 * f.blur_px and abs(0.5 * (dark.max() + dark.min()) - 449) < 3
    # The shadow darkens the wall next to the card only, by up to its strength.
    lit = render_frame(0.3, seed=8, scene=s.replace(shadow_strength=(0, 0)))
    r = linear(f)[:, :, 1] / np.maximum(linear(lit)[:, :, 1], 1e-3)
    shaded = r < 0.9
    assert shaded.sum() > 2000 and r.min() > 1 - 0.45 - 0.03
    ys, xs = np.nonzero(shaded)
    card_bottom = f.marker_xy[1] + 0.5 * 0.075 * 4200
    near_card = ys < card_bottom
    assert np.hypot(xs[near_card] - f.marker_xy[0], ys[near_card] - f.marker_xy[1]).max() < \
        0.5 * math.hypot(0.07, 0.075) * 4200 + 40
    assert np.abs(xs[ys > card_bottom + 100] - 449).max() < half_w + 40      # the rod's own shadow
    inside = r[int(f.marker_xy[1]) - 100:int(f.marker_xy[1]) + 100, int(f.marker_xy[0]) - 100:int(f.marker_xy[0]) + 100]
    assert np.all(np.abs(inside - 1) < 0.02)                                  # nothing falls on the card


def test_vignetting_white_balance_noise_and_defocus_are_the_drawn_ones():
    flat = render_frame(0.0, seed=9, scene=scene(background_texture=(0, 0)))
    vig = render_frame(0.0, seed=9, scene=scene(background_texture=(0, 0), vignetting=(0.3, 0.3)))
    ratio = linear(vig)[:, :, 1] / linear(flat)[:, :, 1]
    assert ratio[2:6, 2:6].mean() == pytest.approx(0.7, abs=0.01) and ratio[800, 450] == pytest.approx(1, abs=0.01)

    wb = render_frame(0.0, seed=9, scene=scene(white_balance_error=(0.05, 0.05)))
    card = linear(wb)[int(wb.marker_xy[1]) - 200:int(wb.marker_xy[1]) - 120, 420:480]
    assert (card[:, :, 0] / card[:, :, 1]).mean() == pytest.approx(1.05, abs=0.01)
    assert wb.metadata["params"]["white_balance_gains"] == [1.05, 1.0, 1.05]

    def noise(k):
        f = render_frame(0.0, seed=9, scene=scene(noise_scale=(k, k)))
        patch = linear(f)[int(f.marker_xy[1]) - 200:int(f.marker_xy[1]) - 120, 400:500, 1]
        return np.diff(patch, axis=1).std() / math.sqrt(2)
    expected = math.sqrt(0.8 * 2500 + 9) / 2500
    assert noise(0.5) == pytest.approx(0.5 * expected, rel=0.15)
    assert noise(3.0) == pytest.approx(3.0 * expected, rel=0.1)

    def edge_width(r):
        f = render_frame(0.0, seed=9, scene=scene(defocus_radius_px=(r, r), psf_kinds=("disc",)))
        line = linear(f)[int(round(f.marker_xy[1])), :, 1]
        x = int(f.marker_xy[0])
        seg = line[x - 100:x]               # paper ... into the dot
        lo, hi = seg.min(), seg.max()
        return np.sum((seg > lo + 0.1 * (hi - lo)) & (seg < lo + 0.9 * (hi - lo)))
    assert edge_width(3.0) >= edge_width(0.6) + 2


def test_a_varied_dataset_writes_each_images_drawn_quality_and_its_truth(tmp_path):
    manifest = write_dataset(tmp_path / "ds", [0.0, 0.4], 1, seed=2, scene=VARIED_SCENE)
    rows = read_manifest(manifest)
    with open(manifest, encoding="utf-8") as fh:
        assert tuple(fh.readline().strip().split(",")) == VARIED_MANIFEST_COLUMNS
    assert [r["path"] for r in rows] == ["0.0/1.jpg", "0.4/1.jpg"]
    for r in rows:
        frame = render_frame(float(r["velocity"]), seed=int(r["seed"]), scene=VARIED_SCENE)
        params = json.loads(r["params"])
        assert params == json.loads(json.dumps(frame.metadata["params"]))
        assert int(r["jpeg_quality"]) == params["jpeg_quality"] and 70 <= params["jpeg_quality"] <= 95
        assert (tmp_path / "ds" / r["path"]).read_bytes() == encode_jpeg(frame.image, params["jpeg_quality"])
        assert float(r["marker_x"]) == pytest.approx(frame.marker_xy[0], abs=1e-3)
        assert float(r["marker_y"]) == pytest.approx(frame.marker_xy[1], abs=1e-3)
        assert float(r["blur_px"]) == pytest.approx(frame.blur_px, abs=1e-4)
    assert float(rows[1]["blur_px"]) > 25
    with pytest.raises(ValueError, match="tilt_deg must be finite with low <= high"):
        VARIED_SCENE.replace(tilt_deg=(8, 0))
