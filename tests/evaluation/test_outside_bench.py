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


def test_figures_of_a_perfect_length_are_the_speed_jitter_alone(bench):
    rng = np.random.default_rng(3)
    v = np.repeat(np.round(np.arange(11) * 0.1, 1), 6)
    v_act = np.where(v > 0, v + rng.uniform(-0.01, 0.01, v.size), 0.0)
    blur = 70.0 * v_act
    ok = np.ones(v.size, bool)
    ok[[5, 20, 40]] = False
    data = {"velocity": list(v), "velocity_actual": list(v_act), "blur_px": list(blur),
            "values": {"blur-length": list(np.where(ok, blur, 123.0))},
            "measurable": {"blur-length": list(ok)},
            "reasons": {"blur-length": ["" if o else "the crop holds no marker: 3 px" for o in ok]}}
    f = bench.figures(data, "blur-length")
    assert f["n_refused"] == 3 and f["refused"] == pytest.approx(3 / 66)
    assert f["refusal_reasons"] == {"the crop holds no marker": 3}
    assert f["blur_rms_px"] == pytest.approx(0.0, abs=1e-9)        # refused values (123 px) left out
    # A length exactly proportional to the true speed: the only error is the jitter around the label.
    assert 0.003 < f["loio_rmse_full_mps"] < 0.008 and 0.003 < f["lolo_rmse_full_mps"] < 0.009
    assert f["loio_rmse_07_mps"] < 0.008 and f["pi95_coverage"] >= 0.85
    assert sorted(f["bias_per_level_mps"]) == [f"{0.1 * i:.1f}" for i in range(11)]
    assert all(abs(b) < 0.006 for b in f["bias_per_level_mps"].values())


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
