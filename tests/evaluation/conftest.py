"""A report folder with known numbers: a hand-written batch of two estimators over real simulated
frames (the overlays read them), and robustness, sensitivity and accuracy studies, so the
report's figures can be checked against values computed here by hand."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from blurmeter.evaluation import variants
from blurmeter.evaluation.report_data import write_accuracy, write_study
from blurmeter.pipeline import resolve_options
from blurmeter.sim import write_dataset

COLUMNS = ("path", "velocity", "maq", "valid_mape", "valid_rope", "valid_maq", "error", "reason",
           "marker_contrast", "measurable", "marker_offset_px", "value", "estimator")

#: maq values per level; the last 1.0 row is refused (measurable = no) and must not enter its mean.
MAQ = {0.0: [2.0, 2.5, 3.0], 0.5: [20.0, 21.0, 23.0], 1.0: [40.0, 42.0, 41.0]}
MAQ_REFUSED = (1.0, 90.0)
#: cepstrum: 11 of 20 frames refused (55 %), as on the outside renderer's frames (issue 15).
CEPSTRUM = {0.0: [None] * 7, 0.5: [None] * 4 + [30.0, 31.0, 29.0], 1.0: [60.0, 61.0, 59.0, 62.0, 58.0, 60.0]}
REFUSAL = "not measurable: no cepstral peak stands out (depth {:.1f} < 2.5 noise std): blur too short"
ESTIMATORS = ("maq", "blur-length", "cepstrum", "laplacian", "blur-effect")
NOISE = (0.0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.08, 0.12, 0.16, 0.20, 0.24, 0.28, 0.32, 0.36, 0.40)


def _write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in COLUMNS})


def _batch(folder: Path, images: dict) -> None:
    maq_rows = []
    for v, values in MAQ.items():
        for x in values:
            maq_rows.append({"path": images[v], "velocity": v, "maq": x, "value": x, "measurable": "yes",
                             "valid_mape": 1.0, "valid_rope": 0.9, "valid_maq": 0.3, "estimator": "maq"})
    v, x = MAQ_REFUSED
    maq_rows.append({"path": images[v], "velocity": v, "maq": x, "value": x, "measurable": "no",
                     "reason": "not measurable: the marker sits 31 px off the calibration's centre",
                     "estimator": "maq"})
    _write_csv(folder / "results-maq.csv", maq_rows)
    cep_rows = []
    for v, values in CEPSTRUM.items():
        for i, x in enumerate(values):
            cep_rows.append({"path": images[v], "velocity": v, "estimator": "cepstrum",
                             "measurable": "no" if x is None else "yes", "value": "" if x is None else x,
                             "reason": REFUSAL.format(1.5 + 0.1 * i) if x is None else ""})
    _write_csv(folder / "results-cepstrum.csv", cep_rows)
    # What batch.py writes today: a refusal without a value is counted as no_maq, not_measurable 0.
    summary = {"images": 10, "failed": 0, "no_maq": 0, "not_measurable": 1, "estimators": {
        "maq": {"images": 10, "failed": 0, "no_maq": 0, "not_measurable": 1,
                "estimator": {"name": "maq", "unit": "px"},
                "calibration": {"full": {"cv_rmse": 0.0412, "cv_mae": 0.0333, "max_error": 0.0911},
                                "restricted": {"cv_rmse": 0.0345}}},
        "cepstrum": {"images": 20, "failed": 0, "no_maq": 11, "not_measurable": 0,
                     "estimator": {"name": "cepstrum", "unit": "px"},
                     "calibration": {"full": {"cv_rmse": 0.031, "cv_mae": 0.025, "max_error": 0.07}}}}}
    (folder / "summary.json").write_text(json.dumps(summary), encoding="utf-8")


def _entry(drift, fail=0.0, clipped=0.0):
    return {"n": 11, "failure_rate": fail, "mean_value": 1.0, "drift": drift, "drift_mps": drift,
            "clipped_rate": clipped, "unit": "px"}


def _robustness(folder: Path) -> None:
    steps = []
    for i, s in enumerate(NOISE):
        steps.append({"step": s, "metrics": {"sigma_measured": s * 0.98, "mse": (s * 0.98) ** 2 + 1e-12,
                                             "psnr_db": 60.0 - 3.3 * i, "snr_db": 50.0 - 3.3 * i},
                      "estimators": {"maq": _entry(0.0123456789 * i), "blur-length": _entry(0.001 * i, 0.1 * (i > 10)),
                                     "cepstrum": _entry(0.37 if i else 0.0, 0.68 if i < 5 else 0.0, 1.0 if i else 0.0),
                                     "laplacian": _entry(0.5 if i else 0.0, 0.0, 1.0 if i else 0.0),
                                     "blur-effect": _entry(0.54 if i else 0.0, 0.0, 1.0 if i else 0.0)}})
    cnr = [{"before": "rgb", "after": "inverted", "velocity": v, "cnr_before": 1.07, "cnr_after": 1.0712,
            "loss_pct": loss} for v, loss in ((0.0, -0.12), (0.5, -0.02), (1.0, 0.02))]
    write_study(folder / "robustness.json", "robustness", {
        "dataset": str(folder), "estimators": list(ESTIMATORS), "seed": 0, "images": ["a", "b", "c"],
        "ladders": {"noise": {"unit": "sigma (0-1 scale)", "repeats": 10, "steps": steps}}, "cnr": cnr})


def _sensitivity(folder: Path) -> None:
    rows = []
    for i, (label, change, opts) in enumerate(variants(resolve_options("reference"))):
        if isinstance(opts, str):
            rows.append({"label": label, "change": change, "skipped": opts})
            continue
        rows.append({"label": label, "change": change, "valid": {"mape": 1.0, "rope": 0.9583333333333334,
                                                                  "maq": 0.30000000000000004 + 0.001 * i},
                     "maq_sd_px": 0.24612345678, "maq_cv": 0.018512345, "calibration_rmse_mps": 1.3e-16 * (i + 1),
                     "calibration_cv_mae_mps": 0.0066612345})
    base = resolve_options("reference")
    write_study(folder / "sensitivity.json", "sensitivity", {
        "dataset": str(folder), "n_images": 9, "parameters": {"rho": "prominence_alpha", "alpha": "ema_alpha",
                                                              "tau": "rope_tau", "theta": "theta",
                                                              "w_s": "slow_window", "w_f": "fast_window"},
        "pipeline": {"preset": "reference", "options": base.to_dict()}, "variants": rows})


def _accuracy(folder: Path) -> None:
    rows = []
    for setting in ("default", "harsh"):
        for seed in (1, 2, 3):
            for est, rmse, kept in (("blur-length", 0.0061, 110), ("maq", 0.037, 110), ("cepstrum", 0.147, 49)):
                rows.append({"setting": setting, "seed": seed, "estimator": est, "cv_rmse_mps": rmse + 0.0001 * seed,
                             "n_images": 110, "n_measurable": kept})
    write_accuracy(folder / "accuracy.json", rows, target_mps=0.008, per_level=10)


@pytest.fixture(scope="session")
def report_inputs(tmp_path_factory) -> Path:
    """A folder with every input of the report. Its name is long, as a lab's run folders are."""
    root = tmp_path_factory.mktemp("report")
    data = root / "dataset"
    write_dataset(data, list(MAQ), 1, seed=7)
    images = {v: str(next((data / f"{v:.1f}").iterdir())) for v in MAQ}
    folder = root / "rig_calibration_2026_12_21_lab_bench_2_camera_A_shutter_1_60s_run_0042_estimator_all"
    folder.mkdir()
    _batch(folder, images)
    _robustness(folder)
    _sensitivity(folder)
    _accuracy(folder)
    return folder


@pytest.fixture(scope="session")
def report_page(report_inputs) -> tuple[Path, str]:
    from blurmeter.evaluation.report import build_report

    path = build_report(report_inputs)
    return path, path.read_text(encoding="utf-8")
