"""The calibration is fitted on the speed the rig measured at each shot, not on the level's label."""

import csv
import json
import math
import shutil
import sqlite3

import numpy as np
import pytest

from blurmeter.calibration import CalibrationModel, calibrate
from blurmeter.calibration.reference import quantisation_u
from blurmeter.cli import main

PLAN = '''
name = "ref"
levels = [0.0, 0.1, 0.4, 0.7]
per_level = 2
'''


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """One sim:// session, shared: the tests below read it and export copies of it."""
    from .conftest import Run

    run = Run(PLAN, tmp_path_factory.mktemp("ref") / "s").start()
    assert run.error is None
    return run


def _by_level(rows, key):
    out = {}
    for r in rows:
        out.setdefault(r["level_index"], []).append(key(r))
    return out


def _export(folder, out, *extra):
    assert main(["session", "export", str(folder), "--out", str(out), *extra]) == 0
    model = CalibrationModel.load(out / "model.json")
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return model, rows, json.loads((out / "summary.json").read_text())


def _fit_points(model):
    """The (MAQ, velocity) points the model's polynomial was fitted on."""
    levels = [lv for lv in model.training["levels"] if lv["n"] > 0]
    return [lv["maq_mean_px"] for lv in levels], [lv["velocity_mps"] for lv in levels]


def test_the_session_records_slot_speeds_and_the_stable_readings_and_fits_on_them(finished):
    view = finished.view()
    caps = view.store.captures()
    assert all(c["slot_mps"] is not None for c in caps)   # protocol 2: the speed at the shot
    slots = _by_level(caps, lambda c: c["slot_mps"])
    maqs = _by_level(caps, lambda c: c["maq"])
    levels = {lv["level_index"]: lv for lv in view.store.levels()}
    for i, lv in levels.items():
        if lv["velocity"] == 0:
            assert lv["stable_n"] is None                 # at rest: manual shots, no stable gate
            continue
        readings = json.loads(lv["stable_readings_json"])
        # One reading per slot period at most, from the stable moment to the last shot.
        times = [t for t, _ in readings]
        assert lv["stable_n"] == len(readings) >= 2
        assert min(np.diff(times)) >= 0.15708 / lv["velocity"] - 1e-6
        assert lv["stable_window_s"] == pytest.approx(times[-1] - times[0])
        assert lv["stable_mean_mps"] == pytest.approx(np.mean([v for _, v in readings]))
        assert abs(lv["stable_mean_mps"] - lv["velocity"]) <= 0.01 + 1e-9   # the gate's tolerance
    model = view.model()
    assert model.velocity_source == "reference"
    x, y = _fit_points(model)
    order = sorted(slots)
    assert y == pytest.approx([float(np.mean(slots[i])) for i in order], abs=1e-12)
    assert x == pytest.approx([float(np.mean(maqs[i])) for i in order], abs=1e-12)
    assert "slot" in model.training["reference"]
    view.close()


def test_export_fits_on_the_recorded_reference_and_nominal_reproduces_the_old_fit(finished, tmp_path):
    # Whatever the controller does, the fit is on what was measured: make the recorded slot
    # speeds differ from the levels by a known amount (+2 % per level index), then export.
    folder = tmp_path / "s"
    shutil.copytree(finished.folder, folder)
    conn = sqlite3.connect(folder / "session.sqlite")
    with conn:
        conn.execute("UPDATE captures SET slot_mps = velocity * (1 + 0.02 * level_index)")
    conn.close()
    with sqlite3.connect(folder / "session.sqlite") as conn:
        conn.row_factory = sqlite3.Row
        caps = conn.execute("SELECT * FROM captures ORDER BY level_index, n").fetchall()
    model, rows, summary = _export(folder, tmp_path / "ref")
    slots = _by_level(caps, lambda c: c["slot_mps"])
    maqs = _by_level(caps, lambda c: c["maq"])
    nominal = _by_level(caps, lambda c: c["velocity"])
    order = sorted(slots)
    x = [float(np.mean(maqs[i])) for i in order]
    y = [float(np.mean(slots[i])) for i in order]
    assert model.velocity_source == "reference" and summary["velocity_source"] == "reference"
    assert _fit_points(model) == (pytest.approx(x, abs=1e-12), pytest.approx(y, abs=1e-12))
    assert y[-1] == pytest.approx(0.7 * 1.06)            # 0.742, not 0.7: still in the 0.7 subset
    assert model.coefficients == pytest.approx(np.polynomial.polynomial.polyfit(x, y, 2), rel=1e-9)
    assert [float(r["reference_velocity"]) for r in rows] == pytest.approx([c["slot_mps"] for c in caps])
    assert [lv["nominal"] for lv in summary["levels"]] == pytest.approx([0.0, 0.1, 0.4, 0.7])

    # --velocity nominal: exactly the fit the paper's procedure makes on the labels.
    old, _, nsummary = _export(folder, tmp_path / "nom", "--velocity", "nominal")
    q = np.array([c["maq"] for c in caps])
    v = np.array([c["velocity"] for c in caps])
    report = calibrate(v, q, degree=2, max_velocity=0.7, partial=True)
    assert old.velocity_source == "nominal" and nsummary["velocity_source"] == "nominal"
    assert list(old.coefficients) == list(report.restricted.coefficients)         # bit for bit
    assert old.cv_rmse_mps == report.restricted.cv_rmse
    assert _fit_points(old)[1] == [0.0, 0.1, 0.4, 0.7]
    assert old.metrics["reference_u_mps"] == 0.0
    assert list(old.coefficients) != pytest.approx(list(model.coefficients), rel=1e-3)
    assert [nominal[i][0] for i in order] == [0.0, 0.1, 0.4, 0.7]


def test_the_reference_uncertainty_enters_the_models_plus_minus(finished, tmp_path):
    model, rows, _ = _export(finished.folder, tmp_path / "e")
    view = finished.view()
    levels = {lv["level_index"]: lv for lv in view.store.levels()}
    caps = view.store.captures()
    view.close()
    # Each image's reference uncertainty: quantisation and the level's stable spread, by hand.
    for c, r in zip(caps, rows):
        sd = levels[c["level_index"]]["stable_sd_mps"] or 0.0
        by_hand = math.sqrt((0.001 / math.sqrt(12)) ** 2
                            + (c["slot_mps"] ** 2 / 0.15707963 * 4e-6 / math.sqrt(6)) ** 2 + sd ** 2)
        assert float(r["reference_uncertainty"]) == pytest.approx(by_hand, rel=1e-6)
    # In the estimate's prediction interval, in quadrature, and reported on its own.
    q = model.metrics["fit_maq_px"][2]
    u_ref = model.metrics["fit_reference_u_mps"][2]
    expected = math.sqrt(model.calibration_sd_mps ** 2 + model.residual_sd_mps ** 2 * model.leverage(q)[0]
                         + u_ref ** 2)
    assert model.estimate(q).uncertainty_mps == pytest.approx(expected, rel=1e-12)
    assert u_ref == pytest.approx(quantisation_u(0.4 * 1.0), rel=0.2)   # the 0.4 level's reference
    assert 0 < model.metrics["reference_u_mps"] < 0.002


def test_show_and_calibrate_say_which_velocity_the_fit_is_on(finished, tmp_path, capsys):
    assert main(["session", "show", str(finished.folder)]) == 0
    out = capsys.readouterr().out
    assert "fitted on the measured reference speed (velocity_source reference)" in out
    assert main(["session", "show", str(finished.folder), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["velocity_source"] == "reference" and doc["reference_u_mps"] > 0
    moving = [lv for lv in doc["levels"] if lv["velocity"] > 0]
    assert all(lv["stable_n"] >= 2 for lv in moving)
    _export(finished.folder, tmp_path / "x")
    capsys.readouterr()
    assert main(["calibrate", str(tmp_path / "x" / "results.csv"), "--out", str(tmp_path / "m.json")]) == 0
    assert "fitted on the measured reference speed" in capsys.readouterr().out
    assert CalibrationModel.load(tmp_path / "m.json").velocity_source == "reference"
    assert main(["calibrate", str(tmp_path / "x" / "results.csv"), "--out", str(tmp_path / "n.json"),
                 "--velocity", "nominal"]) == 0
    assert "fitted on the nominal level velocities" in capsys.readouterr().out
    assert CalibrationModel.load(tmp_path / "n.json").velocity_source == "nominal"
