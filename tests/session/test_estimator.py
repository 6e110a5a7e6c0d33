"""Sessions with the plan's estimator, the batch-convention marker offset, and old databases."""

import csv
import json
import math
import sqlite3
from pathlib import Path

import cv2
import numpy as np
import pytest

from blurmeter.calibration import CalibrationModel, EstimatorMismatchError
from blurmeter.cli import main
from blurmeter.session import Session, SessionError, open_session
from blurmeter.session import store as store_mod
from blurmeter.session.store import SessionStore, StoreError

from .conftest import check_folder

V1_SCHEMA = (Path(__file__).parent / "data" / "schema_v1.sql").read_text()

BLUR_LENGTH = '''
name = "bl"
levels = [0.2, 0.5, 0.8]
per_level = 2
degree = 1
max_velocity = 1.0
estimator = "blur-length"
[estimator_params]
margin_px = 20
'''

MAQ = '''
name = "maq"
levels = [0.3, 0.6]
per_level = 2
degree = 1
'''


def _export(folder, capsys):
    assert main(["session", "export", str(folder), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    with open(Path(doc["out"]) / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return doc, rows, CalibrationModel.load(Path(doc["out"]) / "model.json")


def _estimate(capsys, model_path, *images, extra=()):
    rc = main(["estimate", *map(str, images), "--model", str(model_path), "--json", "--quiet", *extra])
    out = capsys.readouterr()
    return rc, (json.loads(out.out) if rc in (0, 1) else out.err)


def test_blur_length_session_stores_values_that_grow_with_speed_and_its_model_refuses_maq(
        run_session, capsys):
    run = run_session(BLUR_LENGTH).start()
    assert run.error is None
    view = run.view()
    caps = check_folder(view)
    assert {c["estimator"] for c in caps} == {"blur-length"} and {c["unit"] for c in caps} == {"px"}
    assert all(c["measurable"] == 1 and c["estimator_reason"] == "" for c in caps)
    # The smear length on the simulated rig is 70 px per m/s (docs/estimators.md), and the MAQ
    # pipeline still ran for every capture.
    for c in caps:
        assert c["value"] == pytest.approx(70 * c["measured_mps"], abs=2.5)
        assert c["maq"] is not None and c["maq"] < c["value"]
    means = [lv["value_mean"] for lv in view.levels()]
    assert means == sorted(means) and means[2] - means[0] > 35
    assert view.to_dict()["estimator"]["name"] == "blur-length"
    assert view.to_dict()["units"]["value_mean"] == "px"
    # The fit of the finished session is on the blur-length values, with the plan's parameters.
    stored = view.model()
    assert stored.estimator["name"] == "blur-length" and stored.estimator["params"]["margin_px"] == 20
    # Its span is that of the blur-length values (the MAQ's would be ~6-36 px).
    assert stored.maq_range_px == pytest.approx((means[0], means[2]), abs=0.5)
    view.close()
    assert main(["session", "show", str(run.folder)]) == 0
    shown = capsys.readouterr().out
    assert "Estimator blur-length (px): the calibration is fitted on its values" in shown
    assert "MAQ mean [px]    blur-length [px]" in shown
    assert f"{means[1]:20.2f}  done" in shown

    doc, rows, model = _export(run.folder, capsys)
    assert doc["estimator"]["name"] == "blur-length" and doc["estimator"]["params"]["margin_px"] == 20
    assert [r["estimator"] for r in rows] == ["blur-length"] * 6
    by_file = {Path(r["path"]).name + r["velocity"]: r for r in rows}
    for c in caps:
        r = by_file[Path(c["file"]).name + f"{c['velocity']!r}"]
        assert float(r["value"]) == pytest.approx(c["value"]) and r["measurable"] == "yes"
        assert float(r["maq"]) == pytest.approx(c["maq"])
    assert model.estimator == stored.estimator
    assert model.coefficients == pytest.approx(stored.coefficients)
    with pytest.raises(EstimatorMismatchError):
        model.estimate(20.0, estimator="maq")
    # `blurmeter estimate` with this model measures blur-length and refuses maq values.
    image = run.folder / caps[2]["file"]              # a 0.5 m/s image
    rc, est = _estimate(capsys, Path(doc["out"]) / "model.json", image)
    assert rc == 0 and est["estimates"][0]["estimator"] == "blur-length"
    assert est["estimates"][0]["velocity_mps"] == pytest.approx(0.5, abs=0.02)
    rc, err = _estimate(capsys, Path(doc["out"]) / "model.json", image, extra=("--estimator", "maq"))
    assert rc == 2 and "calibrated on 'blur-length' values, not 'maq' values" in err


def _crop_offsets(caps):
    return [c["crop_marker_offset_px"] for c in caps]


def test_captures_record_the_batch_marker_offset_and_the_model_checks_it(run_session, capsys, tmp_path):
    run = run_session(MAQ).start()
    view = run.view()
    caps = check_folder(view)
    offsets = _crop_offsets(caps)
    assert all(math.isfinite(o) for o in offsets)
    # The batch convention (the pipeline's finder on the crop, the crop_auto anchor) is since issue 15
    # by default the dot's centre at mid-exposure, which is what the auto delay centres: one point.
    assert offsets == pytest.approx([c["marker_offset_px"] for c in caps], abs=0.5)
    # The trailing-end anchor (the former default) moves with the blur: there they differ.
    from blurmeter.pipeline import analyze, resolve_options

    trailing = resolve_options("reference", crop_auto="trailing-end")
    fast = caps[3]                                    # 0.6 m/s
    end = analyze(cv2.imread(str(run.folder / fast["file"]))[:, :, ::-1], options=trailing).marker_offset_px
    assert abs(end - fast["marker_offset_px"]) > 3
    view.close()
    doc, rows, model = _export(run.folder, capsys)
    assert [float(r["marker_offset_px"]) for r in rows] == pytest.approx(offsets)
    assert model.offset_span() == pytest.approx((min(offsets), max(offsets)))
    # The model's offset check: the same image with its marker moved 30 px is refused.
    image = run.folder / caps[3]["file"]              # 0.6 m/s
    moved = tmp_path / "moved.jpg"
    cv2.imwrite(str(moved), np.roll(cv2.imread(str(image)), 30, axis=1), [cv2.IMWRITE_JPEG_QUALITY, 95])
    rc, est = _estimate(capsys, Path(doc["out"]) / "model.json", image, moved)
    assert rc == 0
    same, off = est["estimates"]
    assert same["measurable"] and same["velocity_mps"] == pytest.approx(0.6, abs=0.03)
    assert not off["measurable"] and off["velocity_mps"] is None   # no speed at all (JSON null)
    assert "from where the calibration's images" in off["reason"]


def _make_v1(folder: Path) -> None:
    """Rewrite a session's database as blurmeter wrote it before schema 2 (same rows, old columns)."""
    db = folder / "session.sqlite"
    new = sqlite3.connect(db)
    old_path = folder / "old.sqlite"
    old = sqlite3.connect(old_path)
    old.executescript(V1_SCHEMA)
    for (table,) in old.execute("SELECT name FROM sqlite_master WHERE type = 'table'").fetchall():
        cols = [r[1] for r in old.execute(f"PRAGMA table_info({table})")]
        rows = new.execute(f"SELECT {', '.join(cols)} FROM {table}").fetchall()
        old.executemany(f"INSERT INTO {table} ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})", rows)
    old.execute("UPDATE session SET schema_version = 1")
    old.commit()
    old.execute("PRAGMA journal_mode=WAL")
    old.close()
    new.close()
    for suffix in ("", "-wal", "-shm"):
        Path(str(db) + suffix).unlink(missing_ok=True)
    old_path.rename(db)
    Path(str(old_path) + "-wal").unlink(missing_ok=True)
    Path(str(old_path) + "-shm").unlink(missing_ok=True)


def _columns(folder):
    conn = sqlite3.connect(folder / "session.sqlite")
    try:
        cols = {r[1] for r in conn.execute("PRAGMA table_info(captures)")}
        version = conn.execute("SELECT schema_version FROM session").fetchone()[0]
    finally:
        conn.close()
    return cols, version


def test_an_old_database_opens_and_exports_read_only_without_being_changed(run_session, capsys):
    run = run_session(MAQ).start()
    maqs = [c["maq"] for c in run.view().store.captures()]
    _make_v1(run.folder)
    cols, version = _columns(run.folder)
    assert "estimator" not in cols and "crop_marker_offset_px" not in cols and version == 1

    with open_session(run.folder) as view:
        doc = view.to_dict()
        assert doc["estimator"]["name"] == "maq" and doc["schema_version"] == 1
        recs = view.captures()
        assert [r.estimator for r in recs] == ["maq"] * 4
        assert [r.value for r in recs] == pytest.approx(maqs)      # the MAQ was the value
        assert all(math.isnan(r.crop_marker_offset_px) for r in recs)
    doc, rows, model = _export(run.folder, capsys)
    assert [float(r["value"]) for r in rows] == pytest.approx(maqs)
    assert {r["estimator"] for r in rows} == {"maq"} and {r["marker_offset_px"] for r in rows} == {""}
    assert all(r["measurable"] == "yes" for r in rows)
    assert model.estimator["name"] == "maq" and model.offset_span() is None  # not recorded: not checked
    # Its captures' slot speeds are the reference; its levels recorded no stable readings.
    assert model.velocity_source == "reference"
    assert [float(r["reference_velocity"]) for r in rows] == pytest.approx(
        [c["slot_mps"] for c in run.view().store.captures()])
    with open_session(run.folder) as view:
        assert all(lv["stable_n"] is None and lv["stable_sd_mps"] is None for lv in view.levels())
    assert _columns(run.folder) == (cols, 1)                            # a view never writes
    # Resuming it is refused (it is finished) before anything is migrated.
    with pytest.raises(SessionError, match="is finished"):
        Session.resume(run.folder, None, None)
    assert _columns(run.folder) == (cols, 1)


def test_resuming_an_old_database_migrates_it_and_measures_its_old_captures(run_session, capsys):
    def stop_after_first_level(run, event):
        if event.kind == "level_finished":
            run.session.abort()

    run = run_session(MAQ, on_event=stop_after_first_level).start()
    assert run.view().state == "interrupted"
    _make_v1(run.folder)

    again = run_session(MAQ)
    again.folder = run.folder
    again.start(resume=True)
    assert again.error is None
    cols, version = _columns(run.folder)
    assert {"estimator", "value", "unit", "measurable", "estimator_reason", "crop_marker_offset_px"} <= cols
    assert version == store_mod.SCHEMA_VERSION
    view = again.view()
    assert view.state == "finished"
    caps = check_folder(view)
    assert len(caps) == 4
    # The two captures from before the migration were measured from their stored images.
    assert [c["estimator"] for c in caps] == ["maq"] * 4
    assert [c["value"] for c in caps] == pytest.approx([c["maq"] for c in caps])
    assert all(math.isfinite(o) for o in _crop_offsets(caps))
    notes = [r["text"] for r in view.log()]
    assert any(f"migrated from schema 1 to {store_mod.SCHEMA_VERSION}" in t for t in notes)
    assert any("measured 2 capture(s) from before schema 2" in t for t in notes)
    view.close()
    _, rows, model = _export(run.folder, capsys)
    assert all(r["measurable"] == "yes" for r in rows)   # no old capture taken for "no marker"
    offsets = _crop_offsets(caps)
    assert model.offset_span() == pytest.approx((min(offsets), max(offsets)))


def test_a_failed_migration_leaves_the_old_schema_whole(run_session, monkeypatch):
    run = run_session(MAQ.replace("[0.3, 0.6]", "[0.4]").replace("degree = 1", "degree = 0")).start()
    _make_v1(run.folder)
    # The last ALTER fails (a duplicate column): the ones before it must be rolled back too.
    monkeypatch.setattr(store_mod, "ADDED_CAPTURE_COLUMNS",
                        store_mod.ADDED_CAPTURE_COLUMNS + (("estimator", "TEXT"),))
    with pytest.raises(StoreError, match="migrating session.sqlite"):
        SessionStore(run.folder)
    cols, version = _columns(run.folder)
    assert "estimator" not in cols and "value" not in cols and version == 1
    monkeypatch.undo()
    store = SessionStore(run.folder)
    try:
        assert store.migrated and "estimator" in store.capture_columns()
    finally:
        store.close()


EXPOSURE_PLAN = '''
name = "exp"
levels = [0.3, 0.6]
per_level = 1
degree = 1
max_velocity = 1.0
estimator = "blur-length"
'''


def test_a_session_measures_with_the_cameras_exposure_unless_the_plan_sets_it(run_session, capsys):
    from blurmeter.estimators import get_estimator
    from blurmeter.imageio import read_image

    run = run_session(EXPOSURE_PLAN, camera="sim?exposure_s=0.01").start()
    assert run.error is None
    view = run.view()
    assert view.plan.estimator_params == {"exposure_s": 0.01}          # the plan as run
    assert view.to_dict()["estimator"]["params"]["exposure_s"] == 0.01
    assert view.model().estimator["params"]["exposure_s"] == 0.01 and view.model().estimator["revision"] == 8
    assert any("exposure_s = 0.01 s from the camera" in row["text"] for row in view.log())
    caps = view.store.captures()
    # The stored values were measured with it (1.0/1.2 flicker periods, not the default 1.67/2.0).
    image = read_image(run.folder / caps[1]["file"])
    assert caps[1]["value"] == pytest.approx(get_estimator("blur-length", exposure_s=0.01).measure(image).value,
                                             abs=1e-6)
    view.close()
    doc, _rows, model = _export(run.folder, capsys)
    assert doc["estimator"]["params"]["exposure_s"] == 0.01 and model.estimator["params"]["exposure_s"] == 0.01

    # A plan value wins over the camera's.
    run = run_session(EXPOSURE_PLAN + "[estimator_params]\nexposure_s = 0.02\n", camera="sim?exposure_s=0.01").start()
    assert run.error is None
    with run.view() as view:
        assert view.plan.estimator_params == {"exposure_s": 0.02}
        assert view.model().estimator["params"]["exposure_s"] == 0.02


def test_a_session_records_its_estimator_revision_and_an_older_one_is_not_continued(run_session, capsys):
    from blurmeter.camera import open_camera
    from blurmeter.rig import open_rig

    run = run_session(EXPOSURE_PLAN).start()
    assert run.error is None
    plan_toml = (run.folder / "plan.toml").read_text()
    assert "estimator_revision = 8" in plan_toml
    with run.view() as view:
        assert view.to_dict()["estimator"]["revision"] == 8 and view.model().estimator["revision"] == 8
    # A folder from before revisions were recorded: its blur-length values are revision 1's.
    (run.folder / "plan.toml").write_text(plan_toml.replace("estimator_revision = 8\n", ""))
    with run.view() as view:
        assert view.to_dict()["estimator"]["revision"] == 1
        image = run.folder / view.store.captures()[0]["file"]
    assert main(["session", "export", str(run.folder), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["estimator"]["revision"] == 1
    rc, err = _estimate(capsys, Path(doc["out"]) / "model.json", image)
    assert rc == 2 and "made with blur-length revision 1" in err
    con = sqlite3.connect(run.folder / "session.sqlite")
    with con:
        con.execute("UPDATE session SET state = 'interrupted'")
    con.close()
    drv, cam = open_rig("sim://?speedup=max&seed=1"), open_camera("sim")
    try:
        with pytest.raises(SessionError, match="measured with blur-length revision 1; this blurmeter's "
                                               "blur-length is revision 8"):
            Session.resume(run.folder, drv, cam)
    finally:
        cam.close()
        drv.close()
