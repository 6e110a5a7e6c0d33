"""Values, not just fields: pins that catch a wrong number the other tests would let through.

Each test here fails under a plausible mutation named in issue 11 ("Tests that check
values"): an inflated uncertainty, an inverted in-range flag, the MAPE ratio written
into valid_rope, an inverted monotonicity warning, a changed prominence_alpha, and the
NaN reasons that nothing produced.
"""

import csv
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from blurmeter.calibration import CalibrationModel
from blurmeter.cli import main
from blurmeter.pipeline import PipelineOptions, RowOutputs, analyze, resolve_options
from blurmeter.pipeline.analysis import explain_nan
from tests.pipeline._frames import disc_image

HEADER = "path,velocity,maq,valid_mape,valid_rope,valid_maq,error"


def spec_disc(blur=30):
    """The spec §7 disc (d = 128 px, grey 30 on 230, noise sd 2) at the rig crop centre."""
    return disc_image(blur=blur, seed=0, shape=(1000, 600), center=(299.0, 719.0))


# ------------------------------------------------------------------ the paper's defaults

def test_reference_defaults_are_pinned():
    o = PipelineOptions()
    assert (o.crop_center, o.crop_row, o.crop_anchor, o.crop_size, o.crop_ends) == \
        ("rig", 720.0, "center", 401, "inclusive")
    assert (o.prominence_mode, o.prominence_alpha, o.prominence_ddof, o.prominence_definition) == \
        ("dynamic", 0.1, 1, "matlab")
    assert (o.ema_alpha, o.rope_tau, o.rope_rule, o.tie_rule, o.complement_rule) == \
        (0.15, 0.8, "script", "positive", "script")
    assert (o.slow_window, o.fast_window, o.trend_window_unit, o.sigma_fill) == \
        (100.0, 25.0, "percent-of-columns", "forward")
    assert (o.theta, o.image_maq, o.acf_normalization, o.zscore_ddof, o.flat_rows) == \
        (60.0, "mean-abs", "global", 1, "nan")
    assert resolve_options("reference") == o


def test_reference_maq_of_the_spec_disc_is_pinned():
    result = analyze(spec_disc())
    assert result.maq == pytest.approx(12.12295081967213, abs=1e-9)
    assert result.maq_std == pytest.approx(9.944123119165992, abs=1e-9)
    assert result.valid == pytest.approx({"mape": 1.0, "rope": 373 / 401, "maq": 122 / 401})
    # The prominence threshold is alpha (0.1) times the std of the row's ACF: pinned too.
    rho = result.rows.rho[np.isfinite(result.rows.rho)]
    assert rho.size == 401 and float(rho[0]) == pytest.approx(0.005019176671904443, rel=1e-9)
    doubled = analyze(spec_disc(), prominence_alpha=0.2).rows.rho
    np.testing.assert_allclose(doubled, 2 * result.rows.rho, rtol=1e-12)


# ------------------------------------------------------------------ NaN reasons

def _rows(m=4, **arrays):
    base = {name: np.full(m, np.nan) for name in ("p", "p_bar", "rho", "j_hat", "j_hat_raw", "v_hat",
                                                   "q", "sigma", "sigma_filled", "trend_slow",
                                                   "trend_fast")}
    base["rejected_by"] = np.full(m, "", dtype="<U20")
    base.update(arrays)
    return RowOutputs(**base)


def test_every_nan_reason():
    opts = PipelineOptions()
    ones = np.ones(4)
    assert explain_nan(RowOutputs.empty(), opts) == "the crop has no rows"
    flat = _rows(rejected_by=np.full(4, "degenerate", dtype="<U20"))
    assert explain_nan(flat, opts) == "all rows flat"
    assert explain_nan(_rows(rejected_by=np.full(4, "mape", dtype="<U20")), opts) == \
        "MAPE found no second autocorrelation peak in any row"
    assert explain_nan(_rows(p=ones, rejected_by=np.full(4, "rope-threshold", dtype="<U20")), opts) == \
        "the ROPE threshold (script rule) removed every row"
    assert explain_nan(_rows(p=ones, j_hat=ones, rejected_by=np.full(4, "filter-no-lower-peak", dtype="<U20")),
                       opts) == "the slope std has no lower peak and empty_lower_peaks='reject-all'"
    split = _rows(p=np.array([1.0, 1.0, np.nan, np.nan]), j_hat=np.array([np.nan, np.nan, 1.0, 1.0]),
                  rejected_by=np.array(["rope-threshold", "rope-threshold", "mape", "mape"]))
    assert explain_nan(split, opts) == "no row has both a MAPE lag and a ROPE origin"
    filtered = _rows(p=ones, j_hat=ones, rejected_by=np.array(["filter-sigma", "filter-fast-trend"] * 2))
    assert explain_nan(filtered, opts) == "no row survived the adaptive filter"
    theta = _rows(p=ones, j_hat=ones, rejected_by=np.array(["theta", "filter-sigma", "theta", "theta"]))
    assert explain_nan(theta, opts.replace(theta=30)) == \
        "no row survived the adaptive filter and the θ = 30 px test"


def test_nan_reasons_reach_the_user_from_real_images():
    ramp = np.tile(np.linspace(0, 255, 600), (1000, 1)).astype(np.uint8)
    assert analyze(ramp).reason == "MAPE found no second autocorrelation peak in any row"
    assert analyze(spec_disc(), rope_tau=0.0).reason == "the ROPE threshold (script rule) removed every row"
    assert analyze(spec_disc(), rope_tau=1.0, rope_rule="paper").reason == \
        "the ROPE threshold (paper rule) removed every row"


# ------------------------------------------------------------------ batch columns

def test_batch_validity_columns_are_each_stage_own_ratio(tmp_path, capsys):
    root = tmp_path / "set"
    root.mkdir()
    for v, blur in ((0.0, 1), (0.1, 15), (0.2, 30)):
        cv2.imwrite(str(root / f"{v:.1f}.png"), spec_disc(blur))
    out = tmp_path / "o"
    assert main(["batch", str(root), "--out", str(out), "--workers", "1", "-q", "--degree", "1"]) == 0
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3
    for row in rows:
        result = analyze(cv2.imread(row["path"], cv2.IMREAD_GRAYSCALE))
        assert float(row["maq"]) == result.maq
        assert float(row["valid_mape"]) == result.valid["mape"]
        assert float(row["valid_rope"]) == result.valid["rope"]
        assert float(row["valid_maq"]) == result.valid["maq"]
    assert any(float(r["valid_rope"]) != float(r["valid_mape"]) for r in rows)
    summary = json.loads((out / "summary.json").read_text())
    assert [lv["valid"] for lv in summary["levels"]] == [float(r["valid_maq"]) for r in rows]


# ------------------------------------------------------------------ estimate

@pytest.fixture
def model(tmp_path):
    options = resolve_options("reference")
    rows = [HEADER]
    for k in range(7):
        v = k / 10
        for off in (-1.0, 0.0, 1.0):
            rows.append(f"{v:.1f}_{off}.png,{v},{2.0 + 60.0 * v + 8 * v * v + off},1.0,0.9,0.3,")
    (tmp_path / "results.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "pipeline.json").write_text(json.dumps({"preset": "reference", "options": options.to_dict()}))
    out = tmp_path / "model.json"
    assert main(["calibrate", str(tmp_path / "results.csv"), "--out", str(out), "--max-velocity", "0.3"]) == 0
    return out


def _expected_sigma(doc, result):
    """The 1-sigma of docs/calibration.md, from the model file and the analysis, by hand."""
    m = doc["model"]
    c = np.array(m["coefficients"])
    x = np.array(m["fit_maq_px"])
    X = np.vander(x, len(c), increasing=True)
    q = result.maq
    x0 = q ** np.arange(len(c))
    h = x0 @ np.linalg.inv(X.T @ X) @ x0
    slope = sum(k * c[k] * q ** (k - 1) for k in range(1, len(c)))
    n = int(np.isfinite(result.rows.q).sum())
    se = result.maq_std / math.sqrt(n)
    return math.sqrt(m["cv_rmse_mps"] ** 2 + m["residual_sd_mps"] ** 2 * h + (slope * se) ** 2)


def test_estimate_uncertainty_and_in_range_flag_by_hand(model, tmp_path, capsys):
    capsys.readouterr()
    doc = json.loads(model.read_text())
    lo, hi = doc["model"]["maq_range_px"]
    paths = []
    for blur in (30, 61):
        p = tmp_path / f"disc{blur}.png"
        cv2.imwrite(str(p), spec_disc(blur))
        paths.append(p)
    results = [analyze(spec_disc(b)) for b in (30, 61)]
    assert lo <= results[0].maq <= hi and not lo <= results[1].maq <= hi
    assert main(["estimate", *map(str, paths), "--model", str(model), "--json", "-q",
                 "--valid-band", "0,inf"]) == 0
    inside, outside = json.loads(capsys.readouterr().out)["estimates"]
    for est, result in ((inside, results[0]), (outside, results[1])):
        assert est["maq_px"] == pytest.approx(result.maq)
        assert est["velocity_mps"] == pytest.approx(np.polynomial.polynomial.polyval(
            result.maq, doc["model"]["coefficients"]))
        assert est["uncertainty_mps"] == pytest.approx(_expected_sigma(doc, result), rel=1e-6)
    assert inside["in_range"] is True and inside["reason"] is None
    assert outside["in_range"] is False and "outside the calibrated span" in outside["reason"]
    assert outside["uncertainty_mps"] > inside["uncertainty_mps"]
    assert main(["estimate", *map(str, paths), "--model", str(model), "-q", "--valid-band", "0,inf"]) == 0
    lines = capsys.readouterr().out.splitlines()[1:]
    assert f"{inside['velocity_mps']:7.4f}   {inside['uncertainty_mps']:10.4f}       yes" in lines[0]
    assert f"{outside['uncertainty_mps']:10.4f}        NO" in lines[1] and "extrapolated" in lines[1]


# ------------------------------------------------------------------ calibrate's warning

def test_monotonicity_warning_only_for_a_non_monotonic_fit(tmp_path, capsys):
    (tmp_path / "pipeline.json").write_text(json.dumps({"preset": "reference",
                                                        "options": PipelineOptions().to_dict()}))

    def run(level_maq):
        rows = [HEADER] + [f"{v}_{k}.png,{v},{level_maq(v) + k},1.0,0.9,0.3,"
                           for v in (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6) for k in (-0.5, 0.5)]
        (tmp_path / "results.csv").write_text("\n".join(rows) + "\n")
        code = main(["calibrate", str(tmp_path / "results.csv"), "--out", str(tmp_path / "m.json"),
                     "--degree", "3"])
        assert code == 0
        return capsys.readouterr().err, CalibrationModel.load(tmp_path / "m.json").metrics["monotonic"]

    err, monotonic = run(lambda v: 3 + 50 * v)
    assert monotonic is True and "not monotonic" not in err
    err, monotonic = run(lambda v: 3 + 50 * v - 400 * (v - 0.3) ** 2 * (v > 0.3) + 30 * (v > 0.45))
    assert monotonic is False and "warning: the fitted polynomial is not monotonic" in err
