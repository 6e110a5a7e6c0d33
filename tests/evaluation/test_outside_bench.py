"""bench/outside_accuracy.py's figures, on data whose answers are known (no outside renderer needed)."""

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from blurmeter.sim import encode_jpeg, render_frame

BENCH = Path(__file__).resolve().parents[2] / "bench" / "outside_accuracy.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("outside_accuracy", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _perfect_length_data(rng, exposure=None):
    v = np.repeat(np.round(np.arange(11) * 0.1, 1), 6)
    v_act = np.where(v > 0, v + rng.uniform(-0.01, 0.01, v.size), 0.0)
    blur = 70.0 * v_act * (60.0 * exposure if exposure is not None else 1.0)
    return v, v_act, blur


def test_figures_of_a_perfect_length_are_the_speed_jitter_alone(bench):
    v, v_act, blur = _perfect_length_data(np.random.default_rng(3))
    ok = np.ones(v.size, bool)
    ok[[5, 20, 40]] = False
    data = {"velocity": list(v), "velocity_actual": list(v_act), "blur_px": list(blur),
            "values": {"blur-length": list(np.where(ok, blur, 123.0))},
            "measurable": {"blur-length": list(ok)},
            "reasons": {"blur-length": ["" if o else "the crop holds no marker: 3 px" for o in ok]}}
    f = bench.figures(data, "blur-length", "nominal")
    assert f["n_refused"] == 3 and f["refused"] == pytest.approx(3 / 66)
    assert f["refusal_reasons"] == {"the crop holds no marker": 3}
    assert f["blur_rms_px"] == pytest.approx(0.0, abs=1e-9)        # refused values (123 px) left out
    # Against the labels, a length exactly proportional to the true speed errs by the jitter alone.
    assert 0.003 < f["loio_rmse_full_mps"] < 0.008 and 0.003 < f["lolo_rmse_full_mps"] < 0.009
    assert f["loio_rmse_07_mps"] < 0.008 and f["pi95_coverage"] >= 0.85
    assert sorted(f["bias_per_level_mps"]) == [f"{0.1 * i:.1f}" for i in range(11)]
    assert all(abs(b) < 0.006 for b in f["bias_per_level_mps"].values())
    # Against the reference (the default, as the project calibrates), it errs by nothing.
    ref = bench.figures(data, "blur-length")
    assert ref["loio_rmse_full_mps"] < 1e-9 and ref["lolo_rmse_full_mps"] < 1e-6
    assert ref["loio_rmse_07_mps"] < 1e-9 and ref["lolo_rmse_07_mps"] < 1e-6
    # Its bias is still reported per nominal level (11 levels, not one per measured speed).
    assert sorted(ref["bias_per_level_mps"]) == [f"{0.1 * i:.1f}" for i in range(11)]


def test_the_oracle_floor_is_the_exposure_draw(bench):
    # Each image's own exposure (render_lab draws 1/62 .. 1/58 s in lab) scatters even the true
    # blur length about the speed; over the exposure it is the speed again.
    rng = np.random.default_rng(4)
    exposure = rng.uniform(1 / 62, 1 / 58, 66)
    v, v_act, blur = _perfect_length_data(rng, exposure)
    data = {"velocity": list(v), "velocity_actual": list(v_act), "blur_px": list(blur),
            "values": {"truth:blur-length": list(blur), "truth:blur/exposure": list(blur / exposure)},
            "measurable": {k: [True] * v.size for k in bench.ORACLES}, "reasons": {k: [""] * v.size for k in bench.ORACLES}}
    floor = bench.figures(data, "truth:blur-length")
    speed = bench.figures(data, "truth:blur/exposure")
    # +-3.3 % of the speed, uniform: ~1.9 % RMS of v, ~0.012 m/s over 0..1 m/s.
    assert 0.006 < floor["loio_rmse_full_mps"] < 0.02
    assert speed["loio_rmse_full_mps"] < 1e-9
    assert "blur_rms_px" not in floor                  # the truth is not scored against itself
    assert bench._exposure_s({"effects": "profile=lab;exposure_s=0.0168352;flicker_hz=100"}, 0.5) == 0.0168352
    assert bench._exposure_s({"effects": "profile=lab"}, 0.5) == 0.5


def test_a_spec_with_at_auto_measures_with_the_auto_crop(bench):
    est, options = bench.parse_spec("maq@auto")
    assert est.name == "maq" and options.crop_center == "auto"
    assert options.crop_auto == "centroid"              # the auto crop's default registration
    est, options = bench.parse_spec("blur-length:flicker_hz=0")
    assert est.params()["flicker_hz"] == 0.0 and options.crop_center == "rig"
    assert "maq@auto" in bench.DEFAULT_ESTIMATORS
    assert bench._is_length("blur-length") and not bench._is_length("maq@auto")
    assert not bench._is_length("truth:blur-length")


def test_a_render_lab_style_folder_is_read_with_its_truth(bench, tmp_path):
    rows = []
    for i, v in enumerate((0.0, 0.5)):
        frame = render_frame(v, seed=i)
        rel = f"{v:.1f}/0.jpg"
        (tmp_path / f"{v:.1f}").mkdir()
        (tmp_path / rel).write_bytes(encode_jpeg(frame.image, 92))
        rows.append({"path": rel, "velocity": f"{v:.1f}", "actual_velocity": frame.velocity_mps,
                     "blur_length_px": frame.blur_px})
    with open(tmp_path / "manifest.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    data = bench.measure_folder(tmp_path, "t", ["maq", "blur-length"])
    assert data["velocity"] == [0.0, 0.5] and data["blur_px"][1] == pytest.approx(rows[1]["blur_length_px"])
    assert all(data["measurable"]["blur-length"])
    assert data["values"]["blur-length"][1] == pytest.approx(rows[1]["blur_length_px"], abs=1.0)
    (tmp_path / "manifest.csv").write_text("path,velocity\n0.0/0.jpg,0.0\n")
    with pytest.raises(SystemExit, match="lacks the columns actual_velocity, blur_length_px"):
        bench.measure_folder(tmp_path, "t", ["maq"])
