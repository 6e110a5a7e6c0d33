"""Robustness and sensitivity studies on a few simulated frames."""

import math

import numpy as np
import pytest

from blurmeter.evaluation import perturb, robustness_study, sensitivity_study, variants
from blurmeter.evaluation._images import StudyImage
from blurmeter.pipeline import analyze, resolve_options
from blurmeter.sim import render_frame

OPTS = resolve_options("reference")


@pytest.fixture(scope="module")
def images():
    return [StudyImage(f"{v}.png", v, render_frame(v, seed=11 + i).image) for i, v in enumerate((0.0, 0.2, 0.4, 0.6))]


def test_noise_metrics_of_one_realisation(images):
    rng = np.random.default_rng(0)
    img, m = perturb(images[1].image, "noise", 0.02, rng, OPTS)
    assert m["sigma_measured"] == pytest.approx(0.02, rel=0.02)      # almost no clipping at 0.02
    assert m["psnr_db"] == pytest.approx(10 * math.log10(1 / m["mse"]))
    assert m["mse"] == pytest.approx(0.02 ** 2, rel=0.05)
    assert img.dtype == np.float64 and img.max() > 1
    clean, m0 = perturb(images[1].image, "noise", 0.0, rng, OPTS)
    assert m0["mse"] == 0 and math.isinf(m0["psnr_db"])
    # Without noise the float grey frame analyses like the original.
    assert analyze(clean).maq == pytest.approx(analyze(images[1].image).maq)


def test_offset_ladder_blur_length_drifts_less_than_maq(images):
    out = robustness_study(images, ("maq", "blur-length"), ("offset",), steps={"offset": (0, 30)}, seed=1)
    steps = out["ladders"]["offset"]["steps"]
    assert [s["step"] for s in steps] == [0, 30]
    zero, moved = steps[0]["estimators"], steps[1]["estimators"]
    assert zero["blur-length"]["drift"] == 0 and zero["maq"]["drift"] == 0
    assert moved["blur-length"]["drift"] < 0.5
    assert moved["blur-length"]["drift_mps"] < 0.01
    assert moved["maq"]["drift"] > moved["blur-length"]["drift"]
    assert set(moved["maq"]["valid"]) == {"mape", "rope", "maq"}


def test_noise_ladder_counts_repeats_and_failures(images):
    out = robustness_study(images[:3], ("blur-length",), ("noise",), steps={"noise": (0.0, 0.4)}, repeats=2)
    rows = out["ladders"]["noise"]["steps"]
    assert out["ladders"]["noise"]["repeats"] == 2
    assert rows[0]["estimators"]["blur-length"]["n"] == 6
    assert rows[0]["metrics"]["mse"] == 0 and rows[1]["metrics"]["mse"] > 0.05
    heavy = rows[1]["estimators"]["blur-length"]
    assert heavy["failure_rate"] > 0 or heavy["drift"] > rows[0]["estimators"]["blur-length"]["drift"]


def test_sensitivity_variants_and_identity(images):
    all_variants = variants(OPTS)
    assert all_variants[0][0] == "baseline" and len(all_variants) == 1 + 6 * 6 + 3 * 4
    invalid = [(label, why) for label, _, why in all_variants if isinstance(why, str)]
    assert invalid == [("tau x1.5", "option 'rope_tau' must be >= 0.0 and <= 1.0, got 1.2")]
    out = sensitivity_study(images, factors=(1.0,), pairs=())
    base, *same = out["variants"]
    assert len(same) == 6
    for row in same:
        assert row["valid"] == base["valid"] and row["maq_sd_px"] == base["maq_sd_px"] or \
            math.isnan(base["maq_sd_px"])
    theta = sensitivity_study(images, factors=(0.5,), pairs=())["variants"]
    half = next(r for r in theta if r["label"] == "theta x0.5")
    assert half["values"] == {"theta": 30.0}
    assert half["valid"]["maq"] <= base["valid"]["maq"]


def test_noise_ladder_refusals_are_the_verdict_of_every_entry_point(images):
    # Heavy noise buries the marker (contrast below 10x the noise): batch and estimate call
    # such a frame not measurable, and so does the study (before issue 15 laplacian counted 0 %
    # and maq only its frames without a valid MAQ). The drift still follows every value given.
    from blurmeter.measurement import measure

    out = robustness_study(images[1:3], ("laplacian", "maq"), ("noise",), steps={"noise": (0.0, 0.2)},
                           repeats=1, seed=3)
    clean, noisy = (s["estimators"] for s in out["ladders"]["noise"]["steps"])
    assert clean["laplacian"]["failure_rate"] == 0 and clean["maq"]["failure_rate"] == 0
    rng = np.random.default_rng(np.random.SeedSequence([3, 0, 1, 0, 0]))
    img, _ = perturb(images[1].image, "noise", 0.2, rng, OPTS)
    m = measure(img, OPTS, "laplacian")
    assert not m.measurable and "contrast" in m.reason and math.isfinite(m.value)
    for name in ("laplacian", "maq"):
        e = noisy[name]
        assert e["failure_rate"] == 1.0, (name, e)
        assert e["no_value_rate"] < 1.0 and e["n_values"] == round((1 - e["no_value_rate"]) * e["n"])
        assert math.isfinite(e["drift"]) and e["drift"] > 0
