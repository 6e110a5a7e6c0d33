import math

import numpy as np
import pytest

from blurmeter.sim import trajectory as tr


def test_helix_formula_at_known_times():
    A, w, v = 40.0, 2.0, 3.0
    t = np.array([0.0, math.pi / (2 * w), math.pi / w, 1.3])
    X = tr.helix(t, A, w, v)
    assert X.shape == (4, 3)
    np.testing.assert_allclose(X[0], [A, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(X[1], [-v * t[1], A, t[1]], atol=1e-12)
    np.testing.assert_allclose(X[2], [-A - v * t[2], 0.0, t[2]], atol=1e-12)
    np.testing.assert_allclose(X[3], [A * math.cos(2.6) - 3.9, A * math.sin(2.6), 1.3], atol=1e-12)


def test_positive_velocity_drifts_left():
    X = tr.helix(tr.sample_times(100, 2 * math.pi / 100), 5.0, 1.0, 2.0)
    # After whole turns only the drift remains.
    full_turn = tr.helix(np.array([2 * math.pi]), 5.0, 1.0, 2.0)[0]
    assert full_turn[0] == pytest.approx(5.0 - 4 * math.pi)
    assert X[:, 0].mean() < 0


def test_superposition_is_the_sum_of_components():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 10, 50))
    comps = [tr.Component(10.0, 1.0, 0.3), tr.Component(4.0, 3.5, 2.0)]
    X = tr.superpose(comps, t, velocity=1.5)
    x = sum(c.amplitude * np.cos(c.omega * t + c.phase) for c in comps) - 1.5 * t
    y = sum(c.amplitude * np.sin(c.omega * t + c.phase) for c in comps)
    np.testing.assert_allclose(X[:, 0], x, atol=1e-12)
    np.testing.assert_allclose(X[:, 1], y, atol=1e-12)
    np.testing.assert_allclose(X[:, 2], t)
    # Tuples work as components, and one component is the helix.
    np.testing.assert_allclose(tr.superpose([(7.0, 2.0)], t, 0.5), tr.helix(t, 7.0, 2.0, 0.5))


def test_default_components_follow_appendix_d_layout():
    comps = tr.default_components(4, amplitude=60.0, omega_range=(1.0, 8.0))
    amps = [c.amplitude for c in comps]
    assert sum(amps) == pytest.approx(60.0)
    assert amps == sorted(amps, reverse=True)
    ratios = [comps[i + 1].omega / comps[i].omega for i in range(3)]
    np.testing.assert_allclose(ratios, 2.0)  # log spacing over 1..8
    np.testing.assert_allclose([c.phase for c in comps], [0, math.pi / 2, math.pi, 3 * math.pi / 2])
    seeded = tr.default_components(4, 60.0, (1.0, 8.0), seed=3)
    assert seeded == tr.default_components(4, 60.0, (1.0, 8.0), seed=3)
    offsets = [s.phase - c.phase for s, c in zip(seeded, comps)]
    assert all(0 < abs(o) <= math.pi / 4 for o in offsets)


def test_parse_components():
    comps = tr.parse_components("10:1, 5:2:0.5")
    assert comps == [tr.Component(10.0, 1.0, 0.0), tr.Component(5.0, 2.0, 0.5)]
    for bad in ("10", "a:b", "1:2:3:4", "1:inf"):
        with pytest.raises(ValueError, match="bad component"):
            tr.parse_components(bad)


def test_accumulation_conserves_mass():
    t = tr.sample_times(500, 0.05)
    pts = tr.helix(t, 20.0, 1.0, 2.0)
    shape, origin = tr.auto_canvas(pts, margin_px=15)
    sigma = 2.0
    # Unnormalised Gaussian kernel: each sample deposits 2 pi sigma^2 (a 5-sigma
    # neighbourhood loses nothing measurable) ...
    img = tr.accumulate_image(pts, shape, sigma, origin=origin, truncate=5.0)
    assert img.sum() == pytest.approx(500 * 2 * math.pi * sigma ** 2, rel=1e-4)
    # ... and the default 3-sigma neighbourhood clips the tails, as the paper's finite window does.
    clipped = tr.accumulate_image(pts, shape, sigma, origin=origin).sum() / img.sum()
    assert 0.99 < clipped < 0.999
    norm = tr.accumulate_image(pts, shape, sigma, origin=origin, normalize=True)
    assert norm.sum() == pytest.approx(500.0, rel=1e-9)


def test_accumulation_places_samples_at_subpixel_positions():
    pts = np.array([[3.25, -1.5]])
    img = tr.accumulate_image(pts, (41, 41), 1.5, origin=(20.0, 20.0), normalize=True, truncate=6.0)
    ys, xs = np.mgrid[0:41, 0:41]
    assert (img * xs).sum() == pytest.approx(23.25, abs=1e-6)
    assert (img * ys).sum() == pytest.approx(18.5, abs=1e-6)
    # A sample on a pixel centre has the kernel's peak (1, unnormalised) there.
    peak = tr.accumulate_image(np.array([[0.0, 0.0]]), (21, 21), 1.0)
    assert peak[10, 10] == pytest.approx(1.0) and peak.max() == peak[10, 10]


def test_samples_outside_the_image_are_dropped_not_wrapped():
    pts = np.array([[-30.0, 0.0], [0.0, 0.0]])
    img = tr.accumulate_image(pts, (21, 21), 1.0, normalize=True)
    assert img.sum() == pytest.approx(1.0)
    assert img[:, :5].sum() < 1e-6 and img[:, -5:].sum() < 1e-6


def test_accumulation_rejects_bad_input():
    with pytest.raises(ValueError, match="sigma_px"):
        tr.accumulate_image(np.zeros((3, 2)), (10, 10), 0.0)
    with pytest.raises(ValueError, match="points"):
        tr.accumulate_image(np.zeros(5), (10, 10), 1.0)


def test_projection_figure_size_and_content():
    pts = tr.helix(tr.sample_times(800, 0.03), 30.0, 1.0, 2.0)
    fig = tr.projection_figure(pts, title="test", panel_px=(400, 360))
    assert fig.shape == (2 * 360 + 40, 3 * 400, 3) and fig.dtype == np.uint8
    # Every panel carries drawing (ink), and the 3-D/x-y panels are coloured by time.
    for r in range(2):
        for c in range(3):
            panel = fig[40 + r * 360:40 + (r + 1) * 360, c * 400:(c + 1) * 400]
            assert (panel.min(axis=2) < 200).mean() > 0.01
    top_left = fig[40:400, :400].reshape(-1, 3)
    assert len(np.unique(top_left, axis=0)) > 50
    with pytest.raises(ValueError, match="shape"):
        tr.projection_figure(pts[:, :2])


def test_projection_figure_is_drawn_by_matplotlib_with_time_colours():
    from matplotlib import colormaps

    pts = tr.helix(tr.sample_times(800, 0.03), 30.0, 1.0, 2.0)
    fig = tr.projection_figure(pts, title="t", panel_px=(400, 360))
    panel_b = fig[40:400, 400:800].reshape(-1, 3).astype(int)
    for end in (0.0, 1.0):  # the x-y curve runs through viridis from start to end of time
        colour = (np.array(colormaps["viridis"](end)[:3]) * 255).round().astype(int)
        assert np.abs(panel_b - colour).max(axis=1).min() <= 12


def test_projection_figure_is_rendered_by_matplotlib_agg():
    import subprocess
    import sys

    code = ("import sys; from blurmeter.sim import trajectory as tr; "
            "fig = tr.projection_figure(tr.helix(tr.sample_times(200, 0.05), 20.0, 1.0, 1.0)); "
            "import matplotlib; print(fig.shape, 'matplotlib.backends.backend_agg' in sys.modules, "
            "'cv2' in sys.modules and hasattr(sys.modules['blurmeter.sim._figure'], 'cv2'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "(880, 1560, 3) True False"  # no title: no title band
